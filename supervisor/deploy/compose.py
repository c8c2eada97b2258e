"""docker compose files of a scenario: plain, through a zenohd router (mutual TLS, access control),
with tc/netem; and every deploy file of `dnmpc compose --out`."""

from __future__ import annotations

from pathlib import Path

from supervisor.deploy.commands import (
    COMPOSE_KEY,
    HEADER,
    IMAGE,
    IMAGE_UID,
    PORT,
    SCENARIO_PATH,
    TLS_DIR,
    ZENOH_IMAGE,
    agent_command,
    from_deploy,
    supervisor_command,
)
from supervisor.deploy.k8s import k8s_files
from supervisor.deploy.router import CERTS_DIR, VIEW, router_file
from supervisor.deploy.yaml_writer import FLOW_KEYS, to_yaml
from supervisor.scenario.files import load_fleet


def compose_files(path: str, clock: str = "lockstep") -> dict[str, str]:
    """docker-compose.yml and its two overrides (router, netem) for the scenario at ``path``."""
    sc = load_fleet(path)
    src = path
    mount = f"{from_deploy(path)}:{SCENARIO_PATH}:ro"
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
                                     + " ".join(f"agent-{a.id}" for a in sc.agents) + f" {VIEW}):\n"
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


def write_deploy(path: str, out: Path, clock: str = "lockstep") -> list[Path]:
    """Every deploy file of the scenario at ``path`` (compose, its overrides, the router's, k8s/) into ``out``."""
    files = {**compose_files(path, clock), **k8s_files(path, clock)}
    written = []
    for rel, text in files.items():
        f = out / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
        written.append(f)
    return written
