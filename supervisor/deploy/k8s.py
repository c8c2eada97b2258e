"""Kubernetes manifests of a scenario (ConfigMap, supervisor Deployment and Service, agents
StatefulSet) and the Indexed Job of a sweep."""

from __future__ import annotations

from pathlib import Path

from supervisor.deploy.commands import (
    HEADER,
    IMAGE,
    IMAGE_UID,
    K8S_KEY_DIR,
    PORT,
    SCENARIO_PATH,
    agent_command,
    supervisor_command,
)
from supervisor.deploy.yaml_writer import to_yaml
from supervisor.scenario.files import load_fleet
from supervisor.scenario.schema import FleetScenario, ScenarioError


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
