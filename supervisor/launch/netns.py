"""Network namespaces for a local cluster: one per process, a bridge between them, links to cut.

Nothing on the host changes: the bridge and every bridge-side veth end live
in a hub namespace of the run's own; each member (supervisor, agent, router)
gets a namespace with its veth end ``eth0`` and an address on the bridge's
subnet. Namespaces are flat in Linux, so "inside the hub" means wired
through it, not nested.

Every namespace of a run is named ``dnmpc-<pid>-<start>-<label>``, after the
pid and start time (/proc/<pid>/stat) of the process that made it, so a
run's leftovers can be told from a live run's: :func:`sweep` removes the
namespaces (and kills the processes in them) of every creator that is gone,
which cleans up after a launcher that was SIGKILLed. A normal end, Ctrl-C or
SIGTERM go through :meth:`Cluster.close`.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import signal
import subprocess
from dataclasses import dataclass

PREFIX = "dnmpc-"
SUBNET = ipaddress.ip_network("10.77.0.0/24")  # private to the run's namespaces: no clash with the host's
BRIDGE = "br0"
IFNAME = "eth0"  # a member's interface, in its own namespace
_NAME = re.compile(rf"^{PREFIX}(\d+)-(\d+)-[a-z0-9-]+$")
_LABEL = re.compile(r"^[a-z0-9-]{1,32}$")
# tbf: a bucket of 20 ms at the rate (never below two full frames, or nothing passes) and a
# queue of at most 200 ms, beyond which packets drop and TCP backs off as on a real slow link.
TBF_BURST_S = 0.02
TBF_MIN_BURST_BYTES = 2 * 1514
TBF_LATENCY_MS = 200


class NetnsError(RuntimeError):
    """An ip/tc command failed: the command and what it printed."""


class NeedsRoot(RuntimeError):
    pass


def require_root(command: str) -> None:
    """Raise :class:`NeedsRoot` (one line for the user) unless this process is root."""
    if os.geteuid() != 0:
        raise NeedsRoot(f"{command}: needs root (network namespaces); run it as root, e.g. with sudo")


def _run(*args: str) -> str:
    proc = subprocess.run(args, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NetnsError(f"{' '.join(args)}: {proc.stderr.strip() or f'exit code {proc.returncode}'}")
    return proc.stdout


def _start_time(pid: int) -> int | None:
    """The start time (clock ticks since boot) of process ``pid``, None if there is none."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def namespaces() -> list[str]:
    """Every network namespace of any dnmpc run on this machine."""
    names = [line.split()[0] for line in _run("ip", "netns", "list").splitlines() if line.strip()]
    return [n for n in names if _NAME.match(n)]


def _remove(name: str) -> None:
    """Kill what still runs in namespace ``name`` (a namespace lives as long as its processes), delete it."""
    pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True).stdout.split()
    for pid in pids:
        try:
            os.kill(int(pid), signal.SIGKILL)
        except ProcessLookupError:
            pass
    subprocess.run(["ip", "netns", "del", name], capture_output=True)


def sweep() -> list[str]:
    """Remove the namespaces of runs whose creating process is gone; the names removed."""
    gone = []
    for name in namespaces():
        pid, start = map(int, _NAME.match(name).groups())
        if _start_time(pid) != start:
            _remove(name)
            gone.append(name)
    return gone


def set_link(netns: str, up: bool) -> None:
    """Bring the interface of a member's namespace up or down: down, its route goes and every packet
    to or from it is lost (a connect fails at once; TCP retransmits into nothing)."""
    _run("ip", "-n", netns, "link", "set", IFNAME, "up" if up else "down")


def member_netns(tag: str, label: str) -> str:
    """The namespace of member ``label`` of the cluster ``tag`` (what the supervisor is told)."""
    return f"{tag}-{label}"


@dataclass(frozen=True)
class Member:
    """One process's namespace: its name, the bridge-side end of its veth pair, its address."""

    label: str
    netns: str
    port: str  # the veth end on the bridge, in the hub namespace
    address: str

    def prefix(self) -> list[str]:
        """The command prefix that runs a command in this namespace."""
        return ["ip", "netns", "exec", self.netns]


class Cluster:
    """A hub namespace with a bridge, and one namespace per member wired to it by a veth pair.

    Use it as a context manager: closing it removes every namespace it made and whatever
    still runs in them.
    """

    def __init__(self):
        require_root("dnmpc cluster")
        pid = os.getpid()
        self.tag = f"{PREFIX}{pid}-{_start_time(pid)}"
        self.hub = f"{self.tag}-hub"
        self.members: dict[str, Member] = {}
        self._hosts = SUBNET.hosts()

    def __enter__(self) -> Cluster:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        sweep()
        _run("ip", "netns", "add", self.hub)
        try:
            _run("ip", "-n", self.hub, "link", "add", BRIDGE, "type", "bridge")
            _run("ip", "-n", self.hub, "link", "set", BRIDGE, "up")
        except NetnsError:
            self.close()
            raise

    def add(self, label: str) -> Member:
        """A new namespace for ``label`` (e.g. "supervisor", "agent-3"), wired to the bridge and up."""
        if not _LABEL.match(label) or label == "hub" or label in self.members:
            raise ValueError(f"member label: {label!r} must be new, not 'hub', and of a-z, 0-9, '-'")
        m = Member(label=label, netns=member_netns(self.tag, label), port=f"p{len(self.members) + 1}",
                   address=str(next(self._hosts)))
        self.members[label] = m  # before the first command: close() removes it even half made
        _run("ip", "netns", "add", m.netns)
        _run("ip", "-n", self.hub, "link", "add", m.port, "type", "veth", "peer", "name", IFNAME, "netns", m.netns)
        _run("ip", "-n", self.hub, "link", "set", m.port, "master", BRIDGE, "up")
        _run("ip", "-n", m.netns, "addr", "add", f"{m.address}/{SUBNET.prefixlen}", "dev", IFNAME)
        _run("ip", "-n", m.netns, "link", "set", IFNAME, "up")
        _run("ip", "-n", m.netns, "link", "set", "lo", "up")
        return m

    def set_link(self, label: str, up: bool) -> None:
        set_link(self.members[label].netns, up)

    def limit(self, label: str, kbit: float) -> None:
        """Cap the member's link at ``kbit`` kbit/s both ways: tbf on both ends of its veth pair."""
        if not kbit > 0:
            raise ValueError(f"bandwidth_kbit: must be > 0, got {kbit}")
        m = self.members[label]
        burst = max(TBF_MIN_BURST_BYTES, round(kbit * 1000 / 8 * TBF_BURST_S))
        for ns, dev in ((m.netns, IFNAME), (self.hub, m.port)):
            _run("tc", "-n", ns, "qdisc", "replace", "dev", dev, "root", "tbf", "rate", f"{kbit}kbit",
                 "burst", str(burst), "latency", f"{TBF_LATENCY_MS}ms")

    def tbf_counts(self, label: str) -> dict[str, dict[str, int]]:
        """What tbf passed and dropped on the member's link: ``egress`` from it, ``ingress`` to it
        (the bridge port's egress); bytes, packets, drops, overlimits (queued for want of tokens)."""
        m = self.members[label]
        out = {}
        for way, ns, dev in (("egress", m.netns, IFNAME), ("ingress", self.hub, m.port)):
            q = json.loads(_run("tc", "-n", ns, "-s", "-j", "qdisc", "show", "dev", dev))[0]
            out[way] = {k: int(q[k]) for k in ("bytes", "packets", "drops", "overlimits")}
        return out

    def close(self) -> None:
        """Remove every namespace of this cluster (members first, then the hub) and what runs in them."""
        for m in self.members.values():
            _remove(m.netns)
        _remove(self.hub)
        self.members = {}
