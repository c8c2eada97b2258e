"""Own goals, way-points, an optional leader and reconfigurations in fleet scenarios: validated at
load with one line naming the field; resolved into what each agent tracks."""

from __future__ import annotations

import numpy as np
import pytest

from agents.agent import Agent
from supervisor.reports.summary import formation_errors
from supervisor.scenario.files import load_fleet, read_document, validate
from supervisor.scenario.fleet_config import agent_config
from supervisor.scenario.schema import ScenarioError


def swap8() -> dict:
    return read_document("scenarios/swap8.toml")


def with_agent(doc: dict, k: int, **changes) -> dict:
    agents = [dict(a) for a in doc["agents"]]
    agents[k].update(changes)
    for key in [key for key, v in changes.items() if v is None]:
        del agents[k][key]
    return {**doc, "agents": agents}


@pytest.mark.parametrize("change,match", [
    (lambda d: with_agent(d, 0, waypoints=[[1.0, 2.0]]), r"agents\.0: .*give goal or waypoints, not both"),
    (lambda d: with_agent(d, 2, goal=None), r"agents\.2: .*slot: needed by an agent without its own goal"),
    (lambda d: with_agent(d, 2, goal=None, slot=[0.0, 5.0]), r"without a leader every agent needs .*\[3\]"),
    (lambda d: with_agent(d, 1, goal=[1.0]), r"agents\.1\.goal: .*at least 2"),
    (lambda d: with_agent(d, 1, speed=None), r"agents\.1\.speed: agent 2 has a goal and there is no reference"),
    (lambda d: {**d, "reconfigure": [{"t": 5.0, "slots": {"2": [0.0, 1.0]}}]}, r"reconfigure\.0: .*needs a leader"),
])
def test_bad_goal_fields_are_one_line_naming_the_field(change, match):
    with pytest.raises(ScenarioError, match=match) as exc:
        validate(change(swap8()), "swap8")
    assert "\n" not in str(exc.value)


def test_reconfigure_checks_ids_and_order():
    doc = read_document("scenarios/reform.toml")
    bad = {**doc, "reconfigure": [{"t": 20.0, "slots": {"9": [0.0, 1.0]}}]}
    with pytest.raises(ScenarioError, match=r"reconfigure\.0\.slots: unknown agent ids \[9\]"):
        validate(bad, "reform")
    swapped = {**doc, "reconfigure": [{"t": 30.0, "slots": {"2": [0.0, 1.0]}}, {"t": 20.0, "slots": {"2": [1.0, 1.0]}}]}
    with pytest.raises(ScenarioError, match="reconfigure: entries must be in order of t"):
        validate(swapped, "reform")


def test_own_goal_is_a_path_from_the_start_that_holds_at_the_goal():
    sc = load_fleet("scenarios/swap8.toml")
    for a in sc.agents:
        cfg = agent_config(sc, a.id, "tcp/127.0.0.1:1", "r")
        path = cfg.reference
        np.testing.assert_allclose(path(0.0)[0, :2], a.x0[:2])
        end = path(1e4)[0]
        np.testing.assert_allclose(end[:2], a.goal, atol=1e-9)
        assert np.hypot(end[3], end[4]) < 1e-9  # at rest
        assert not any(np.any(s) for s in cfg.S)  # no formation between agents on their own goals


def test_reconfigured_slots_move_the_goal_and_the_alignment_at_t():
    sc = load_fleet("scenarios/reform.toml")
    agent = Agent(agent_config(sc, 2, "tcp/127.0.0.1:1", "r"))
    before, after = agent.slots_at(19.9), agent.slots_at(20.0)
    np.testing.assert_allclose(before[2], [-14.489, -3.882])
    np.testing.assert_allclose(after[2], [-10.607, 10.607])
    # a^ij = slot_j - slot_i for the neighbours 1 and 3, before and after
    np.testing.assert_allclose(agent.align(20.0)[:, :2], [np.subtract(after[j], after[2]) for j in (1, 3)])
    np.testing.assert_allclose(agent.align(0.0)[:, :2], [np.subtract(before[j], before[2]) for j in (1, 3)])
    # the formation error is measured against the slots in force at each recorded time
    x = {str(a.id): [*np.add([100.0, 50.0], sc.slot_schedule()[1][1][a.id]), 0, 0, 0, 0] for a in sc.agents}
    events = [{"ev": "state", "t": 10.0, "x": x}, {"ev": "state", "t": 25.0, "x": x}]
    fe = formation_errors(events, sc)
    assert np.all(fe[1] < 1e-9) and np.all(fe[0] > 10.0)  # in the new formation: wrong at 10 s, right at 25 s


def test_a_follower_goal_takes_each_rows_slot_across_a_reconfiguration():
    """The leader's plan shifted by the slot in force at each of the horizon's times: one slot for
    every row within one formation, the old slot before 20 s and the new one from 20 s on across it."""
    from agents.agent import _Known
    from bus.codecs import Trajectory

    sc = load_fleet("scenarios/reform.toml")
    agent = Agent(agent_config(sc, 2, "tcp/127.0.0.1:1", "r"))
    agent.leader_plan = _Known(Trajectory(lambda t: np.zeros((t.size, 6)), 0.0, 100.0, 6), 0.0)  # at rest at 0
    before, after = agent.slots_at(19.9)[2], agent.slots_at(20.0)[2]
    for t in (5.0, 19.05, 30.0):
        times = t + 0.1 * np.arange(21)
        z0 = np.array([*agent.slots_at(t)[2], 0.0, 0.0, 0.0, 0.0])  # on its slot: no approach manoeuvre
        expected = [after if tk >= 20.0 - 1e-9 else before for tk in times]
        np.testing.assert_array_equal(agent.goal(t, z0)[:, :2], expected)


@pytest.mark.parametrize("kind,n", [("antipodal", 16), ("random", 8), ("random", 16)])
def test_transition_scenarios_are_valid_and_spaced(kind, n):
    from benchmarks.transitions import R_MIN, scenario

    doc = scenario(kind, n, seed=7)
    sc = validate(doc, doc["name"])
    assert sc.leader is None and len(sc.agents) == n
    starts = np.array([a.x0[:2] for a in sc.agents])
    goals = np.array([a.goal for a in sc.agents])
    for pts in (starts, goals):
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(n) * 1e9
        assert d.min() >= 2 * R_MIN
    if kind == "antipodal":
        np.testing.assert_allclose(goals, -starts)
    assert len(sc.graph.undirected) == n * (n - 1) // 2  # every pair can meet


def test_a_leader_on_the_reference_keeps_reference_time():
    """Only own goals wait for their vehicle: the formation's leader tracks the reference at its
    own time however far behind it falls (the designed formations depend on it)."""
    sc = load_fleet("scenarios/v5.toml")
    leader = Agent(agent_config(sc, sc.leader, "tcp/127.0.0.1:1", "r"))
    assert leader.path_clock is None
    z_far = np.array([-50.0, -50.0, 0.0, 0.0, 0.0, 0.0])  # far off its path
    np.testing.assert_allclose(leader.goal(10.0, z_far), leader.cfg.reference(10.0 + 0.1 * np.arange(21)))
    swap = load_fleet("scenarios/swap8.toml")
    assert Agent(agent_config(swap, 1, "tcp/127.0.0.1:1", "r")).path_clock is not None


def test_a_follower_far_off_its_slot_heads_for_it_and_the_leader_keeps_right_of_way():
    """v5: the leader's goal never moves aside (keep_right 0), the followers' does; a follower more
    than APPROACH R_min from its slot points at it, one nearer tracks the slot itself (D64)."""
    from agents.agent import _Known
    from bus.codecs import Trajectory
    from supervisor.scenario.fleet_config import APPROACH

    sc = load_fleet("scenarios/v5.toml")
    assert agent_config(sc, sc.leader, "tcp/127.0.0.1:1", "r").keep_right == 0.0
    follower = Agent(agent_config(sc, 2, "tcp/127.0.0.1:1", "r"))
    assert follower.cfg.keep_right == sc.r_min and follower.cfg.approach == APPROACH * sc.r_min
    v = np.array([1.0, 1.0])  # the leader cruises north-east from the origin at sqrt(2) m/s
    line = lambda t: np.column_stack([np.outer(t, v), np.full(len(t), np.pi / 4), np.tile(v, (len(t), 1)),  # noqa: E731
                                      np.zeros(len(t))])
    follower.leader_plan = _Known(Trajectory(line, 0.0, 10.0, 6), 0.0)
    slot = np.array(sc.agents[1].slot)
    near = follower.goal(0.0, np.array([*slot + [0.0, 5.0], np.pi / 4, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(near[:, :2], line(0.1 * np.arange(21))[:, :2] + slot)  # the slot itself
    ahead = slot + 20.0 * v / np.linalg.norm(v)  # 20 m ahead of the slot, on the leader's heading
    far = follower.goal(0.0, np.array([*ahead, np.pi / 4, 0.0, 0.0, 0.0]))
    aim = 2.0 * v + slot - ahead  # where the slot is at the horizon's end
    np.testing.assert_allclose(far[0, :2], ahead)
    np.testing.assert_allclose(np.cos(far[:, 2] - np.arctan2(aim[1], aim[0])), 1.0)  # turned round to it


def test_a_vehicle_past_its_path_end_heads_back_before_the_path_point_gets_there():
    """swap8's agent 1 flies west from (20, 0) to (-20, 0). 2 m past the end while its path's point,
    slowing as the AUV coasts, is still 1 m short of it: its goal heads back east to the point (D66),
    not west along the path, which it could not turn out of without thrusting away; it starts along
    the vehicle's heading and turns back on a circle (D95), not at pi from the heading."""
    swap = load_fleet("scenarios/swap8.toml")
    agent = Agent(agent_config(swap, 1, "tcp/127.0.0.1:1", "r"))
    path = agent.cfg.reference
    t1 = next(t for t in np.arange(0.0, 60.0, 0.1) if path.remaining(t) < 1.0)
    past = np.array([-22.0, 0.0, np.pi, 0.0, 0.0, 0.0])
    for t in t1 - 0.1 * np.arange(5)[::-1]:  # the path clock finds its nearest point, the end
        g = agent.goal(float(t), past)
    assert path.remaining(float(t)) > 0.25  # the path's own time has not ended
    np.testing.assert_allclose(g[0, :2], past[:2])  # a run from the vehicle ...
    np.testing.assert_allclose(np.cos(g[0, 2]), -1.0)  # ... along its heading, west ...
    radius = path.speed / agent.cfg.model.turn_rate_max  # ... turning at the rate bound at the path's speed
    turning = np.hypot(g[:, 3], g[:, 4]) / radius
    np.testing.assert_allclose(np.abs(g[1:, 5]), turning[1:])
    assert np.all(np.diff(np.cos(g[:, 2])) > 0)  # towards east
