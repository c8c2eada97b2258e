"""Real fleet runs: `dnmpc up` starts the supervisor and one OS process per agent on loopback Zenoh."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.process import EXIT_SUPERVISOR_LOST
from supervisor.runtime.recorder import read_events
from supervisor.scenario.files import load_any
from tests.helpers import line_fleet, scenario_variant

pytestmark = pytest.mark.integration
V5 = pytest.mark.xdist_group("v5")  # under xdist, one worker runs v5_run once for every test that uses it
RUN_TIMEOUT_S = 300


def up(scenario: str, out: Path, duration: float) -> subprocess.CompletedProcess:
    """A run without its figures (2 s of CPU a run): `dnmpc report` draws v5's below."""
    return subprocess.run([sys.executable, "-m", "supervisor.cli", "up", scenario, "--duration", str(duration),
                           "--out", str(out), "--no-figures"], capture_output=True, text=True, timeout=RUN_TIMEOUT_S)


@pytest.fixture(scope="module")
def v5() -> Path:
    return Path("scenarios/v5.toml")


@pytest.fixture(scope="module")
def v5_run(tmp_path_factory, v5):
    out = tmp_path_factory.mktemp("v5")
    r = up(str(v5), out, 3.0)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads((out / "summary.json").read_text()), read_events(out / "events.jsonl")


@pytest.fixture
def triangle() -> Path:
    return Path("scenarios/triangle.toml")


@V5
def test_packets_flow_only_along_graph_edges(v5_run):
    out, summary, events = v5_run
    sc = load_any("scenarios/v5.toml")
    allowed = {(src, dst) for dst, srcs in sc.receives_from().items() for src in srcs}
    seen = {(e["src"], e["dst"]) for e in events if e["ev"] == "packet"}
    assert seen == allowed  # every edge used, no other pair: 2 -> 4 yes, 4 -> 2 no
    assert (4, 2) not in seen and (2, 4) in seen


@V5
def test_report_has_the_small_gain_margins_the_summary_judges(v5_run):
    out, s, _ = v5_run
    margins = json.loads((out / "small_gain.json").read_text())
    sc = load_any("scenarios/v5.toml")
    assert set(margins) == {str(i) for i, js in sc.receives_from().items() if js}  # every agent with neighbours
    every = [m for v in margins.values() for m in v["margin"]]
    lead = margins[str(sc.leader)]["margin"]
    assert s["small_gain"]["leader"] == sc.leader and len(lead) > 0
    assert s["small_gain"]["min_margin"] == pytest.approx(min(every))
    assert s["small_gain"]["leader_holds"] == (min(lead) > 0)
    assert all(np.diff(v["t"]).min() > 0 for v in margins.values() if len(v["t"]) > 1)  # one per instant


@V5
def test_report_regenerates_the_summary_from_the_log_and_the_scenario_copy(v5_run, v5, tmp_path):
    out, s, _ = v5_run
    assert (out / "scenario.toml").read_text() == v5.read_text()  # what ran is kept
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    spoiled = {**s, "formation_error": {"final": None, "rms_after_settle": None}, "small_gain": {},
               "compression": {"codec": "raw64", "ratio": None, "max_error": 0.5}, "faults": []}
    (copy / "summary.json").write_text(json.dumps(spoiled))
    (copy / "small_gain.json").unlink()
    assert not (copy / "index.html").exists()  # the run drew no figures: the report draws them all
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "report", str(copy)], capture_output=True, text=True,
                       timeout=RUN_TIMEOUT_S)
    assert r.returncode == 0, r.stderr
    again = json.loads((copy / "summary.json").read_text())
    for key in ("formation_error", "small_gain", "faults"):
        assert again[key] == s[key], key
    assert again["compression"] == {**s["compression"], "max_error": 0.5}  # the supervisor's count is kept
    assert again["packets"] == s["packets"]
    for name in ("trajectory", "states", "distances", "delays", "controls_costs", "small_gain"):
        assert (copy / f"{name}.svg").stat().st_size > 10_000, name
    assert 'data-figure="small_gain"' in (copy / "index.html").read_text()


@V5
def test_summary_contract_and_processes(v5_run):
    _, s, _ = v5_run
    for key in ("scenario", "seed", "clock", "n_agents", "sim_time_s", "wall_time_s", "min_separation", "r_min",
                "collisions", "constraint_violations", "formation_error", "packets", "delay_s", "solve_ms",
                "deadline_misses", "solver_failures", "compression", "small_gain", "processes"):
        assert key in s
    pids = [p["pid"] for p in s["processes"]]
    assert len(pids) == 6 and len(set(pids)) == 6 and os.getpid() not in pids
    assert sorted(p["id"] for p in s["processes"] if p["role"] == "agent") == [1, 2, 3, 4, 5]
    assert all(p["exit_code"] == 0 for p in s["processes"]) and s["complete"] is True
    # Delays are what the scenario asked for: U(0.1, 0.6) s, all below Delta_bar = 1.67 s.
    assert 0.1 <= s["delay_s"]["p50"] <= 0.6 and s["delay_s"]["max"] <= 0.6
    assert s["packets"]["delivered"] > 0 and s["packets"]["lost_threshold"] == 0
    assert s["collisions"] == 0 and s["min_separation"] >= s["r_min"]
    for pid in pids:  # every process is gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_killing_an_agent_stops_the_run(tmp_path, triangle):
    """The launcher notices a dead agent, stops every process and exits non-zero."""
    proc = subprocess.Popen([sys.executable, "-m", "supervisor.cli", "up", str(triangle),
                             "--duration", "120", "--out", str(tmp_path), "--no-figures"], stderr=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + RUN_TIMEOUT_S
    agent_pid = None
    for line in proc.stderr:  # wait on the event (an agent says it is ready), not on a fixed sleep
        if "[agent 2] agent 2 ready (pid" in line:
            agent_pid = int(line.rsplit("pid ", 1)[1].rstrip(")\n"))
            break
        assert time.monotonic() < deadline
    assert agent_pid is not None
    os.kill(agent_pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 1
    assert "dnmpc up: agent 2 exited with code -9; stopping the run" in err


@pytest.mark.alone  # beacon transit under test: a parallel worker's fleet beside it delays the beacons
def test_wall_clock_mode_paces_simulated_time(tmp_path, triangle):
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "up", str(triangle), "--clock", "wall",
                        "--rtf", "2", "--duration", "3", "--out", str(tmp_path / "run"), "--no-figures"],
                       capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["clock"] == "wall"
    # Paced: 3 simulated seconds at twice real time cannot take less than 1.5 s of wall time.
    assert s["wall_time_s"] >= 1.5
    # Every sampling instant of the three agents (30 each) was answered or, when an agent fell behind
    # and skipped it, counted as missed (D22); nothing waits in wall mode, so the answers to the last
    # instants may still be in flight when the run ends: one per agent.
    assert s["solves"] <= 90 and s["deadline_misses"] <= 90
    assert s["solves"] + s["deadline_misses"] >= 87
    assert s["collisions"] == 0
    # Each agent reads its own clock and estimates its offset from beacons that take time to arrive
    # (loopback, plus waiting for the agent's thread while it solves; times rtf on the reference
    # scale): never exact, and within a fifth of a sampling time (0.9 ms measured at rtf 1 alone,
    # 6.5 ms at rtf 2 under the test suite's load).
    assert 0 < s["clock_sync"]["offset_error_max"] < 0.2 * 0.1


KILL_T, RESTART_T, STALL_T, STALL_S, RUN_S = 1.5, 3.0, 3.5, 2.0, 4.5  # the stall outlasts the 1.5 s timeout
FAULTS = f"""
[[faults]]
t = {KILL_T}
action = "kill_agent"
id = 3
restart_at = {RESTART_T}

[[faults]]
t = {STALL_T}
action = "stall_supervisor"
seconds = {STALL_S}
"""


def test_scheduled_kill_restart_and_supervisor_stall(tmp_path, triangle):
    """Agent 3 is SIGKILLed at 1.5 s and started again at 3 s; the supervisor stalls at 3.5 s for longer
    than the agents' timeout. The fleet stays apart, the summary records it all."""
    scenario = scenario_variant(tmp_path, str(triangle), "[uncertainty]", FAULTS + "\n[uncertainty]")
    scenario = scenario_variant(tmp_path, str(scenario), 'codec = "nnlm:8"',
                                'codec = "nnlm:8"\nsupervisor_timeout = 1.5', name="faults.toml")
    r = up(str(scenario), tmp_path / "run", RUN_S)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    events = read_events(tmp_path / "run" / "events.jsonl")
    kill = next(f for f in s["faults"] if f["action"] == "kill_agent")
    restart = next(f for f in s["faults"] if f["action"] == "restart_agent")
    threes = [p for p in s["processes"] if p["role"] == "agent" and p["id"] == 3]
    assert [p["pid"] for p in threes] == [kill["pid"], restart["pid"]] and kill["pid"] != restart["pid"]
    assert threes[0]["exit_code"] == -signal.SIGKILL and threes[1]["exit_code"] == 0
    assert (kill["t"], restart["t"]) == pytest.approx((KILL_T, RESTART_T))
    assert 0 < restart["rejoin_s"] <= 2 * 0.1  # within two of its sampling times
    t3 = [e["t"] for e in events if e["ev"] == "control" and e["id"] == 3]
    assert not [t for t in t3 if KILL_T < t < RESTART_T] and min(t for t in t3 if t > RESTART_T) <= RESTART_T + 2 * 0.1
    # without its controller the vehicle has no thrust: its speed decays by drag, v e^(-mu1 t / m)
    states = {round(e["t"], 2): e["x"] for e in events if e["ev"] == "state"}
    v = {t: float(np.hypot(*states[t]["3"][3:5])) for t in (KILL_T, RESTART_T)}
    assert v[RESTART_T] == pytest.approx(v[KILL_T] * np.exp(-0.15 / 0.75 * (RESTART_T - KILL_T)), rel=0.02)
    assert s["collisions"] == 0 and s["min_separation"] >= s["r_min"]
    assert s["packets"]["lost_down"] > 0  # deliveries due to agent 3 while it was down
    stall = next(f for f in s["faults"] if f["action"] == "stall_supervisor")
    assert stall["t"] == pytest.approx(STALL_T) and stall["seconds"] == STALL_S
    said = {f["id"] for f in s["faults"] if f["action"] == "agent_safe_stop"}
    assert said == {1, 2, 3}  # every agent fell back and said so, and came back: all exit 0 at the end
    assert all(p["exit_code"] == 0 for p in s["processes"] if p["pid"] != kill["pid"]) and s["complete"] is True
    assert s["sim_time_s"] == pytest.approx(RUN_S) and s["solver_failures"] <= 0.01 * s["solves"]


def test_killed_supervisor_leaves_an_incomplete_summary_and_agents_fall_back(tmp_path):
    """A scheduled SIGKILL of the supervisor: one line says so; the agents fall back, say so and exit
    with EXIT_SUPERVISOR_LOST by themselves (`dnmpc up` does not stop them); the log is intact."""
    scenario = scenario_variant(tmp_path, "scenarios/triangle.toml", "[uncertainty]",
                                '[[faults]]\nt = 2.0\naction = "kill_supervisor"\n\n[uncertainty]')
    scenario = scenario_variant(tmp_path, str(scenario), 'codec = "nnlm:8"',
                                'codec = "cheb:8"\nsupervisor_timeout = 1.0', name="killed.toml")
    r = up(str(scenario), tmp_path / "run", 5.0)
    assert r.returncode == 0, r.stderr[-3000:]  # the schedule asked for it
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["complete"] is False and s["sim_time_s"] == pytest.approx(2.0)
    sup = next(p for p in s["processes"] if p["role"] == "supervisor")
    assert sup["exit_code"] == -signal.SIGKILL
    said = [line for line in r.stderr.splitlines() if line.startswith("dnmpc up: supervisor")]
    assert len(said) == 1 and "exit code -9" in said[0]
    assert [p["exit_code"] for p in s["processes"] if p["role"] == "agent"] == [EXIT_SUPERVISOR_LOST] * 3
    assert "ignored SIGINT" not in r.stderr
    assert {f["id"] for f in s["faults"] if f["action"] == "agent_safe_stop"} == {1, 2, 3}
    events = read_events(tmp_path / "run" / "events.jsonl")  # the log up to the kill survives
    assert max(e["t"] for e in events if e["ev"] == "state") == pytest.approx(2.0, abs=0.1)


@V5
def test_lockstep_runs_are_reproducible_from_the_seed(v5_run, v5, tmp_path):
    """The same scenario and seed again, in this process (supervisor/runtime/inprocess.py: one fixed
    order, no processes to start): the same plants to the last bit and the same packet fates, whatever
    order the five agents' plans reached the real run's supervisor in."""
    from supervisor.runtime.inprocess import configs, run

    _, _, first = v5_run
    run(*configs(load_any(str(v5)), tmp_path, 3.0))
    again = read_events(tmp_path / "events.jsonl")
    states = lambda ev: [e["x"] for e in ev if e["ev"] == "state"]  # noqa: E731
    fates = lambda ev: sorted((e["t"], e["src"], e["dst"], e["fate"], e["delay"]) for e in ev if e["ev"] == "packet")  # noqa: E731
    assert len(states(first)) == 31 and states(again) == states(first)
    assert fates(again) == fates(first)


def test_ten_agents_end_with_exit_0_and_a_complete_summary(tmp_path):
    """Every agent exits 0 after the stop message, `dnmpc up` waits for the supervisor's summary."""
    r = up(str(line_fleet(tmp_path, 10)), tmp_path / "run", 1.0)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["complete"] is True and s["n_agents"] == 10 and s["solves"] == 10 * 10
    assert [p["exit_code"] for p in s["processes"]] == [0] * 11
    assert "stopping the run" not in r.stderr
    assert not (tmp_path / "run" / "index.html").exists() and (tmp_path / "run" / "events.parquet").exists()
