"""Own goals and symmetric conflicts: the keep-right rule, the path clock, the arrival profile."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.reference import PathClock, WaypointPath, path_approach, slot_approach
from agents.right_of_way import CROWD_RANGE, RANGE, RELAX, RELAX_FAST, RightOfWay, clearing_offset, keep_right


def test_keep_right_moves_the_goal_to_the_right_of_its_heading():
    goal = np.zeros((3, 6))
    goal[:, 2] = [0.0, math.pi / 2, math.pi]  # east, north, west
    moved = keep_right(goal, 5.0)
    np.testing.assert_allclose(moved[:, :2], [[0, -5], [5, 0], [0, 5]], atol=1e-12)
    np.testing.assert_array_equal(moved[:, 2:], goal[:, 2:])  # heading and speeds untouched
    assert np.allclose(np.linalg.norm(moved[:, :2] - goal[:, :2], axis=1), 5.0)  # never more than offset


def _east(n: int = 5) -> np.ndarray:
    """A goal trajectory heading east along y = 0 at 1 m per step."""
    g = np.zeros((n, 6))
    g[:, 0] = np.arange(n)
    return g


def test_clearing_offset_is_the_least_quarter_unit_that_keeps_the_clearance():
    goal = _east()
    head_on = np.column_stack([10 - np.arange(5.0), np.zeros(5)])[None]  # on the goal's line, coming west
    far = np.column_stack([np.arange(5.0), np.full(5, 20.0)])[None]
    # closest at step 4: |(4, -off) - (6, 0)| >= 3 needs off >= sqrt(5) = 2.24: the quarter above is 2.5
    assert clearing_offset(goal, head_on, np.ones(1), (0, 1), 3.0, unit=2.0) == pytest.approx(2.5)
    assert clearing_offset(goal, far, np.ones(1), (0, 1), 3.0, unit=2.0) == 0.0
    assert clearing_offset(goal, head_on, np.zeros(1), (0, 1), 3.0, unit=2.0) == 0.0  # inactive: not a conflict
    # a second one 3.5 m to the right, 4.03 from the goal: one conflict still, so up to RANGE units; the
    # first clear offset passes both, |3.5 - off| >= sqrt(5) too: off >= 5.74, the quarter above is 6
    beyond = np.concatenate([head_on, head_on - [0.0, 3.5]])
    assert RANGE == 3.0
    assert clearing_offset(goal, beyond, np.ones(2), (0, 1), 3.0, unit=2.0) == pytest.approx(6.0)
    # two in conflict (a crowd): offsets up to CROWD_RANGE units only; none clears, CROWD_RANGE units kept
    crowd = np.concatenate([head_on, head_on + [0.0, 0.5]])
    assert clearing_offset(goal, crowd, np.ones(2), (0, 1), 3.0, unit=2.0) == pytest.approx(2.0 * CROWD_RANGE)


def _rule() -> RightOfWay:
    return RightOfWay(unit=2.0, clearance=3.0, position=(0, 1), margin=6.0)


def _east_at(x0: float, step: float, y: float) -> np.ndarray:
    """A neighbour plan of five steps along y from x0, ``step`` m per step."""
    return np.column_stack([x0 + step * np.arange(5.0), np.full(5, y)])[None]


def test_right_of_way_grows_at_once_and_relaxes_fast_only_while_every_neighbour_near_moves_away():
    dt = 0.1
    own = keep_right(_east(), 2.5)  # the own plan, on the moved goal
    # each neighbour 3.5 m right of the goal's line or farther, 4.03 from the goal itself at least: need 0
    for after, active, expected in [(_east_at(10.0, -1.0, -3.5), 0.0, 2.5 - RELAX_FAST * dt),  # gone: fast
                                    (_east_at(10.0, -1.0, -3.5), 1.0, 2.5 - RELAX * dt),  # coming at the own plan
                                    (_east_at(6.0, 2.0, -3.5), 1.0, 2.5 - RELAX_FAST * dt),  # from there, away
                                    (_east_at(30.0, -1.0, -3.5), 1.0, 2.5 - RELAX_FAST * dt)]:  # coming, > margin
        rule = _rule()
        moved = rule(_east(), _east_at(10.0, -1.0, 0.0), np.ones(1), dt=dt, own=_east())  # head-on
        assert rule.offset == pytest.approx(2.5)
        np.testing.assert_allclose(moved[:, 1], -2.5)  # to the right of an eastward heading
        relaxed = rule(_east(), after, np.full(1, active), dt=dt, own=own)
        assert rule.offset == pytest.approx(expected)
        np.testing.assert_allclose(relaxed[:, 1], -expected)


def test_right_of_way_never_moves_the_goal_farther_than_its_cap():
    rule = _rule()
    head_on = _east_at(10.0, -1.0, 0.0)
    moved = rule(_east(), head_on, np.ones(1), dt=0.1, own=_east(), cap=1.0)  # 1 m from where its path ends
    assert rule.offset == pytest.approx(1.0)  # 2.5 would clear, the cap keeps it at its goal
    np.testing.assert_allclose(moved[:, 1], -1.0)
    rule(_east(), head_on, np.ones(1), dt=0.1, own=_east(), cap=0.0)
    assert rule.offset == 0.0


def test_path_approach_runs_at_the_path_speed_and_slows_only_where_the_path_ends():
    k, v = 0.2, 2.0
    path = WaypointPath([[0, 0], [100, 0]], speed=v, arrival_rate=k)
    dt = 0.1 * np.arange(21)
    start = np.array([20.0, -6.0])  # held up 6 m beside the path, its point 5 m ahead at x = 25
    mid = path_approach(start, math.atan2(6.0, 5.0), np.array([25.0, 0.0]), 75.0, path, 2.0, dt)
    np.testing.assert_allclose(np.hypot(mid[:, 3], mid[:, 4]), v)  # 75 m left: the path's speed throughout
    np.testing.assert_allclose((mid[1:, 1] + 6.0) / (mid[1:, 0] - 20.0), 6.0 / 5.0)  # straight through the point
    end = path_approach(np.array([97.0, -4.0]), 0.0, np.array([100.0, 0.0]), 0.0, path, 2.0, dt)  # 5 m from the end
    rest = 5.0 - np.linalg.norm(end[:, :2] - [97.0, -4.0], axis=1)
    np.testing.assert_allclose(np.hypot(end[1:, 3], end[1:, 4]), k * rest[1:])  # coasting to rest at the end


def test_path_approach_to_a_point_behind_turns_back_on_a_circle_first():
    k, v, r = 0.2, 2.0, 2.0
    path = WaypointPath([[0, 0], [100, 0]], speed=v, arrival_rate=k)
    dt = 0.05 * np.arange(1200)
    point = np.array([-5.0, 1.0])  # behind an eastward heading, on its left
    run = path_approach(np.zeros(2), 0.0, point, 0.0, path, r, dt)
    np.testing.assert_allclose(run[0, :3], 0.0, atol=1e-12)  # from the vehicle, along its heading
    turning = run[:, 5] != 0
    np.testing.assert_allclose(np.linalg.norm(run[turning, :2] - [0.0, r], axis=1), r)  # a left circle about (0, r)
    assert np.all(run[turning, 5] > 0) and turning[1] and not turning[-1]
    last = np.flatnonzero(turning)[-1] + 1  # then straight at the point
    to = point - run[last, :2]
    np.testing.assert_allclose(run[last, 2], math.atan2(to[1], to[0]), atol=0.02)
    np.testing.assert_allclose(run[-1, :2], point, atol=0.01)
    length = r * run[last - 1, 2] + np.linalg.norm(to)  # the run slows as the vehicle coasts to its end
    assert np.hypot(run[last, 3], run[last, 4]) < k * length


def test_slot_approach_runs_straight_at_the_slot_faster_by_what_the_gap_would_coast_off():
    k, v = 0.2, 2.0
    dt = 0.1 * np.arange(21)
    slot = np.zeros((21, 6))
    slot[:, 0], slot[:, 3] = v * dt, v  # the slot moves east at 2 m/s from (0, 0)
    start = np.array([0.0, -10.0])  # 10 m south of it
    run = slot_approach(slot, start, dt, cruise_speed=v, rate=k)
    aim = slot[-1, :2] - start
    np.testing.assert_allclose(run[:, 2], math.atan2(aim[1], aim[0]))  # pointing where the slot is in 2 s
    np.testing.assert_allclose(run[0, :2], start)
    speed = np.hypot(run[:, 3], run[:, 4])
    assert speed[0] == pytest.approx(v + k * 10.0)  # the run's speed: 2 m/s and 0.2/s * 10 m
    left = np.linalg.norm(aim) - np.linalg.norm(run[:, :2] - start, axis=1)
    np.testing.assert_allclose(speed[1:], np.minimum(speed[0], k * left[1:]))  # slowing as it coasts to the end
    far = slot_approach(slot, np.array([-40.0, 0.0]), dt, cruise_speed=3.0, rate=k)  # 40 m behind
    np.testing.assert_allclose(far[:5, 3], v + 3.0)  # the catch-up capped at the cruise speed (3 > 2)
    np.testing.assert_allclose(far[:, 1], 0.0)


def test_path_clock_keeps_reference_time_while_the_vehicle_keeps_up_and_waits_otherwise():
    path = WaypointPath([[0, 0], [100, 0]], speed=2.0)
    keeping, stalled = PathClock(leash=5.0), PathClock(leash=5.0)
    for k in range(50):
        t = 0.1 * k
        assert keeping(t, path(t)[0, :2] - [1.0, 0.0], path) == t  # 1 m behind, within the leash
        tau = stalled(t, np.array([3.0, 0.0]), path)  # stuck at x = 3
    assert tau == pytest.approx(1.5 + 5.0 / 2.0)  # nearest point (t = 1.5 s) plus the leash at 2 m/s
    assert not stalled.waiting  # 5 m ahead of the vehicle: exactly the leash, not beyond


def test_arrival_slows_as_linear_drag_coasts_to_rest():
    k, v, length = 0.2, 2.0, 40.0
    path = WaypointPath([[0, 0], [length, 0]], speed=v, arrival_rate=k)
    t1 = (length - v / k) / v  # slowing starts v / k = 10 m before the end
    t = np.array([t1 - 1.0, t1, t1 + 5.0, t1 + 20.0])
    z = path(t)
    rest = (v / k) * np.exp(-k * np.maximum(t - t1, 0.0))
    np.testing.assert_allclose(z[:, 0], [v * (t1 - 1.0), length - v / k, length - rest[2], length - rest[3]])
    np.testing.assert_allclose(np.hypot(z[:, 3], z[:, 4]), [v, v, k * rest[2], k * rest[3]])
    assert path.remaining(t1 + 20.0) == pytest.approx(rest[3])
    sharp = WaypointPath([[0, 0], [length, 0]], speed=v)  # without: full speed to the end, then rest
    np.testing.assert_allclose(sharp(t1)[0], z[1])
