"""Deploy files of a scenario, by what they are for: the router's configuration (router.py), docker
compose (compose.py), Kubernetes manifests and a sweep's Indexed Job (k8s.py).

Every service runs a real `dnmpc` command line (commands.py); tests parse the
files and check each one against the CLI. The files assume they live in
deploy/ of a checkout (build context ``..``); the scenario is mounted at
commands.SCENARIO_PATH.
"""
