"""The SQP's QP (agents/ocp/qp.py) against closed-form KKT points, warm-started from one QP to the next."""

from __future__ import annotations

import numpy as np
import pytest

from agents.ocp.qp import DenseQp

H = np.diag([2.0, 4.0])
Q = np.array([-2.0, -8.0])  # the unconstrained minimum is d = (1, 2)
A = np.array([[1.0, 1.0]])
FREE = np.full(2, -np.inf), np.full(2, np.inf)


def test_the_kkt_points_of_a_sequence_of_qps_with_casadi_signs():
    """d0 + d1 <= 1: d = (-1/3, 4/3), row multiplier 8/3. With d1 <= 1 as well: d = (0, 1), row 2, bound 2
    (upper bounds active: positive). Then d0 + d1 >= 4 with d <= 3, from the working set the last QP left
    (d1's bound and the row's upper one active, bounds that turn from infinite to finite and back)."""
    qp = DenseQp(2, 1)
    d, lam_a, lam_x = qp.solve(H, Q, A, np.array([-np.inf]), np.array([1.0]), *FREE)
    np.testing.assert_allclose(d, [-1 / 3, 4 / 3], atol=1e-12)
    np.testing.assert_allclose(lam_a, [8 / 3], atol=1e-12)
    np.testing.assert_allclose(lam_x, [0.0, 0.0], atol=1e-12)
    d, lam_a, lam_x = qp.solve(H, Q, A, np.array([-np.inf]), np.array([1.0]), FREE[0], np.array([np.inf, 1.0]))
    np.testing.assert_allclose(d, [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(lam_a, [2.0], atol=1e-12)
    np.testing.assert_allclose(lam_x, [0.0, 2.0], atol=1e-12)
    # A lower row: 2 d0 - 2 = lam, 4 d1 - 8 = lam, d0 + d1 = 4 -> d = (5/3, 7/3), multiplier -4/3.
    d, lam_a, lam_x = qp.solve(H, Q, A, np.array([4.0]), np.array([np.inf]), FREE[0], np.full(2, 3.0))
    np.testing.assert_allclose(d, [5 / 3, 7 / 3], atol=1e-12)
    np.testing.assert_allclose(lam_a, [-4 / 3], atol=1e-12)
    np.testing.assert_allclose(H @ d + Q + A.T @ lam_a + lam_x, 0.0, atol=1e-12)


@pytest.mark.parametrize("warm", [False, True])
def test_an_infeasible_qp_says_so_and_the_next_one_starts_afresh(warm):
    """d0 + d1 = 1 with |d| <= 0.1, in a new workspace or after a solved QP (then tried once more cold)."""
    qp = DenseQp(2, 1)
    if warm:
        qp.solve(H, Q, A, np.array([-np.inf]), np.array([1.0]), *FREE)
    assert qp.solve(H, Q, A, np.array([1.0]), np.array([1.0]), np.full(2, -0.1), np.full(2, 0.1)) is None
    assert qp.status.startswith("infeasible")
    d, _, _ = qp.solve(H, Q, A, np.array([-np.inf]), np.array([1.0]), *FREE)
    np.testing.assert_allclose(d, [-1 / 3, 4 / 3], atol=1e-12)


@pytest.mark.parametrize("warm", [False, True])
def test_a_qp_whose_hessian_daqp_refuses_fails(warm):
    """DAQP refuses a Hessian that is not positive definite: at a setup its model then raises on solve,
    after an update its solve answers NaN with exit flag 1. Either is a failed QP, and the next starts
    afresh."""
    qp = DenseQp(2, 1)
    if warm:
        qp.solve(H, Q, A, np.array([-np.inf]), np.array([1.0]), *FREE)
    assert qp.solve(-H, Q, A, np.array([-1.0]), np.array([1.0]), *FREE) is None
    assert "DAQP exit flag -" in qp.status
    d, _, _ = qp.solve(H, Q, A, np.array([-np.inf]), np.array([1.0]), *FREE)
    np.testing.assert_allclose(d, [-1 / 3, 4 / 3], atol=1e-12)


def test_a_qp_without_rows_is_a_box_projection():
    qp = DenseQp(2, 0)
    for upper in (np.array([0.5, 3.0]), np.array([3.0, 1.5])):  # the second from the first's working set
        d, lam_a, lam_x = qp.solve(H, Q, np.zeros((0, 2)), np.zeros(0), np.zeros(0), FREE[0], upper)
        np.testing.assert_allclose(d, np.minimum([1.0, 2.0], upper), atol=1e-12)
        assert lam_a.size == 0
        np.testing.assert_allclose(lam_x, -(H @ d + Q), atol=1e-12)
