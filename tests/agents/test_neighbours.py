"""Neighbour plans resampled from another agent's T and Np, tails recovered [5.21]-[5.22]."""

from __future__ import annotations

import numpy as np
import pytest

from agents.neighbours import constant_velocity_tail, resample
from agents.reference import WaypointPath, unwrap_heading
from bus.codecs import codec_from_spec


def circle(t):
    """A vehicle on a circle of radius 20 at 2 units/s, in fleet coordinates."""
    w = 0.1
    th = w * t + np.pi / 2
    return np.column_stack([20 * np.cos(w * t), 20 * np.sin(w * t), th,
                            -2 * np.sin(w * t), 2 * np.cos(w * t), np.full_like(t, w)])


# nnlm:8, not nn:8: the method's network without torch (resampling is under test here, not the training)
@pytest.mark.parametrize("spec", ["raw64", "cheb:7", "nnlm:8"])
def test_resample_other_grid_with_tail(spec):
    # Sender: T = 0.15, Np = 15 (16 samples from t = 10). Receiver: T = 0.1, Np = 30 from t = 10.2.
    sender = 10.0 + 0.15 * np.arange(16)
    codec = codec_from_spec(spec)
    traj = codec.decode(codec.encode(sender, circle(sender)), sender, 6)
    mine = 10.2 + 0.1 * np.arange(31)
    got, n_tail = resample(traj, mine)
    inside = mine <= sender[-1] + 1e-9
    assert n_tail == int((~inside).sum()) == 10  # 12.3 .. 13.2 lie past the sender's 12.25
    tol = {"raw64": 0.01, "cheb:7": 1e-3, "nnlm:8": 0.05}[spec]  # linear interpolation of a curve: (h^2/8)|x''|
    assert np.max(np.abs(got[inside, :2] - circle(mine[inside])[:, :2])) < tol
    # The tail continues the last recovered sample with its own velocity and turn rate.
    last = traj(np.array([sender[-1]]))[0]
    np.testing.assert_allclose(got[~inside], constant_velocity_tail(last, mine[~inside] - sender[-1]))
    # Over 1 s of tail a constant-velocity guess drifts from the circle by about v w t^2 / 2.
    assert np.max(np.abs(got[~inside, :2] - circle(mine[~inside])[:, :2])) < 0.2 + tol


def test_waypoint_reference_moves_at_cruise_speed():
    path = WaypointPath([[0, 0], [10, 0], [10, 10]], speed=2.0)
    z = path(np.array([0.0, 2.5, 7.5, 100.0]))
    np.testing.assert_allclose(z[:, :2], [[0, 0], [5, 0], [10, 5], [10, 10]], atol=1e-12)
    np.testing.assert_allclose(z[:3, 2], [0, 0, np.pi / 2])
    np.testing.assert_allclose(np.hypot(z[:3, 3], z[:3, 4]), 2.0)
    assert z[3, 3] == z[3, 4] == 0.0  # held at rest after the end
    with pytest.raises(ValueError, match="waypoints"):
        WaypointPath([[0, 0]], 1.0)


def test_rounded_corner_is_an_arc_of_the_turn_radius():
    r, v = 5.0, 2.0
    path = WaypointPath([[0, 0], [10, 0], [10, 10]], speed=v, turn_radius=r)
    assert path.length == pytest.approx(2 * (10 - r) + r * np.pi / 2, abs=1e-12)  # tangent length r tan 45
    t = np.linspace(0, path.duration, 4001)
    z = path(t)
    np.testing.assert_allclose(z[-1, :2], [10, 10], atol=1e-9)
    on_arc = (t * v > 10 - r + 1e-6) & (t * v < 10 - r + r * np.pi / 2 - 1e-6)
    # the arc: centre (5, 5), radius r, turn rate v / r; heading continuous and tangent to the motion
    np.testing.assert_allclose(np.hypot(z[on_arc, 0] - 5, z[on_arc, 1] - 5), r, atol=1e-9)
    np.testing.assert_allclose(z[on_arc, 5], v / r)
    assert np.all(z[~on_arc, 5] == 0)
    assert np.max(np.abs(np.diff(z[:, 2]))) <= v / r * (t[1] - t[0]) + 1e-12
    step = np.diff(z[:, :2], axis=0)
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), v * (t[1] - t[0]), rtol=1e-4)
    np.testing.assert_allclose(np.hypot(z[:-1, 3], z[:-1, 4]), v)
    with pytest.raises(ValueError, match="turn_radius"):
        WaypointPath([[0, 0], [10, 0], [10, 10]], speed=v, turn_radius=11.0)  # tangents longer than the legs


def test_unwrap_heading_nearest_to_current():
    g = np.zeros((3, 6))
    g[:, 2] = [np.pi - 0.1, -np.pi + 0.1, -np.pi + 0.3]  # crosses the +-pi seam
    out = unwrap_heading(g, theta_now=-np.pi + 0.05 + 2 * np.pi * 3)
    assert np.all(np.abs(np.diff(out[:, 2])) < 0.25)
    assert abs(out[0, 2] - (-np.pi + 0.05 + 6 * np.pi)) < 0.2
