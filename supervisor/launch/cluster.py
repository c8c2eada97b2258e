"""`dnmpc cluster up`: `dnmpc up` with every process in a network namespace of its own.

The supervisor, each agent and (with ``router``) a Zenoh router each get a
namespace with one address on a bridge (supervisor/launch/netns.py); they talk
over real TCP across it; through the router, over the deploy's mutual TLS and access
control (deploy/zenoh/router-tls-acl.json5) with certificates of the run's own CA.
The scenario's real links are set here (tbf caps) and cut by the supervisor at
their simulated times. Every namespace goes at the end, on Ctrl-C, on SIGTERM, and
when any process dies; a SIGKILLed launcher's are swept by the next cluster run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from supervisor.deploy.router import router_config
from supervisor.launch.commands import ExitError
from supervisor.launch.launcher import Placement, up
from supervisor.launch.netns import Cluster
from supervisor.reports.summary_schema import Cap, ClusterInfo, ClusterMember, read_summary
from supervisor.runtime.network.real_links import agent_label

PORT = 7447  # every member has its own address: one well-known port suffices
# The Zenoh lease of every session in the cluster: a cut link is noticed after 0.75-1 s
# (keep-alives every lease/4) instead of Zenoh's 10 s (decisions D26).
LEASE_MS = 1000
MAKE_CERTS = Path(__file__).resolve().parents[2] / "deploy" / "make-certs.sh"


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def cluster_up(scenario_path: str, sc, seed: int, duration: float | None, out: Path, clock: str = "lockstep",
               rtf: float = 1.0, router: bool = False, insecure: bool = False, figures: bool = True) -> int:
    """Run the fleet scenario ``sc`` (loaded from ``scenario_path``) in a cluster; the launcher's exit code.
    ``figures``: draw the report at the end (as `dnmpc up`)."""
    if router and shutil.which("openssl") is None:
        raise ExitError("dnmpc cluster up --router: needs the openssl command (the router's mutual TLS certificates)")
    previous = signal.signal(signal.SIGTERM, _interrupt)  # SIGTERM stops the run as Ctrl-C does
    try:
        with Cluster() as net, tempfile.TemporaryDirectory(prefix="dnmpc-certs-") as certs:
            sup = net.add("supervisor")
            hub = net.add("router") if router else sup
            agents = {a.id: net.add(agent_label(a.id)) for a in sc.agents}
            for i, ln in sc.real_links.items():
                if ln.bandwidth_kbit is not None:
                    net.limit(agent_label(i), ln.bandwidth_kbit)
            prefix = {("supervisor", 0): tuple(sup.prefix())} | {
                ("agent", i): tuple(m.prefix()) for i, m in agents.items()}
            if router:
                prefix[("router", 0)] = tuple(hub.prefix())
            endpoint = f"tls/{hub.address}:{PORT}" if router else f"tcp/{hub.address}:{PORT}"
            placement = Placement(endpoint=endpoint, router=router, prefix=prefix,
                                  options=("--lease-ms", str(LEASE_MS)), supervisor_options=("--netns-tag", net.tag),
                                  **(_tls(sc, Path(certs), hub.address, endpoint) if router else {}))
            code = up(scenario_path, list(agents), sc.name, seed, duration, out, clock, rtf, sc.supervisor_timeout,
                      insecure, placement, figures=figures)
            caps = {agent_label(i): Cap(kbit=ln.bandwidth_kbit, **net.tbf_counts(agent_label(i)))
                    for i, ln in sc.real_links.items() if ln.bandwidth_kbit is not None}
            _describe(out, net, router, endpoint, caps)
            return code
    finally:
        signal.signal(signal.SIGTERM, previous)


def _tls(sc, certs: Path, address: str, endpoint: str) -> dict:
    """The router's mutual TLS and access control as deployed (deploy.router.router_config, on this
    endpoint, with certificates of a CA made for this run in the private ``certs``): Placement's fields."""
    names = ["router", "supervisor", *(f"agent-{a.id}" for a in sc.agents)]
    made = subprocess.run([str(MAKE_CERTS), str(certs), *names], env={**os.environ, "HOSTS": f"IP:{address}"},
                          capture_output=True, text=True, timeout=60)
    if made.returncode:
        raise ExitError(f"dnmpc cluster up --router: {MAKE_CERTS.name} exited with code {made.returncode}")
    (certs / "ca-key.pem").unlink()  # the CA signs this run's certificates and nothing after
    config = certs / "router.json5"
    config.write_text(json.dumps(router_config(sc, certs=str(certs), listen=endpoint), indent=1))
    return {"router_options": ("--config", str(config)), "tls_dir": str(certs)}


def _describe(out: Path, net: Cluster, router: bool, endpoint: str, caps: dict[str, Cap]) -> None:
    """The cluster in the summary: each member's namespace and address, what tbf did on capped links."""
    path = out / "summary.json"
    if not path.exists():
        return
    info = ClusterInfo(router=router, endpoint=endpoint, lease_ms=LEASE_MS, caps=caps, members={
        m.label: ClusterMember(netns=m.netns, address=m.address) for m in net.members.values()})
    read_summary(path).model_copy(update={"cluster": info}).write(path)
