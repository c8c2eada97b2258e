"""Deploy files of a scenario: docker compose (plain, through a zenohd router, with tc/netem),
Kubernetes manifests, and the Indexed Job of a sweep.

Every service runs a real `dnmpc` command line; tests parse the files and
check each one against the CLI. The files assume they live in deploy/ of a
checkout (build context ``..``); the scenario is mounted at SCENARIO_PATH.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from supervisor.scenario.files import load_fleet
from supervisor.scenario.schema import FleetScenario, ScenarioError

IMAGE = "dnmpc:0.1.0"
ZENOH_IMAGE = "eclipse/zenoh:1.10.2"  # the eclipse-zenoh version pinned in pyproject.toml
PORT = 7447
SCENARIO_PATH = "/etc/dnmpc/scenario.toml"
COMPOSE_KEY = "/run/secrets/run_key"  # compose mounts the secret run_key here
K8S_KEY_DIR = "/etc/dnmpc-key"  # the Secret's volume (key run.key); not under the ConfigMap's read-only mount
TLS_DIR = "/etc/dnmpc/certs"  # certificates of deploy/make-certs.sh (router variant)
IMAGE_UID = 10001  # the image's user (deploy/Dockerfile); it reads the key by its group
HEADER = "# Written by `dnmpc compose {src}`: regenerate it rather than editing it.\n"


# -- a small YAML writer (block style; strings quoted unless plainly safe) ---------------------------

_PLAIN = re.compile(r"^[A-Za-z_/$][\w./${}()-]*$")
_KEYWORDS = {"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"}


def _scalar(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return json.dumps(v)
    s = str(v)
    return s if _PLAIN.match(s) and s.lower() not in _KEYWORDS else json.dumps(s)


FLOW_KEYS = ("command", "entrypoint")  # compose command lines read best on one line


def to_yaml(node, indent: int = 0, flow: tuple[str, ...] = ()) -> str:
    """Block-style YAML; lists of scalars under the keys in ``flow`` on one line."""
    pad = " " * indent
    if isinstance(node, dict):
        if not node:
            return pad + "{}\n"
        out = []
        for k, v in node.items():
            if isinstance(v, str) and "\n" in v:  # a file's text (the scenario in a ConfigMap)
                body = "".join(f"{pad}  {line}\n" if line else "\n" for line in v.rstrip("\n").split("\n"))
                out.append(f"{pad}{_scalar(k)}: |\n{body}")
            elif k in flow and isinstance(v, list) and all(not isinstance(c, dict | list) for c in v):
                out.append(f"{pad}{_scalar(k)}: [{', '.join(_scalar(c) for c in v)}]\n")
            elif isinstance(v, dict | list) and v:
                out.append(f"{pad}{_scalar(k)}:\n{to_yaml(v, indent + 2, flow)}")
            elif isinstance(v, list | dict):
                out.append(f"{pad}{_scalar(k)}: {'[]' if isinstance(v, list) else '{}'}\n")
            else:
                out.append(f"{pad}{_scalar(k)}: {_scalar(v)}\n")
        return "".join(out)
    if isinstance(node, list):
        out = []
        for v in node:
            text = to_yaml(v, indent + 2, flow) if isinstance(v, dict | list) and v else f"{pad}  {_scalar(v)}\n"
            out.append(f"{pad}- {text[indent + 2:]}")
        return "".join(out)
    return pad + _scalar(node) + "\n"


def _rel(path: str) -> str:
    """The scenario's path as seen from deploy/ (one level below the checkout's root)."""
    p = Path(path)
    return str(p) if p.is_absolute() else str(Path("..") / p)


def supervisor_command(sc: FleetScenario, endpoint_flag: str, endpoint: str, clock: str, key: str) -> list[str]:
    tls = ["--tls-dir", TLS_DIR] if endpoint.startswith("tls/") else []
    return ["dnmpc", "supervisor", SCENARIO_PATH, endpoint_flag, endpoint, "--run", sc.name,
            "--out", f"/runs/{sc.name}", "--clock", clock, "--key-file", key, *tls]


def agent_command(sc: FleetScenario, agent_id: int | str, endpoint: str, key: str) -> list[str]:
    tls = ["--tls-dir", TLS_DIR] if endpoint.startswith("tls/") else []
    return ["dnmpc", "agent", SCENARIO_PATH, "--id", str(agent_id), "--connect", endpoint, "--run", sc.name,
            "--key-file", key, *tls]


# -- the router: mutual TLS and access control -----------------------------------------------------

CERTS_DIR = "/etc/zenoh/certs"
ACL_HEADER = """// zenohd with mutual TLS and access control: every participant presents a certificate whose
// common name says who it is (supervisor, agent-<id>), signed by ca.pem; mount them at {certs}.
// Agent i may publish only its own plan/i, control/i and liveliness token, and read only its own
// measure/i, deliver/i, the clock and the supervisor's token; only the supervisor reads raw plans
// and controls and publishes measurements, deliveries and beacons. Publishers are told of the
// subscriptions they serve (a client sends only to subscribers it knows of). Nobody else, the live
// view included, may do anything: its fault requests (request/fault) are denied. Key expressions:
// bus/keys.py.
"""


def _rule(rule_id: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow",
            "key_exprs": [f"dnmpc/*/{k}" for k in key_exprs]}


def router_config(sc: FleetScenario, certs: str = CERTS_DIR, listen: str = f"tls/0.0.0.0:{PORT}") -> dict:
    """zenohd's configuration for the scenario's fleet: TLS with client certificates, deny by default."""
    sub, put, token = ["declare_subscriber"], ["put"], ["liveliness_token"]
    from_agents = ["plan/*", "control/*", "alive/**"]
    rules = [_rule("supervisor-subscribes", [*sub, "declare_liveliness_subscriber", "liveliness_query"], "ingress",
                   from_agents),
             _rule("supervisor-receives", put + token, "egress", from_agents),
             _rule("supervisor-publishes", put + token, "ingress",
                   ["measure/*", "deliver/*", "clock", "alive/supervisor/*"]),
             # a client's publisher sends only to subscribers it has been told of (write-side filtering)
             _rule("supervisor-learns", sub, "egress", ["measure/*", "deliver/*", "clock"])]
    subjects = [{"id": "supervisor", "cert_common_names": ["supervisor"]}]
    policies = [{"id": "supervisor", "rules": [r["id"] for r in rules], "subjects": ["supervisor"]}]
    for a in sc.agents:
        i = a.id
        mine = [_rule(f"agent-{i}-subscribes", sub, "ingress", [f"measure/{i}", f"deliver/{i}", "clock"]),
                _rule(f"agent-{i}-receives", put, "egress", [f"measure/{i}", f"deliver/{i}", "clock"]),
                _rule(f"agent-{i}-publishes", put, "ingress", [f"plan/{i}", f"control/{i}"]),
                _rule(f"agent-{i}-learns", sub, "egress", ["plan/*", "control/*"]),  # the supervisor's
                _rule(f"agent-{i}-alive", token, "ingress", [f"alive/agent/{i}"]),
                # it tells a supervisor gone from one silent by its token (agents/process.py)
                _rule(f"agent-{i}-watches", ["declare_liveliness_subscriber", "liveliness_query"], "ingress",
                      ["alive/supervisor/*"]),
                _rule(f"agent-{i}-sees", token, "egress", ["alive/supervisor/*"])]
        rules += mine
        subjects.append({"id": f"agent-{i}", "cert_common_names": [f"agent-{i}"]})
        policies.append({"id": f"agent-{i}", "rules": [r["id"] for r in mine], "subjects": [f"agent-{i}"]})
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "delay": 0},
        "transport": {"link": {"tls": {"root_ca_certificate": f"{certs}/ca.pem",
                                       "listen_certificate": f"{certs}/router.pem",
                                       "listen_private_key": f"{certs}/router-key.pem", "enable_mtls": True}}},
        "access_control": {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
                           "policies": policies},
    }


def router_file(sc: FleetScenario) -> str:
    return ACL_HEADER.format(certs=CERTS_DIR) + json.dumps(router_config(sc), indent=1) + "\n"


# -- docker compose --------------------------------------------------------------------------------

def compose_files(path: str, clock: str = "lockstep") -> dict[str, str]:
    """docker-compose.yml and its two overrides (router, netem) for the scenario at ``path``."""
    sc = load_fleet(path)
    src = path
    mount = f"{_rel(path)}:{SCENARIO_PATH}:ro"
    base = {"name": f"dnmpc-{sc.name}", "services": {}, "secrets": {"run_key": {"file": "./secrets/run.key"}}}
    base["services"]["supervisor"] = {
        "image": IMAGE, "build": {"context": "..", "dockerfile": "deploy/Dockerfile"},
        "command": supervisor_command(sc, "--listen", f"tcp/0.0.0.0:{PORT}", clock, COMPOSE_KEY),
        "volumes": [mount, "../runs:/runs"], "secrets": ["run_key"],
        "restart": "no",  # a new supervisor is a new run
    }
    for a in sc.agents:
        base["services"][f"agent-{a.id}"] = {
            "image": IMAGE, "command": agent_command(sc, a.id, f"tcp/supervisor:{PORT}", COMPOSE_KEY),
            "volumes": [mount], "secrets": ["run_key"], "depends_on": ["supervisor"],
            "restart": "on-failure",  # a restarted agent rejoins at its next sampling instant
        }
    certs = f"./certs:{TLS_DIR}:ro"
    router = {"services": {"zenohd": {"image": ZENOH_IMAGE, "command": ["-c", "/etc/zenoh/router-tls-acl.json5"],
                                      "volumes": ["./zenoh:/etc/zenoh:ro", f"./certs:{CERTS_DIR}:ro"],
                                      "ports": [f"{PORT}:{PORT}"], "restart": "unless-stopped"}}}
    router["services"]["supervisor"] = {
        "command": supervisor_command(sc, "--connect", f"tls/zenohd:{PORT}", clock, COMPOSE_KEY),
        "volumes": [certs], "depends_on": ["zenohd"]}
    for a in sc.agents:
        router["services"][f"agent-{a.id}"] = {
            "command": agent_command(sc, a.id, f"tls/zenohd:{PORT}", COMPOSE_KEY), "volumes": [certs],
            "depends_on": ["zenohd", "supervisor"]}
    netem = {"services": {f"agent-{a.id}": {
        "cap_add": ["NET_ADMIN"], "user": "root",  # tc needs root; the entrypoint drops to dnmpc after it
        "entrypoint": ["/dnmpc/deploy/netem-entrypoint.sh"],
        "environment": {"NETEM": "delay 100ms 50ms distribution normal loss 1%"}} for a in sc.agents}}
    head = HEADER.format(src=src)
    usage = {
        "docker-compose.yml": "# A fresh run key first, readable by the image's user (uid 10001) alone:\n"
                              "#   mkdir -p deploy/secrets && openssl rand -hex 32 > deploy/secrets/run.key\n"
                              f"#   chmod 600 deploy/secrets/run.key && sudo chown {IMAGE_UID} deploy/secrets/run.key\n"
                              "# docker compose -f deploy/docker-compose.yml up --build\n",
        "docker-compose.router.yml": "# Through a zenohd router with mutual TLS and access control (certificates: "
                                     "deploy/make-certs.sh deploy/certs router supervisor "
                                     + " ".join(f"agent-{a.id}" for a in sc.agents) + "):\n"
                                     "# docker compose -f deploy/docker-compose.yml "
                                     "-f deploy/docker-compose.router.yml up\n",
        "docker-compose.netem.yml": "# Kernel-level delay and loss by tc/netem inside each agent's container "
                                    "(NETEM: netem arguments):\n# docker compose -f deploy/docker-compose.yml "
                                    "-f deploy/docker-compose.netem.yml up\n",
    }
    docs = {"docker-compose.yml": base, "docker-compose.router.yml": router, "docker-compose.netem.yml": netem}
    files = {name: head + usage[name] + to_yaml(doc, flow=FLOW_KEYS) for name, doc in docs.items()}
    files["zenoh/router-tls-acl.json5"] = router_file(sc)
    return files


# -- Kubernetes ------------------------------------------------------------------------------------

def _configmap(sc: FleetScenario, path: str) -> dict:
    return {"apiVersion": "v1", "kind": "ConfigMap", "metadata": {"name": f"dnmpc-{sc.name}-scenario"},
            "data": {"scenario.toml": Path(path).read_text()}}


def _container(name: str, cmd: list[str], extra: dict | None = None) -> dict:
    c = {"name": name, "image": IMAGE, "command": cmd[:1], "args": cmd[1:],
         "volumeMounts": [{"name": "scenario", "mountPath": str(Path(SCENARIO_PATH).parent), "readOnly": True}],
         "securityContext": {"runAsNonRoot": True, "allowPrivilegeEscalation": False}}
    c.update(extra or {})
    return c


def _key_secret(sc: FleetScenario) -> tuple[dict, dict]:
    """The run key from the Secret dnmpc-<name>-key (key run.key), readable by the pod's group only:
    the volume and its mount."""
    volume = {"name": "run-key", "secret": {"secretName": f"dnmpc-{sc.name}-key", "defaultMode": 0o440}}
    return volume, {"name": "run-key", "mountPath": K8S_KEY_DIR, "readOnly": True}


K8S_POD_SECURITY = {"runAsUser": IMAGE_UID, "fsGroup": IMAGE_UID}  # the key's group is the image user's


def k8s_files(path: str, clock: str = "lockstep") -> dict[str, str]:
    """ConfigMap, supervisor Deployment and Service, agents StatefulSet (ordinal = agent id)."""
    sc = load_fleet(path)
    ids = sorted(a.id for a in sc.agents)
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise ScenarioError(f"{path}: agents: ids {ids} are not consecutive; a StatefulSet's ordinals are")
    name = f"dnmpc-{sc.name}"
    key_volume, key_mount = _key_secret(sc)
    key = f"{K8S_KEY_DIR}/run.key"
    scenario_volume = [{"name": "scenario", "configMap": {"name": f"{name}-scenario"}}, key_volume]
    sup_labels = {"app": name, "role": "supervisor"}
    sup = _container("supervisor", supervisor_command(sc, "--listen", f"tcp/0.0.0.0:{PORT}", clock, key),
                     {"ports": [{"containerPort": PORT, "name": "zenoh"}]})
    sup["volumeMounts"] += [key_mount, {"name": "runs", "mountPath": "/runs"}]
    deployment = {"apiVersion": "apps/v1", "kind": "Deployment", "metadata": {"name": f"{name}-supervisor"},
                  "spec": {"replicas": 1, "selector": {"matchLabels": sup_labels},
                           "template": {"metadata": {"labels": sup_labels},
                                        "spec": {"securityContext": K8S_POD_SECURITY, "containers": [sup],
                                                 "volumes": scenario_volume + [{"name": "runs", "emptyDir": {}}]}}}}
    service = {"apiVersion": "v1", "kind": "Service", "metadata": {"name": f"{name}-supervisor"},
               "spec": {"selector": sup_labels, "ports": [{"name": "zenoh", "port": PORT, "targetPort": PORT}]}}
    agent_labels = {"app": name, "role": "agent"}
    agent = _container("agent", agent_command(sc, "$(AGENT_ID)", f"tcp/{name}-supervisor:{PORT}", key), {"env": [
        {"name": "AGENT_ID",  # the pod's ordinal, which starts at the first agent id
         "valueFrom": {"fieldRef": {"fieldPath": "metadata.labels['apps.kubernetes.io/pod-index']"}}}]})
    agent["volumeMounts"].append(key_mount)
    headless = {"apiVersion": "v1", "kind": "Service", "metadata": {"name": f"{name}-agents"},
                "spec": {"clusterIP": "None", "selector": agent_labels}}
    stateful = {"apiVersion": "apps/v1", "kind": "StatefulSet", "metadata": {"name": f"{name}-agent"},
                "spec": {"serviceName": f"{name}-agents", "replicas": len(ids), "ordinals": {"start": ids[0]},
                         "podManagementPolicy": "Parallel", "selector": {"matchLabels": agent_labels},
                         "template": {"metadata": {"labels": agent_labels},
                                      "spec": {"securityContext": K8S_POD_SECURITY, "containers": [agent],
                                               "volumes": scenario_volume}}}}
    head = HEADER.format(src=path) + (f"# The run key first: kubectl create secret generic {name}-key "
                                      "--from-literal=run.key=$(openssl rand -hex 32)\n")
    return {
        "k8s/configmap.yaml": head + to_yaml(_configmap(sc, path)),
        "k8s/supervisor.yaml": head + to_yaml(deployment) + "---\n" + to_yaml(service),
        "k8s/agents.yaml": head + to_yaml(headless) + "---\n" + to_yaml(stateful),
    }


def write_deploy(path: str, out: Path, clock: str = "lockstep") -> list[Path]:
    files = {**compose_files(path, clock), **k8s_files(path, clock)}
    written = []
    for rel, text in files.items():
        f = out / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
        written.append(f)
    return written


# -- sweeps on a cluster ---------------------------------------------------------------------------

def write_sweep_job(path: str, params: list[str], seeds: int, duration: float | None, folder: Path,
                    parallelism: int = 4) -> Path:
    """A Kubernetes Indexed Job running one sweep cell per pod index, results on a shared volume
    (a ReadWriteMany claim ``dnmpc-results``); `dnmpc sweep --collect` merges them afterwards."""
    from supervisor.experiments.sweep import cells, parse_param

    sc = load_fleet(path)
    n = len(cells([parse_param(p) for p in params], list(range(1, seeds + 1))))
    name = f"dnmpc-sweep-{sc.name}"
    args = ["sweep", SCENARIO_PATH, *[a for p in params for a in ("--param", p)], "--seeds", str(seeds),
            "--cell", "$(JOB_COMPLETION_INDEX)", "--jobs", "1", "--out", f"/results/{folder.name}"]
    if duration is not None:
        args += ["--duration", str(duration)]
    container = _container("cell", ["dnmpc", *args], {"env": [{"name": "JOB_COMPLETION_INDEX", "valueFrom": {
        "fieldRef": {"fieldPath": "metadata.annotations['batch.kubernetes.io/job-completion-index']"}}}]})
    container["volumeMounts"].append({"name": "results", "mountPath": "/results"})
    cm = _configmap(sc, path)
    cm["metadata"]["name"] = f"{name}-scenario"
    job = {"apiVersion": "batch/v1", "kind": "Job", "metadata": {"name": name},
           "spec": {"completionMode": "Indexed", "completions": n, "parallelism": min(parallelism, n),
                    "backoffLimitPerIndex": 1,
                    "template": {"spec": {"restartPolicy": "Never", "containers": [container], "volumes": [
                        {"name": "scenario", "configMap": {"name": f"{name}-scenario"}},
                        {"name": "results", "persistentVolumeClaim": {"claimName": "dnmpc-results"}}]}}}}
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "k8s-sweep.yaml"
    out.write_text(f"# Written by `dnmpc sweep {path} ... --emit k8s`: {n} cells, one per pod index.\n"
                   f"# kubectl apply -f {out.name}; then `dnmpc sweep --collect` on the results volume.\n"
                   + to_yaml(cm) + "---\n" + to_yaml(job))
    return out
