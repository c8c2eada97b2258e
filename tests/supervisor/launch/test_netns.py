"""The cluster's namespaces for real: TCP across the bridge, a link cut and restored, tbf's rate,
and nothing left behind after a close, a crash of the creator, or a kill of what runs inside."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from supervisor.launch.netns import Cluster, namespaces, sweep

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="network namespaces need root")

ROOT = Path(__file__).resolve().parents[3]
PORT = 7000  # every namespace has its own ports: no clash with the host or another test
# tbf lets through its rate plus the first bucket; TCP's headers take about 4 % of the wire.
RATE_TOLERANCE = (0.75, 1.10)


def _probe(member, *args: str, wait: bool = True):
    cmd = [*member.prefix(), sys.executable, "-m", "tests.supervisor.launch.probe", *args]
    if wait:
        return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=20).stdout.strip()
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "listening"
    return p


def _stop(p: subprocess.Popen) -> None:
    p.send_signal(signal.SIGKILL)
    p.wait()


def test_members_talk_over_the_bridge_and_a_cut_is_real():
    with Cluster() as c:
        a, b = c.add("a"), c.add("b")
        assert a.address != b.address
        server = _probe(b, "echo", str(PORT), wait=False)
        try:
            assert _probe(a, "connect", b.address, str(PORT)) == "ok"
            c.set_link("a", up=False)  # a's own interface: no route, a connect fails at once
            assert _probe(a, "connect", b.address, str(PORT)) == "ENETUNREACH"
            c.set_link("a", up=True)
            assert _probe(a, "connect", b.address, str(PORT)) == "ok"
            c.set_link("b", up=False)  # the far end down: a's SYNs go into the bridge and are lost
            assert _probe(a, "connect", b.address, str(PORT)) == "ETIMEDOUT"
            c.set_link("b", up=True)
            assert _probe(a, "connect", b.address, str(PORT)) == "ok"
        finally:
            _stop(server)
        names = {a.netns, b.netns, c.hub}
        assert names <= set(namespaces())
    assert not names & set(namespaces())


def test_tbf_caps_the_rate():
    kbit = 2000
    with Cluster() as c:
        a, b = c.add("a"), c.add("b")
        c.limit("a", kbit)
        sink = _probe(b, "sink", str(PORT), wait=False)
        try:
            _probe(a, "source", b.address, str(PORT), "1.5")
            measured = json.loads(sink.communicate(timeout=10)[0])
        finally:
            sink.kill()
        rate = measured["bytes"] * 8 / 1000 / measured["seconds"]
        print(f"tbf at {kbit} kbit/s: {rate:.0f} kbit/s measured")
        assert RATE_TOLERANCE[0] * kbit < rate < RATE_TOLERANCE[1] * kbit, rate
        counts = c.tbf_counts("a")  # the payload passed a's egress, with its headers; the acks came back
        assert counts["egress"]["bytes"] > measured["bytes"] and counts["egress"]["overlimits"] > 0
        assert 0 < counts["ingress"]["bytes"] < counts["egress"]["bytes"]


def test_close_kills_what_still_runs_inside():
    with Cluster() as c:
        a = c.add("a")
        sleeper = subprocess.Popen([*a.prefix(), "sleep", "60"])
        time.sleep(0.2)
    assert sleeper.wait(timeout=5) == -signal.SIGKILL
    assert a.netns not in namespaces()


def test_sweep_removes_what_a_killed_creator_left():
    """A launcher SIGKILLed with a process still running in its namespace: the next sweep kills the
    orphan and removes the namespaces."""
    code = ("import os, signal, subprocess; from supervisor.launch.netns import Cluster; c = Cluster(); c.open(); "
            "a = c.add('a'); s = subprocess.Popen([*a.prefix(), 'sleep', '60'], stdout=subprocess.DEVNULL, "
            "stderr=subprocess.DEVNULL); "
            "print(c.tag, s.pid, flush=True); os.kill(os.getpid(), signal.SIGKILL)")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=20)
    tag, orphan = p.stdout.split()
    assert p.returncode == -signal.SIGKILL
    left = [n for n in namespaces() if n.startswith(tag + "-")]
    assert len(left) == 2  # hub and a
    assert _running(int(orphan))
    assert set(left) <= set(sweep())
    assert not [n for n in namespaces() if n.startswith(tag + "-")]
    for _ in range(50):
        if not _running(int(orphan)):
            break
        time.sleep(0.02)
    assert not _running(int(orphan))


def _running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's reaper may be slow to reap, or not reap at all)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_live_run_is_not_swept():
    with Cluster() as c:
        c.add("a")
        assert not set(sweep()) & {c.hub, c.members["a"].netns}
        assert c.hub in namespaces()


def test_without_root_one_line_and_an_error():
    code = "from supervisor.launch.netns import require_root; require_root('dnmpc cluster')"
    # unshare --user: uid 65534 without CAP_SYS_ADMIN on the host, the checkout still readable wherever it lies
    p = subprocess.run(["unshare", "--user", sys.executable, "-c", code],
                       cwd=ROOT, capture_output=True, text=True, timeout=20)
    assert p.returncode != 0
    assert "NeedsRoot: dnmpc cluster: needs root" in p.stderr
