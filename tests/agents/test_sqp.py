"""The dense SQP's own economies (agents/ocp/sqp.py), each against the SQP without it."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from agents.buffered import Buffered
from agents.ocp import convexify
from agents.ocp import sqp as sqp_module
from agents.ocp.sqp import DenseSqp


def _counting(sqp: DenseSqp) -> list[str]:
    """The SQP's Hessian evaluations ("hess") and QPs ("qp"), in order, from now on."""
    calls = []

    class Counted(Buffered):
        def __call__(self, *args):
            calls.append("hess")
            return super().__call__(*args)

    sqp._hess.__class__ = Counted
    solve = sqp._qp_solver.solve
    sqp._qp_solver.solve = lambda *args: calls.append("qp") or solve(*args)
    return calls


def test_the_termination_test_after_a_full_step_reuses_the_last_hessian(monkeypatch):
    """A smooth problem with its constraint active at the optimum: the solve ends by the test that no
    resolvable decrease is left, done with the last step's Hessian (decisions D70). It ends at the
    same point as the test with a fresh Hessian, which costs one Hessian more."""
    w, p = ca.SX.sym("w", 2), ca.SX.sym("p", 0)
    f = (w[0] - 1) ** 2 + (w[1] - 2) ** 2 + 0.1 * w[0] ** 4 + 0.1 * ca.exp(w[1])
    args = (np.array([0.5, 1.0]), np.zeros(0), np.full(2, -10.0), np.full(2, 10.0), np.array([-np.inf]),
            np.array([1.9]))
    sqp = DenseSqp(w, p, f, w[0] + w[1])
    calls = _counting(sqp)
    res = sqp.solve(*args)
    assert res.success and res.status == "converged (no resolvable decrease)"
    assert calls.count("hess") == res.iterations and calls[-2:] == ["qp", "qp"]
    monkeypatch.setattr(sqp_module, "STALE_STATIONARITY", 0.0)  # the test with a fresh Hessian only
    exact = DenseSqp(w, p, f, w[0] + w[1])
    exact_calls = _counting(exact)
    ref = exact.solve(*args)
    assert ref.status == res.status and ref.iterations == res.iterations
    np.testing.assert_array_equal(res.w, ref.w)
    assert exact_calls.count("hess") == res.iterations + 1
    assert res.w.sum() == pytest.approx(1.9, abs=1e-9)  # the constraint holds with equality


def test_the_working_bound_keeps_the_reduced_hessian_and_newtons_convergence(monkeypatch):
    """f = -10 w0^2 + 10 w0 w1 + (w1 - 1)^4 + w1^2 with w0 <= 1: the Hessian is indefinite everywhere,
    but at the bound the reduced Hessian (the w1 block) is positive. Adding rho e0 e0' keeps it, so the
    steps are Newton's on w1 (decisions D74); reflecting the eigenvalues changes it and the
    convergence is slower. Both end at the root of 10 + 4 (w1 - 1)^3 + 2 w1 = 0."""
    w, p = ca.SX.sym("w", 2), ca.SX.sym("p", 0)
    f = -10 * w[0] ** 2 + 10 * w[0] * w[1] + (w[1] - 1) ** 4 + w[1] ** 2
    args = (np.array([1.0, 0.5]), np.zeros(0), np.full(2, -10.0), np.array([1.0, 10.0]), np.zeros(0), np.zeros(0))
    roots = np.roots([4.0, -12.0, 14.0, 6.0])  # 4 (w1 - 1)^3 + 2 w1 + 10, expanded
    w1 = roots[np.abs(roots.imag) < 1e-12].real.item()
    kept = DenseSqp(w, p, f, ca.SX(0, 1)).solve(*args)
    monkeypatch.setattr(convexify, "AUGMENT_RHO", ())  # reflection only
    reflected = DenseSqp(w, p, f, ca.SX(0, 1)).solve(*args)
    assert kept.success and reflected.success
    np.testing.assert_allclose(kept.w, [1.0, w1], atol=1e-6)  # stationarity 1e-6 of |grad f| = 10, curvature 24
    np.testing.assert_allclose(reflected.w, [1.0, w1], atol=1e-5)
    assert kept.iterations < reflected.iterations


def test_a_bound_the_slope_points_away_from_is_not_working():
    """f = (w0 - 0.5)^2 + (w1 - 0.25)^2 on [0, 1]^2 from (0, 1), a corner whose bounds the gradient
    points away from, as a shifted bang-bang warm start's (decisions D86): rho a'a along them would
    halve the first step; without it the QP's step is Newton's, exact for a quadratic."""
    w, p = ca.SX.sym("w", 2), ca.SX.sym("p", 0)
    f = (w[0] - 0.5) ** 2 + (w[1] - 0.25) ** 2
    res = DenseSqp(w, p, f, ca.SX(0, 1)).solve(np.array([0.0, 1.0]), np.zeros(0), np.zeros(2), np.ones(2),
                                               np.zeros(0), np.zeros(0))
    assert res.success and res.iterations == 1
    np.testing.assert_allclose(res.w, [0.5, 0.25], atol=1e-12)


def test_the_working_bounds_are_those_the_slope_presses_against_or_with_a_multiplier():
    w, lbx, ubx = np.array([0.0, 0.0, 1.0, 1.0, 0.5]), np.zeros(5), np.ones(5)
    gf = np.array([1.0, -1.0, -1.0, 1.0, 0.0])  # presses w0 down and w2 up; w1 and w3 leave their bounds
    lam_x = np.array([0.0, 0.0, 0.0, 0.0, 2.0])  # w4 is working by its multiplier
    a = convexify.working_gradients(w, gf, np.zeros((0, 5)), np.zeros(0), lam_x, lbx, ubx, 5)
    np.testing.assert_array_equal(a, np.eye(5)[[0, 2, 4]])
