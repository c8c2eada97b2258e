"""deploy/: the files parse, every container runs a real `dnmpc` command line for its scenario,
and `dnmpc compose` reproduces what is shipped. No Docker engine or cluster runs here."""

from __future__ import annotations

import importlib.metadata
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import typer
import yaml
import zenoh

from supervisor.cli import app
from supervisor.deploy.commands import COMPOSE_KEY, K8S_KEY_DIR, PORT, SCENARIO_PATH, TLS_DIR
from supervisor.deploy.compose import compose_files
from supervisor.deploy.k8s import k8s_files, write_sweep_job
from supervisor.experiments.sweep import cells, parse_param
from supervisor.scenario.files import load_any

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
TRIANGLE = "scenarios/triangle.toml"


def parse_cli(argv: list[str]) -> tuple[str, dict]:
    """Parse a command line with dnmpc's own CLI (click underneath): bad options or values raise."""
    assert argv[0] == "dnmpc", argv
    group = typer.main.get_command(app)
    name = argv[1]
    assert name in group.commands, f"not a dnmpc command: {name}"
    ctx = group.commands[name].make_context(name, list(argv[2:]))
    return name, ctx.params


def _host_port(endpoint: str) -> tuple[str, int]:
    proto, _, addr = endpoint.partition("/")
    assert proto in ("tcp", "tls"), endpoint
    host, _, port = addr.rpartition(":")
    return host, int(port)


def test_dnmpc_compose_reproduces_the_shipped_files(tmp_path):
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "compose", TRIANGLE], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout == (DEPLOY / "docker-compose.yml").read_text()
    for rel, text in {**compose_files(TRIANGLE), **k8s_files(TRIANGLE)}.items():
        assert (DEPLOY / rel).read_text() == text, f"deploy/{rel} differs: run `dnmpc compose {TRIANGLE} --out deploy`"


def test_compose_services_run_real_command_lines_for_the_scenario(monkeypatch):
    monkeypatch.chdir(ROOT)
    sc = load_any(TRIANGLE)
    base = yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())
    router = yaml.safe_load((DEPLOY / "docker-compose.router.yml").read_text())
    netem = yaml.safe_load((DEPLOY / "docker-compose.netem.yml").read_text())
    services = base["services"]
    assert set(services) == {"supervisor", *(f"agent-{a.id}" for a in sc.agents)}
    name, sup = parse_cli(services["supervisor"]["command"])
    assert name == "supervisor" and sup["scenario"] == SCENARIO_PATH
    assert _host_port(sup["listen"]) == ("0.0.0.0", PORT)
    # the run key comes from the compose secret, and never --insecure
    assert base["secrets"] == {"run_key": {"file": "./secrets/run.key"}}
    for svc in services.values():
        assert svc["secrets"] == ["run_key"] and parse_cli(svc["command"])[1]["key_file"] == COMPOSE_KEY
        assert not parse_cli(svc["command"])[1]["insecure"]
    ids = set()
    for svc_name, svc in services.items():
        # the scenario file is mounted where the command reads it, from the checkout
        src = next(v.split(":")[0] for v in svc["volumes"] if v.split(":")[1] == SCENARIO_PATH)
        assert (DEPLOY / src).resolve() == (ROOT / TRIANGLE).resolve()
        if svc_name == "supervisor":
            continue
        name, ag = parse_cli(svc["command"])
        assert name == "agent" and ag["scenario"] == SCENARIO_PATH and ag["run"] == sup["run"]
        assert _host_port(ag["connect"]) == ("supervisor", PORT)
        assert svc["depends_on"] == ["supervisor"] and svc["restart"] == "on-failure"
        ids.add(ag["agent_id"])
    assert ids == {a.id for a in sc.agents}
    # through the router: everyone connects to zenohd, whose image is the Zenoh we run, over mutual TLS
    zenohd = router["services"]["zenohd"]
    assert zenohd["image"] == f"eclipse/zenoh:{importlib.metadata.version('eclipse-zenoh')}"
    assert zenohd["command"] == ["-c", "/etc/zenoh/router-tls-acl.json5"]
    for svc_name, svc in router["services"].items():
        if svc_name == "zenohd":
            continue
        name, params = parse_cli(svc["command"])
        assert params["connect"].startswith("tls/") and _host_port(params["connect"]) == ("zenohd", PORT), svc_name
        assert params["tls_dir"] == TLS_DIR and f"./certs:{TLS_DIR}:ro" in svc["volumes"]
        assert params["key_file"] == COMPOSE_KEY
    assert set(netem["services"]) == set(services) - {"supervisor"}
    assert all(s["cap_add"] == ["NET_ADMIN"] for s in netem["services"].values())
    assert (DEPLOY / "netem-entrypoint.sh").stat().st_mode & 0o111


def test_k8s_manifests_agree_with_the_scenario_and_the_cli(monkeypatch):
    monkeypatch.chdir(ROOT)
    sc = load_any(TRIANGLE)
    docs = [d for f in sorted((DEPLOY / "k8s").glob("*.yaml")) for d in yaml.safe_load_all(f.read_text())]
    by_kind = {}
    for d in docs:
        by_kind.setdefault(d["kind"], []).append(d)
    (cm,) = by_kind["ConfigMap"]
    assert cm["data"]["scenario.toml"] == (ROOT / TRIANGLE).read_text()
    (dep,) = by_kind["Deployment"]
    (sts,) = by_kind["StatefulSet"]
    services = {s["metadata"]["name"]: s for s in by_kind["Service"]}
    for workload in (dep, sts):
        tmpl = workload["spec"]["template"]
        assert workload["spec"]["selector"]["matchLabels"].items() <= tmpl["metadata"]["labels"].items()
        (vol,) = [v for v in tmpl["spec"]["volumes"] if v["name"] == "scenario"]
        assert vol["configMap"]["name"] == cm["metadata"]["name"]
        c = tmpl["spec"]["containers"][0]
        assert c["securityContext"]["runAsNonRoot"] is True
        mount = next(m for m in c["volumeMounts"] if m["name"] == "scenario")
        assert str(Path(mount["mountPath"]) / "scenario.toml") == SCENARIO_PATH
    sup_c = dep["spec"]["template"]["spec"]["containers"][0]
    name, sup = parse_cli(sup_c["command"] + sup_c["args"])
    assert name == "supervisor" and _host_port(sup["listen"])[1] == PORT
    # the run key from the Secret, mounted where --key-file reads it, readable by the pod's group
    for workload in (dep, sts):
        pod = workload["spec"]["template"]["spec"]
        (vol,) = [v for v in pod["volumes"] if v["name"] == "run-key"]
        assert vol["secret"]["secretName"] == f"dnmpc-{sc.name}-key" and vol["secret"]["defaultMode"] == 0o440
        c = pod["containers"][0]
        assert any(m["name"] == "run-key" and m["mountPath"] == K8S_KEY_DIR for m in c["volumeMounts"])
        argv = [a.replace("$(AGENT_ID)", "1") for a in c["command"] + c["args"]]
        assert parse_cli(argv)[1]["key_file"] == f"{K8S_KEY_DIR}/run.key"
        assert pod["securityContext"]["fsGroup"] == pod["securityContext"]["runAsUser"]
    svc = services[f"dnmpc-{sc.name}-supervisor"]
    assert svc["spec"]["selector"] == dep["spec"]["selector"]["matchLabels"]
    assert svc["spec"]["ports"][0]["port"] == PORT
    # agents: one pod per agent, the ordinal is the agent id (Kubernetes substitutes $(AGENT_ID))
    spec = sts["spec"]
    ids = sorted(a.id for a in sc.agents)
    assert spec["replicas"] == len(ids) and spec["ordinals"]["start"] == ids[0]
    assert spec["serviceName"] in services and services[spec["serviceName"]]["spec"]["clusterIP"] == "None"
    c = spec["template"]["spec"]["containers"][0]
    (env,) = [e for e in c["env"] if e["name"] == "AGENT_ID"]
    assert env["valueFrom"]["fieldRef"]["fieldPath"] == "metadata.labels['apps.kubernetes.io/pod-index']"
    seen = set()
    for ordinal in range(spec["ordinals"]["start"], spec["ordinals"]["start"] + spec["replicas"]):
        argv = [a.replace("$(AGENT_ID)", str(ordinal)) for a in c["command"] + c["args"]]
        name, ag = parse_cli(argv)
        host, port = _host_port(ag["connect"])
        assert name == "agent" and host == svc["metadata"]["name"] and port == PORT and ag["run"] == sup["run"]
        seen.add(ag["agent_id"])
    assert seen == set(ids)


def test_zenoh_configs_load_in_zenoh_and_only_the_supervisor_and_the_view_read_raw_plans():
    """Parsed here; tests/supervisor/test_router_acl.py runs the router config."""
    configs = {f.stem: zenoh.Config.from_file(str(f)) for f in (DEPLOY / "zenoh").glob("*.json5")}
    assert set(configs) == {"client", "router-tls-acl"}  # no router without TLS is shipped
    assert configs["client"].get_json("mode") == '"client"'
    assert json.loads(configs["client"].get_json("connect/endpoints"))[0].startswith("tls/")

    acl = json.loads(configs["router-tls-acl"].get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    for policy in acl["policies"]:
        # subscribing is an ingress declaration (egress: a publisher told of the supervisor's subscription)
        subscribes_plans = any("declare_subscriber" in rules[r]["messages"] and rules[r]["flows"] == ["ingress"] and
                               any("/plan/" in k for k in rules[r]["key_exprs"]) for r in policy["rules"])
        assert subscribes_plans == (policy["subjects"] in (["supervisor"], ["view"])), policy["id"]
    endpoints = json.loads(configs["router-tls-acl"].get_json("listen/endpoints"))
    assert json.loads(configs["router-tls-acl"].get_json("transport/link/tls/enable_mtls")) is True
    assert all(e.startswith("tls/") for e in endpoints)


def test_container_image_is_pinned_and_unprivileged():
    text = (DEPLOY / "Dockerfile").read_text()
    base = re.search(r"^FROM (\S+)", text, re.M).group(1)
    assert re.fullmatch(r"python:3\.11\.\d+-slim-\w+", base), base  # a fixed Python release, never latest
    assert "-c constraints.txt" in text
    user = re.findall(r"^USER (\S+)", text, re.M)
    assert user and user[-1] not in ("root", "0")


def test_container_image_builds_every_package_of_the_project():
    text = (DEPLOY / "Dockerfile").read_text()
    listed = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    copied = set(re.findall(r"^COPY (\w+) \1$", text, re.M))
    assert {p.rstrip("*") for p in listed} <= copied, copied  # a package the wheel lists but the image lacks


def test_sweep_emits_an_indexed_job_of_every_cell(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    params = ["network.delay.high=0.5,2,4", "codec=cheb:8,nn:8"]
    path = write_sweep_job(TRIANGLE, params, 2, 5.0, tmp_path / "sweep-x")
    cm, job = yaml.safe_load_all(path.read_text())
    n = len(cells([parse_param(p) for p in params], [1, 2]))
    assert n == 12
    assert job["kind"] == "Job" and job["spec"]["completionMode"] == "Indexed" and job["spec"]["completions"] == n
    tmpl = job["spec"]["template"]["spec"]
    assert cm["data"]["scenario.toml"] == (ROOT / TRIANGLE).read_text()
    assert any(v.get("configMap", {}).get("name") == cm["metadata"]["name"] for v in tmpl["volumes"])
    c = tmpl["containers"][0]
    (env,) = [e for e in c["env"] if e["name"] == "JOB_COMPLETION_INDEX"]
    assert "job-completion-index" in env["valueFrom"]["fieldRef"]["fieldPath"]
    for index in (0, n - 1):
        name, p = parse_cli([a.replace("$(JOB_COMPLETION_INDEX)", str(index)) for a in c["command"] + c["args"]])
        assert name == "sweep" and p["cell"] == index and p["param"] == params and p["seeds"] == 2
        assert p["scenario"] == SCENARIO_PATH and p["duration"] == 5.0


@pytest.mark.parametrize("bad", ["network.delay.high", "=1,2", "x=", "codec=a,a"])
def test_bad_sweep_parameters_name_themselves(bad):
    with pytest.raises(ValueError, match="--param"):
        parse_param(bad)
