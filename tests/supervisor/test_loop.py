"""The supervisor and the agents over the in-memory transport (bus/transport.py): the real run loop,
real agents and real solvers in one process, in threads, without Zenoh or OS processes."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agents.process import EXIT_SUPERVISOR_LOST, _Process
from bus.envelope import Opener, Sealer
from bus.keys import RunKeys
from bus.messages import SUPERVISOR_LOST, Measurement, decode_control, encode_measurement
from bus.transport import Inbox, MemoryTransport
from supervisor.runtime.inprocess import run_core
from supervisor.runtime.recorder import read_events
from supervisor.scenario.files import load_any, load_fleet
from supervisor.scenario.fleet_config import agent_config, supervisor_config
from tests.helpers import scenario_variant

pytestmark = pytest.mark.long  # fleets in threads: seconds of CPU each, started early in the parallel lane
RUN = "mem"


def run_fleet(tmp_path: Path, duration: float, clock: str = "lockstep", wrap=None,
              scenario: Path | None = None) -> tuple[dict, list[dict]]:
    """A scenario (default: the triangle on nnlm:8) for ``duration`` simulated seconds: the supervisor's
    counters and event log; ``wrap(proc)`` may alter an agent."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    sc = load_fleet(scenario or Path("scenarios/triangle.toml"))
    out = tmp_path / "run"
    core = run_core(supervisor_config(sc, "memory", RUN, out, sc.seed, duration, clock),
                    [agent_config(sc, a.id, "memory", RUN) for a in sc.agents], wrap)
    return core, read_events(out / "events.jsonl")


def test_lockstep_over_memory_answers_every_instant_and_repeats_exactly(tmp_path):
    core, ev = run_fleet(tmp_path / "a", 1.0)
    assert core["solves"] == 3 * 10 and core["solver_failures"] == 0
    p = core["packets"]
    assert p["sent"] == 30 and p["delivered"] + p["lost_threshold"] == 2 * p["sent"]  # two receivers each
    assert core["clock_offset_error_max"] <= 1e-9 and core["deadline_misses"] == 0
    _, again = run_fleet(tmp_path / "b", 1.0)
    states = lambda e: [x["x"] for x in e if x["ev"] == "state"]  # noqa: E731
    assert len(states(ev)) == 11 and states(again) == states(ev)  # same seed, same plants to the bit


def test_wall_mode_counts_every_instant_a_stalled_agent_misses(tmp_path):
    """Agent 2 stalls 0.55 s at its third instant: at T = 0.1 at least 5 instants pass unanswered
    (a late control counted once before D22)."""
    def stall_agent_2(proc):
        if proc.cfg.id != 2:
            return
        step, calls = proc.agent.step, []

        def slow(t, x):
            calls.append(t)
            if len(calls) == 3:
                time.sleep(0.55)
            return step(t, x)
        proc.agent.step = slow

    core, ev = run_fleet(tmp_path, 1.5, clock="wall", wrap=stall_agent_2)
    late2 = sum(e["late"] for e in ev if e["ev"] == "control" and e["id"] == 2)
    assert late2 >= 1 and core["deadline_misses"] >= 5


@pytest.fixture
def lone_agent(tmp_path):
    """Agent 1 of the triangle with a 0.3 s supervisor timeout, and a supervisor token to take away."""
    sc = load_fleet(Path("scenarios/triangle.toml"))
    hub = MemoryTransport()
    keys = RunKeys(RUN)
    token = hub.token(keys.alive("supervisor"))
    controls = Inbox(hub, keys.control(1))
    proc = _Process(dataclasses.replace(agent_config(sc, 1, "memory", RUN), silence_s=0.3), hub)
    result = {}
    thread = threading.Thread(target=lambda: result.update(code=proc.run()), daemon=True)
    thread.start()
    return hub, keys, token, controls, thread, result


def test_an_agent_whose_supervisor_is_gone_stops_its_vehicle_and_exits(lone_agent):
    _, _, token, controls, thread, result = lone_agent
    token.undeclare()
    thread.join(timeout=2.0)
    assert not thread.is_alive() and result["code"] == EXIT_SUPERVISOR_LOST
    c = decode_control(Opener(None).open(*controls.get(timeout=0)))  # an insecure run's envelope
    assert c.source == SUPERVISOR_LOST and np.allclose(c.u, 0.0)  # the AUV's safe stop: thrust off


def test_an_agent_whose_supervisor_stalls_waits_and_stops_on_the_stop_message(lone_agent):
    hub, keys, _, controls, thread, result = lone_agent
    c = controls.get(timeout=2.0)  # its safe stop after 0.3 s of silence
    assert c is not None and decode_control(Opener(None).open(*c)).source == SUPERVISOR_LOST
    assert thread.is_alive()  # the supervisor's token is still there: a stall, not a death
    hub.publisher(keys.measure(1)).put(Sealer(None).seal(keys.measure(1), encode_measurement(
        Measurement(step=0, t_ref=0.0, x=(0.0,) * 6, n_deliveries=0, stop=True))))
    thread.join(timeout=2.0)
    assert result["code"] == 0


def test_delays_above_threshold_lose_everything_and_fleet_stays_safe(tmp_path):
    scenario = scenario_variant(tmp_path, str(Path("scenarios/triangle.toml")),
                                'delay = { dist = "uniform", low = 0.1, high = 0.6 }',
                                'delay = { dist = "uniform", low = 2.0, high = 3.0 }', name="late.toml")
    core, _ = run_fleet(tmp_path, 2.0, scenario=scenario)
    p = core["packets"]
    assert p["sent"] == 60 and p["delivered"] == 0 and p["lost_threshold"] == 2 * p["sent"]  # two receivers each
    assert core["collisions"] == 0 and core["min_separation"] >= core["r_min"]


def test_asymmetric_per_link_delays_and_random_loss(tmp_path):
    """1 -> 2 slow, 2 -> 1 fast, 3 -> 1 lossy: each link gets what the scenario says."""
    scenario = scenario_variant(
        tmp_path, str(Path("scenarios/triangle.toml")), "[uncertainty]",
        """[[network.links]]
from = 1
to = 2
delay = { dist = "constant", low = 0.5 }

[[network.links]]
from = 2
to = 1
delay = { dist = "constant", low = 0.1 }

[[network.links]]
from = 3
to = 1
loss = 0.5

[uncertainty]""", name="links.toml")
    _, events = run_fleet(tmp_path, 4.0, scenario=scenario)
    ev = [e for e in events if e["ev"] == "packet"]
    d12 = {e["delay"] for e in ev if (e["src"], e["dst"]) == (1, 2)}
    d21 = {e["delay"] for e in ev if (e["src"], e["dst"]) == (2, 1)}
    assert d12 == {0.5} and d21 == {0.1}
    fates31 = [e["fate"] for e in ev if (e["src"], e["dst"]) == (3, 1)]
    lost = fates31.count("lost_random") / len(fates31)
    assert 0.3 < lost < 0.7  # seeded run; a fresh seed leaves this band with probability < 2 % (40 packets)
    assert all(e["fate"] == "delivered" for e in ev if (e["src"], e["dst"]) != (3, 1))


def test_heterogeneous_agents_sample_on_their_own_periods(tmp_path):
    core, ev = run_fleet(tmp_path, 2.0, scenario=Path("scenarios/hetero.toml"))
    solves = {i: sum(1 for e in ev if e["ev"] == "control" and e["id"] == i) for i in (1, 2, 3)}
    assert solves == {1: 20, 2: 10, 3: 40}  # 2 s at T = 0.1, 0.2 and 0.05
    assert core["solver_failures"] == 0 and core["collisions"] == 0
    # The unicycle's plans (T = 0.05, 41 samples) and the slow AUV's (T = 0.2, 11) reach the others.
    sizes = {e["src"]: e["np"] for e in ev if e["ev"] == "packet"}
    assert sizes == {1: 21, 2: 11, 3: 41}


def test_agents_sample_on_their_own_clocks_and_estimate_offsets(tmp_path):
    """triangle.toml: agent 2's clock leads by 0.73 s and runs 2e-4 fast, agent 3's lags by 1.21 s."""
    core, ev = run_fleet(tmp_path, 2.0)
    sc = load_any("scenarios/triangle.toml")
    h = 0.01  # the supervisor's plant step: instants fall on its grid
    for a in sc.agents:
        got = [e["t"] for e in ev if e["ev"] == "control" and e["id"] == a.id][:5]
        k0 = int(np.ceil(a.clock.offset / 0.1 - 1e-9))
        want = [round(((k0 + k) * 0.1 - a.clock.offset) / (1 + a.clock.drift) / h) * h for k in range(5)]
        np.testing.assert_allclose(got, want, atol=1e-9)
    # Lockstep hands each agent its beacon without delay: the estimate is exact to rounding.
    assert core["clock_offset_error_max"] <= 1e-9
    assert core["packets"]["delivered"] > 0 and core["solver_failures"] == 0
