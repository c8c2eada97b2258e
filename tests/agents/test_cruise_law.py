"""Terminal law about a cruising goal: the gain of agents/design/cruise_law.py in the goal's heading frame."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from agents.design.cruise_law import cruise_gain
from agents.design.riccati import dare
from agents.models import build_model
from agents.ocp import OcpProblem, OcpSolver

Q = np.diag([0.1, 0.1, 1.0, 0.1, 0.1, 1.0])
R = np.diag([0.01, 0.01])
V = 2.0


def _rotate(z: np.ndarray, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.array(z, dtype=float)
    out[0:2] = [c * z[0] - s * z[1], s * z[0] + c * z[1]]
    out[3:5] = [c * z[3] - s * z[4], s * z[3] + c * z[4]]
    out[2] = z[2] + a
    return out


@pytest.fixture(scope="module")
def law():
    mdl = build_model("auv", 0.1)
    K, _ = cruise_gain(mdl, V, Q, 300 * R)
    solver = OcpSolver(OcpProblem(model=mdl, Np=2, Nc=1, Q=Q, R=R, K=K, heading_frame=True, constrained_states=()))
    return mdl, solver.terminal_law


def test_terminal_law_is_invariant_under_rotations_of_the_plane(law):
    mdl, terminal_law = law
    u_ref = mdl.cruise_input(V)
    rng = np.random.default_rng(0)
    for _ in range(20):
        g = np.array([*rng.uniform(-50, 50, 2), 0.0, V, 0.0, 0.0])
        z = g + rng.normal(0, [1, 1, 0.2, 0.3, 0.3, 0.1])
        a = rng.uniform(-np.pi, np.pi)
        u0 = np.asarray(terminal_law(z, g, u_ref)).ravel()
        u1 = np.asarray(terminal_law(_rotate(z, a), _rotate(g, a), u_ref)).ravel()
        np.testing.assert_allclose(u1, u0, atol=1e-12)


def test_terminal_law_alone_brings_the_auv_onto_a_goal_cruising_at_any_heading(law):
    mdl, terminal_law = law
    u_ref = mdl.cruise_input(V)
    heading = np.deg2rad(-135)
    d = np.array([np.cos(heading), np.sin(heading)])
    x = np.array([3.0, -2.0, heading + 0.3, *(0.8 * V * d), 0.0])  # 3.6 off, 17 deg off course, slow
    for k in range(600):  # 60 s
        t = 0.1 * k
        g = np.array([*(V * t * d), heading, *(V * d), 0.0])
        x = mdl.step(x, np.asarray(terminal_law(x, g, u_ref)).ravel())
    g = np.array([*(V * 60.0 * d), heading, *(V * d), 0.0])
    assert np.linalg.norm(x[:2] - g[:2]) < 0.1
    assert abs(x[2] - heading) < 0.01


@pytest.mark.parametrize("seed", range(5))
def test_doubling_dare_matches_scipy_and_solves_the_riccati_equation(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(4, 4))  # unstable in general
    B = rng.normal(size=(4, 2))
    Q, R = np.diag(rng.uniform(0.1, 2, 4)), np.diag(rng.uniform(0.1, 2, 2))
    P = dare(A, B, Q, R)
    np.testing.assert_allclose(P, solve_discrete_are(A, B, Q, R), rtol=1e-8, atol=1e-9)
    residual = A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) + Q - P
    assert np.abs(residual).max() <= 1e-8 * np.abs(P).max()


def test_heading_frame_needs_fleet_coordinates():
    mdl = build_model("oscillator", 0.1)
    with pytest.raises(ValueError, match="heading_frame"):
        OcpProblem(model=mdl, Np=2, Nc=1, Q=np.eye(2), R=np.eye(1), heading_frame=True)


@pytest.mark.parametrize("name", ["auv", "unicycle"])
def test_the_trim_input_holds_the_cruise_speed_straight_ahead(name):
    """VehicleModel.cruise_input: from cruise at heading 0, its speed and heading stay as they are."""
    mdl = build_model(name, 0.1)
    v = 2.0
    x0 = np.array([0.0, 0.0, 0.0, v, 0.0, 0.0])[: mdl.n]
    us = [mdl.cruise_input(v)] * 50
    xs = [x0]
    for u in us:
        xs.append(mdl.step(xs[-1], u))
    z = mdl.outputs(np.array(xs), us)
    np.testing.assert_allclose(np.hypot(z[:, 3], z[:, 4]), v, rtol=1e-9)
    np.testing.assert_allclose(z[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(mdl.planar(z)[-1], [v * 50 * 0.1, 0.0], rtol=1e-9)
