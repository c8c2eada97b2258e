"""`dnmpc cluster up` for real: the triangle with agent 3's link cut for 2 s, and nothing left behind
after a normal end, a Ctrl-C, a SIGTERM or a killed agent."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from supervisor.launch.netns import namespaces
from supervisor.runtime.recorder import read_events
from tests.helpers import scenario_variant

ROOT = Path(__file__).resolve().parents[3]
RUN_TIMEOUT_S = 120
T = 0.1  # the triangle's sampling time
# cheb:8 instead of the shipped nnlm:8: the agents encode faster, what the test is about stays.
FAST = ('codec = "nnlm:8"', 'codec = "cheb:8"')
# a cap far above what the agent sends (about 50 kbit/s): tbf counts its traffic and changes nothing
CUT = ("[uncertainty]", "[[network.links]]\nagent = 3\ncut = [[1.0, 3.0]]\nbandwidth_kbit = 2000\n\n[uncertainty]")

pytestmark = pytest.mark.integration
needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="network namespaces need root")


def _scenario(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    path = Path("scenarios/triangle.toml")
    for k, (old, new) in enumerate(edits):
        path = scenario_variant(tmp_path, str(path), old, new, name=f"s{k}.toml")
    return path


def _left(pid: int) -> list[str]:
    """The namespaces still there of the cluster the launcher ``pid`` made."""
    return [n for n in namespaces() if n.startswith(f"dnmpc-{pid}-")]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@needs_root
def test_a_cut_link_takes_agent_3_down_and_it_rejoins(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "supervisor.cli", "cluster", "up", str(_scenario(tmp_path, FAST, CUT)),
                          "--duration", "4", "--out", str(out), "--no-figures"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    _, err = p.communicate(timeout=RUN_TIMEOUT_S)
    assert p.returncode == 0, err[-3000:]
    assert not _left(p.pid)
    s = json.loads((out / "summary.json").read_text())
    assert not [q for q in s["processes"] if _alive(q["pid"])]
    assert s["collisions"] == 0 and s["min_separation"] >= s["r_min"]
    # each process had its own address on the bridge, the agents connected to the supervisor's
    addresses = [m["address"] for m in s["cluster"]["members"].values()]
    assert len(set(addresses)) == 4
    cap = s["cluster"]["caps"]["agent-3"]  # its plans and controls went out through tbf, the rest came in
    assert cap["kbit"] == 2000 and cap["egress"]["packets"] > 0 and cap["ingress"]["packets"] > 0
    assert s["network_real"]["bandwidth_kbit"] == {"3": 2000}
    real = s["network_real"]
    assert real["n_cuts"] == 1 and real["reconnections"] == 1  # counted
    cut = real["cuts"][0]
    assert (cut["id"], cut["start"], cut["end"], cut["lost_t"], cut["back_t"]) == (3, 1.0, 3.0, 1.0, 3.0)
    assert cut["detect_wall_s"] <= 1.5  # the 1 s Zenoh lease of the cluster, less a keep-alive
    assert cut["rejoin_wall_s"] <= 1.0  # its session back within 1 s of the link's return
    assert 0 < cut["rejoin_s"] <= 2 * T and cut["lost_down"] > 0
    actions = [(f["action"], f["t"]) for f in s["faults"] if f.get("id") == 3]
    assert actions == [("link_cut", 1.0), ("link_restored", 3.0)]
    events = read_events(out / "events.jsonl")
    t3 = [e["t"] for e in events if e["ev"] == "control" and e["id"] == 3]
    assert not [t for t in t3 if 1.0 < t < 3.0] and min(t for t in t3 if t > 3.0) <= 3.0 + 2 * T
    # fallen back: without thrust its speed decays by drag alone, v e^(-mu1 t / m) (as a killed agent's)
    states = {round(e["t"], 2): e["x"] for e in events if e["ev"] == "state"}
    v = {t: float(np.hypot(*states[t]["3"][3:5])) for t in (1.0, 3.0)}
    assert v[3.0] == pytest.approx(v[1.0] * np.exp(-0.15 / 0.75 * 2.0), rel=0.02)


@needs_root
def test_through_the_router_over_mutual_tls_and_its_access_control(tmp_path):
    """The router listens on TLS alone, with the deploy's ACL: plans, controls and measurements pass."""
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "supervisor.cli", "cluster", "up", str(_scenario(tmp_path, FAST)),
                        "--router", "--duration", "0.5", "--out", str(out), "--no-figures"], cwd=ROOT,
                       capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert p.returncode == 0, p.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    router = s["cluster"]["members"]["router"]["address"]
    assert s["cluster"]["router"] and s["cluster"]["endpoint"] == f"tls/{router}:7447"
    assert sorted((q["role"], q["id"], q["exit_code"]) for q in s["processes"]) == [
        ("agent", 1, 0), ("agent", 2, 0), ("agent", 3, 0), ("router", 0, 0), ("supervisor", 0, 0)]
    controls = {e["id"] for e in read_events(out / "events.jsonl") if e["ev"] == "control"}
    assert controls == {1, 2, 3} and s["packets"]["delivered"] > 0 and s["packets"]["rejected"] == 0
    assert not (out / "index.html").exists() and (out / "events.parquet").exists()  # --no-figures, as `dnmpc up`


def _until_running(p: subprocess.Popen) -> None:
    for line in p.stderr:  # the supervisor's line once every agent is up: the run is under way
        if "agents ready" in line:
            return
    raise AssertionError("the run ended before it started")


@needs_root
@pytest.mark.parametrize("how", ["ctrl-c", "sigterm", "kill agent"])
def test_nothing_is_left_after_an_interrupted_run(tmp_path, how):
    """Ctrl-C runs with the router: everyone connects through it, and it goes with the rest."""
    out, router = tmp_path / "run", how == "ctrl-c"
    p = subprocess.Popen([sys.executable, "-m", "supervisor.cli", "cluster", "up", str(_scenario(tmp_path, FAST)),
                          "--duration", "30", "--out", str(out), "--no-figures", *(["--router"] if router else [])],
                         cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _until_running(p)
        assert len(_left(p.pid)) == 5 + router  # hub, supervisor, three agents (and the router)
        if how == "ctrl-c":  # the terminal's SIGINT reaches the whole process group
            os.killpg(p.pid, signal.SIGINT)
        elif how == "sigterm":
            p.send_signal(signal.SIGTERM)
        else:  # a crash of one process: SIGKILL agent 2, found in its namespace
            ns = next(n for n in _left(p.pid) if n.endswith("-agent-2"))
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout.split()
            assert len(pids) == 1
            os.kill(int(pids[0]), signal.SIGKILL)
        p.stderr.read()
        code = p.wait(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert code == (1 if how == "kill agent" else 130)
    assert not _left(p.pid)
    s = json.loads((out / "summary.json").read_text())
    assert len(s["processes"]) == 4 + router and not [q for q in s["processes"] if _alive(q["pid"])]


# Not root, yet reading the checkout wherever it lies (a 0700 folder too): a user namespace of its own
# makes us uid 65534 without CAP_SYS_ADMIN on the host, with our files still ours.
NOT_ROOT = ["unshare", "--user"]


def test_without_root_one_line_and_an_error():
    cmd = [sys.executable, "-m", "supervisor.cli", "cluster", "up", "scenarios/triangle.toml"]
    if os.geteuid() == 0:
        cmd = [*NOT_ROOT, *cmd]
    with tempfile.TemporaryDirectory() as home:  # nobody's, for matplotlib's cache
        os.chmod(home, 0o777)
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60, env={**os.environ, "HOME": home})
    assert p.returncode == 1
    assert p.stderr.splitlines() == ["dnmpc: error: dnmpc cluster up: needs root (network namespaces); run it as "
                                     "root, e.g. with sudo"]
