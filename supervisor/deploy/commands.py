"""What every deploy file shares: the image, the paths it mounts, and the `dnmpc` command lines of the
supervisor and of an agent."""

from __future__ import annotations

from pathlib import Path

from supervisor.scenario.schema import FleetScenario

IMAGE = "dnmpc:0.1.0"
ZENOH_IMAGE = "eclipse/zenoh:1.10.2"  # the eclipse-zenoh version pinned in pyproject.toml
PORT = 7447
SCENARIO_PATH = "/etc/dnmpc/scenario.toml"
COMPOSE_KEY = "/run/secrets/run_key"  # compose mounts the secret run_key here
K8S_KEY_DIR = "/etc/dnmpc-key"  # the Secret's volume (key run.key); not under the ConfigMap's read-only mount
TLS_DIR = "/etc/dnmpc/certs"  # certificates of deploy/make-certs.sh (router variant)
IMAGE_UID = 10001  # the image's user (deploy/Dockerfile); it reads the key by its group
HEADER = "# Written by `dnmpc compose {src}`: regenerate it rather than editing it.\n"


def from_deploy(path: str) -> str:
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
