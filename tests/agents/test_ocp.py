"""The agent OCP against closed forms, invariants and a second solver."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sl

from agents.controller import Controller, Source
from agents.models import build_model, linear_model
from agents.ocp import CollisionSpec, OcpProblem, OcpSolver, SolverKind, StepParams
from agents.ocp.convexify import convexified
from agents.ocp.sqp import DenseSqp, SqpOptions
from agents.reference import WaypointPath
from agents.simulate import SimAgent, simulate

# Relative agreement of an SQP optimum with a closed form: sqpmethod's tolerances are 1e-6 on
# the KKT residual, and the cost is quadratic in that residual.
COST_RTOL = 1e-8
AUV_Q = np.diag([0.1, 0.1, 1, 0.1, 0.1, 1])
AUV_R = np.diag([0.01, 0.01])


def double_integrator():
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    P = sl.solve_discrete_are(A, B, Q, R)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return linear_model(A, B), Q, R, P, K


@pytest.mark.parametrize("Nc", [10, 4, 1])
def test_unconstrained_lq_equals_dare(Nc):
    """With Qf = P (DARE) and the LQR gain beyond Nc, the optimum is x0' P x0 and u0 = K x0."""
    mdl, Q, R, P, K = double_integrator()
    solver = OcpSolver(OcpProblem(model=mdl, Np=10, Nc=Nc, Q=Q, R=R, Qf=P, K=K, constrained_states=()))
    x0 = np.array([3.0, -1.0])
    sol = solver.solve(StepParams(x0=x0, goal=np.zeros((11, 2))))
    assert sol.success
    assert sol.cost == pytest.approx(x0 @ P @ x0, rel=COST_RTOL)
    np.testing.assert_allclose(sol.U[0], K @ x0, atol=1e-7)


def test_terminal_law_applies_beyond_nc():
    mdl, Q, R, P, _ = double_integrator()
    K = np.array([[-0.3, -0.8]])  # any stabilising gain, not the optimal one
    solver = OcpSolver(OcpProblem(model=mdl, Np=12, Nc=3, Q=Q, R=R, Qf=P, K=K, constrained_states=()))
    sol = solver.solve(StepParams(x0=np.array([2.0, 0.5]), goal=np.zeros((13, 2))))
    assert sol.success
    np.testing.assert_allclose(sol.inputs[3:], sol.states[3:-1] @ K.T, atol=1e-12)
    # The decisions are free: with a suboptimal terminal law the cost exceeds the DARE value.
    _, _, _, P_opt, _ = double_integrator()
    assert sol.cost > np.array([2.0, 0.5]) @ P_opt @ np.array([2.0, 0.5])


def test_terminal_law_saturates_to_input_box():
    A, B = np.eye(1), np.eye(1)
    mdl = linear_model(A, B, u_bound=0.5)
    pb = OcpProblem(model=mdl, Np=6, Nc=1, Q=np.eye(1), R=np.eye(1), K=[[-10.0]], constrained_states=())
    sol = OcpSolver(pb).solve(StepParams(x0=np.array([4.0]), goal=np.zeros((7, 1))))
    assert np.all(np.abs(sol.inputs) <= 0.5 + 1e-12)
    assert sol.inputs[1, 0] == pytest.approx(-0.5)


def test_sqp_and_ipopt_agree_with_potential():
    """Two solvers, one problem with the collision potential active: same optimum."""
    mdl = build_model("auv", 0.1)
    pb = OcpProblem(model=mdl, Np=20, Nc=10, Q=AUV_Q, R=AUV_R, S=(0.25 * AUV_Q,),
                    collision=CollisionSpec(r_min=5.0), constrained_states=(5,))
    t = 0.1 * np.arange(21)
    goal = np.column_stack([t, 0 * t, 0 * t, 1 + 0 * t, 0 * t, 0 * t])
    other = np.column_stack([9.0 - t, 1.0 + 0 * t, np.pi + 0 * t, -1 + 0 * t, 0 * t, 0 * t])
    sp = StepParams(x0=np.array([0, 0, 0, 1.0, 0, 0]), goal=goal, u_ref=np.full(2, 0.075),
                    neighbours=other[None], align=np.zeros((1, 6)))
    a = OcpSolver(pb, SolverKind.sqp).solve(sp)
    b = OcpSolver(pb, SolverKind.ipopt).solve(sp)
    assert a.success and b.success
    assert a.phi > 0  # the potential is active here
    assert a.cost == pytest.approx(b.cost, rel=1e-5)


def test_closed_loop_respects_constraints_through_sharp_turns():
    """A right-angle path drives the turn rate to its bound; the nominal closed loop never exceeds it."""
    mdl = build_model("auv", 0.1)
    pb = OcpProblem(model=mdl, Np=20, Nc=10, Q=AUV_Q, R=AUV_R, constrained_states=(5,))
    path = WaypointPath([[0, 0], [20, 0], [20, 40]], speed=2.0)  # still moving at t = 20 s

    def goal(t, plans):
        return path(t + 0.1 * np.arange(21)), np.full(2, 0.15)

    res = simulate([SimAgent(Controller(OcpSolver(pb)), mdl, np.array([0, 0, 0, 2.0, 0, 0]), goal)], 200)
    traj, u = res.trajectory(0), res.inputs[0]
    limit = mdl.x_upper[5]
    assert np.max(np.abs(traj[:, 5])) <= limit + 1e-6
    assert np.max(np.abs(traj[:, 5])) >= 0.9 * limit  # the bound was active: the test can fail
    assert np.all(u >= mdl.u_lower - 1e-9) and np.all(u <= mdl.u_upper + 1e-9)
    assert res.counts[0].get("solver_failures", 0) == 0
    # It turned the corner and follows the second leg; with Q's heading weight 10x its
    # position weight the cross-track error at t = 20 s is about 4 (R_min is 5).
    assert np.linalg.norm(traj[-1, :2] - path(20.0)[0, :2]) < 5.0


def head_on(collision: CollisionSpec | None, steps=300):
    mdl = build_model("auv", 0.1)
    v = 1.0
    paths = [WaypointPath([[-30, 0], [30, 0]], v), WaypointPath([[30, 0.5], [-30, 0.5]], v)]
    x0s = [np.array([-30, 0, 0, v, 0, 0.0]), np.array([30, 0.5, np.pi, -v, 0, 0.0])]
    agents = []
    for i in range(2):
        pb = OcpProblem(model=mdl, Np=20, Nc=10, Q=AUV_Q, R=AUV_R, S=(np.zeros((6, 6)),),
                        collision=collision, constrained_states=(5,))

        def goal(t, plans, i=i):
            return paths[i](t + 0.1 * np.arange(21)), np.full(2, 0.15 * v / 2)

        agents.append(SimAgent(Controller(OcpSolver(pb)), mdl, x0s[i], goal, neighbours=(1 - i,)))
    res = simulate(agents, steps)
    return np.linalg.norm(res.trajectory(0)[:, :2] - res.trajectory(1)[:, :2], axis=1), res


@pytest.mark.long
def test_head_on_potential_keeps_r_min():
    r_min = 5.0
    d_with, res = head_on(CollisionSpec(r_min=r_min))
    d_without, _ = head_on(None)
    assert d_without.min() < r_min  # without the potential they pass 0.5 apart
    assert d_with.min() >= r_min  # exact true distance, at every sample
    assert all(c.get("solver_failures", 0) == 0 for c in res.counts)


def test_soft_constraints_give_the_least_excess_from_an_infeasible_state():
    """x+ = x + u, |u| <= 1, x <= 1 from x = 5: no input keeps x <= 1, and x_1 >= 4 whatever u.
    The soft OCP still solves; with the exact penalty its slack is the least possible excess,
    3 (u_0 = -1), and it is 0 where the hard problem is feasible."""
    mdl = linear_model(np.eye(1), np.eye(1), x_bound=1.0, u_bound=1.0)
    pb = OcpProblem(model=mdl, Np=5, Nc=3, Q=np.eye(1), R=np.eye(1), K=[[-0.5]])
    solver = OcpSolver(pb)
    goal = np.zeros((6, 1))
    sol = solver.solve(StepParams(x0=np.array([5.0]), goal=goal))
    assert sol.success
    assert sol.slack == pytest.approx(3.0, abs=1e-6)
    assert sol.U[0] == pytest.approx([-1.0], abs=1e-6)
    assert np.max(sol.states[1:, 0]) == pytest.approx(4.0, abs=1e-6)  # the box exceeded by the slack
    inside = solver.solve(StepParams(x0=np.array([0.5]), goal=goal))
    assert inside.success and inside.slack == 0.0 and np.max(inside.states[:, 0]) <= 1.0 + 1e-9


def test_a_failed_iterate_with_raised_slacks_is_a_plan_when_it_beats_the_warm_start():
    """x+ = x + u, |u| <= 1, x <= 1 from x = 5: the iterate U = -1 with zero slacks violates the
    softened box rows; raised to its violation (x_k - 1, the exact excess: 3, 2, 1 while u = -1)
    it is feasible and costs less than the warm start U = 0, so it is taken; U = 0 against the
    better start is not."""
    mdl = linear_model(np.eye(1), np.eye(1), x_bound=1.0, u_bound=1.0)
    pb = OcpProblem(model=mdl, Np=5, Nc=3, Q=np.eye(1), R=np.eye(1), K=[[-0.5]])
    solver = OcpSolver(pb)
    sp = StepParams(x0=np.array([5.0]), goal=np.zeros((6, 1)))
    p = solver.pack(sp)
    lbg, ubg = solver.bounds(sp)
    zero, down = np.zeros(3), -np.ones(3)
    start = np.concatenate([zero, solver.slacks(sp, zero, p)])
    w, ok, status = solver._repaired(sp, p, np.concatenate([down, np.zeros(solver._n_slack)]), start, "failed")
    assert ok and "slacks raised" in status
    sol = solver._solution(w, p, lbg, ubg, ok, status, 0, 0.0)
    assert sol.success and sol.max_violation <= 1e-9
    np.testing.assert_allclose(w[3:6], [3.0, 2.0, 1.0], atol=1e-12)  # x_1..x_3 = 4, 3, 2 against x <= 1
    assert sol.cost < solver.evaluate(sp, zero.reshape(3, 1)).cost
    better = np.concatenate([down, solver.slacks(sp, down, p)])
    _, ok_worse, _ = solver._repaired(sp, p, start, better, "failed")
    assert not ok_worse


def test_fallback_chain_when_the_solver_fails():
    """A solver allowed no iteration always fails: the shifted plan for as long as it has
    decisions left (Nc - 1 steps), the terminal law inside X_f, a safe stop outside it."""
    mdl = linear_model(np.eye(1), np.eye(1), x_bound=1.0, u_bound=1.0)
    pb = OcpProblem(model=mdl, Np=5, Nc=3, Q=np.eye(1), R=np.eye(1), terminal_level=100.0, K=[[-0.5]])
    ctl = Controller(OcpSolver(pb))
    goal = np.zeros((6, 1))
    ok = ctl.step(StepParams(x0=np.array([0.5]), goal=goal))
    assert ok.source is Source.optimal
    ctl.solver = OcpSolver(pb, sqp=SqpOptions(max_iter=0, tol_du_kink=0.0))
    bad = StepParams(x0=np.array([5.0]), goal=goal)
    first, second = ctl.step(bad), ctl.step(bad)
    assert first.source is second.source is Source.shifted_plan
    np.testing.assert_allclose([first.u, second.u], ok.solution.U[1:3])
    assert first.solution.slack >= 3.0  # followed although x <= 1 cannot hold from x = 5
    # Then the terminal law, the state being in X_f = {(x - 5)^2 <= 100} around the goal 5 ...
    tl = ctl.step(StepParams(x0=np.array([5.0]), goal=np.full((6, 1), 5.0)))
    assert tl.source is Source.terminal_law and tl.u == pytest.approx([0.0])
    # ... and a safe stop (the zero input) outside it.
    stop = ctl.step(StepParams(x0=np.array([5.0]), goal=np.full((6, 1), -50.0)))
    assert stop.source is Source.safe_stop and stop.u == pytest.approx([0.0])
    assert ctl.counts["solver_failures"] == 4
    assert ctl.counts[Source.shifted_plan] == 2
    assert ctl.counts[Source.terminal_law] == ctl.counts[Source.safe_stop] == 1


def test_sqp_accepts_a_feasible_descent_it_could_not_finish():
    """Rosenbrock's valley from (-1.2, 1) with w_1 <= 0.5: two iterations do not reach the optimum.
    After an Armijo step the iterate is feasible and below the start's cost, a plan better than the
    shifted one a fallback would follow, so it is accepted (decisions D50); with no step taken
    it is not."""
    w, p = ca.SX.sym("w", 2), ca.SX.sym("p", 0)
    f = (1 - w[0]) ** 2 + 100 * (w[1] - w[0] ** 2) ** 2
    w0, lbx, ubx = np.array([-1.2, 1.0]), np.full(2, -np.inf), np.array([0.5, np.inf])
    f0 = float(ca.substitute(f, w, ca.DM(w0)))
    args = (w0, np.zeros(0), lbx, ubx, np.zeros(0), np.zeros(0))
    res = DenseSqp(w, p, f, ca.SX(0, 1), SqpOptions(max_iter=2, tol_du_kink=0.0)).solve(*args)
    assert res.success and res.iterations == 2
    assert float(ca.substitute(f, w, ca.DM(res.w))) < f0 and res.w[0] <= 0.5
    assert not DenseSqp(w, p, f, ca.SX(0, 1), SqpOptions(max_iter=0, tol_du_kink=0.0)).solve(*args).success
    full = DenseSqp(w, p, f, ca.SX(0, 1)).solve(*args)
    assert full.success and full.status == "converged"
    np.testing.assert_allclose(full.w, [0.5, 0.25], atol=1e-6)  # the bound is active at the optimum


@pytest.mark.parametrize("field,kwargs,match", [
    ("Nc", {"Nc": 0}, "Nc: must be an integer"),
    ("Np", {"Np": 0}, "Np: must be a positive integer"),
    ("Q", {"Q": -np.eye(2)}, "Q: must be positive semidefinite"),
    ("R", {"R": np.zeros((1, 1))}, "R: must be positive definite"),
    ("Qf", {"Qf": np.eye(3)}, r"Qf: expected shape \(2, 2\)"),
])
def test_problem_validation_names_field(field, kwargs, match):
    mdl, Q, R, P, K = double_integrator()
    args = {"model": mdl, "Np": 5, "Nc": 2, "Q": Q, "R": R, **kwargs}
    with pytest.raises(ValueError, match=match):
        OcpProblem(**args)


def test_an_infeasible_qp_fails_the_solve_with_its_status():
    """w0 + w1 = 1 with |w| <= 0.1: the first QP is infeasible, and the SQP says so (DAQP's status)."""
    w, p = ca.SX.sym("w", 2), ca.SX.sym("p", 0)
    sqp = DenseSqp(w, p, ca.sumsqr(w), w[0] + w[1])
    res = sqp.solve(np.zeros(2), np.zeros(0), np.full(2, -0.1), np.full(2, 0.1), np.ones(1), np.ones(1))
    assert not res.success and res.iterations == 0
    assert res.status.startswith("QP failed: ") and "infeasib" in res.status
    # the next problem is solved: a failed QP leaves no hot start behind that refuses it (D83)
    res = sqp.solve(np.zeros(2), np.zeros(0), np.full(2, -1.0), np.full(2, 1.0), np.ones(1), np.ones(1))
    assert res.success, res.status
    np.testing.assert_allclose(res.w, [0.5, 0.5], atol=1e-8)


@pytest.mark.parametrize("f,status", [(lambda w: ca.log(w[0]) + ca.sumsqr(w), "non-finite function values"),
                                      (lambda w: ca.sumsqr(w) + w[1] ** 1.5, "non-finite Hessian")])
def test_non_finite_values_fail_the_solve_instead_of_raising(f, status):
    """log(0) = -inf at the start, and d2/dw1^2 of w1^1.5 at w1 = 0 is infinite while f and its
    gradient there are finite: each is a failed solve (the controller falls back), not an exception."""
    w, p = ca.SX.sym("w", 2), ca.SX.sym("p", 0)
    sqp = DenseSqp(w, p, f(w), w[0] + w[1])
    res = sqp.solve(np.zeros(2), np.zeros(0), np.full(2, -1.0), np.full(2, 1.0), np.zeros(1), np.zeros(1))
    assert not res.success and res.status == status and res.iterations == 0


def test_the_hessian_is_decomposed_over_the_curved_variables_only():
    """Variables that enter f and g linearly (the OCP's slacks) have no Hessian block: the SQP's Hessian
    covers the leading curved ones, and the convexified matrix has the eigenvalue floor on the rest."""
    w, p = ca.SX.sym("w", 4), ca.SX.sym("p", 0)
    sqp = DenseSqp(w, p, (w[0] - 1) ** 4 + w[0] * w[1] + 3 * w[2] + w[3], ca.vertcat(w[1] ** 2 - w[2]))
    assert sqp._n_curved == 2
    h = np.array([[-2.0, 1.0], [1.0, 2.0]])
    hc = convexified(h, np.zeros((0, 2)), 4)  # no working constraints: h is indefinite, reflected
    vals = np.linalg.eigvalsh(h)
    np.testing.assert_allclose(np.linalg.eigvalsh(hc[:2, :2]), np.sort(np.abs(vals)), rtol=1e-12)
    floor = 1e-8 * np.abs(vals).max()
    np.testing.assert_allclose(hc[2:, 2:], floor * np.eye(2), rtol=1e-12)
    assert not hc[:2, 2:].any() and not hc[2:, :2].any()


@pytest.mark.parametrize("limited", [True, False])
def test_the_terminal_law_keeps_the_auv_turn_rate_in_its_box(limited):
    """A goal at rest 10 m behind and to the side of an AUV cruising at 2 m/s, one free decision:
    the terminal law's tail turns it round. With the model's tail limit the turn rate stays within
    its bound at every step of the plan and no slack is paid; without it (the plain saturation of
    [3.14]) the tail spins the vehicle beyond the bound (decisions D81)."""
    from dataclasses import replace

    from agents.design.cruise_law import cruise_gain

    mdl = build_model("auv", 0.1)
    if not limited:
        mdl = replace(mdl, tail_limit=None)
    K = cruise_gain(mdl, 2.0, AUV_Q, 300 * AUV_R)[0]
    pb = OcpProblem(model=mdl, Np=20, Nc=1, Q=AUV_Q, R=AUV_R, K=K, heading_frame=True, constrained_states=(5,))
    goal = np.tile([-10.0, 5.0, np.pi, 0.0, 0.0, 0.0], (21, 1))
    sol = OcpSolver(pb).solve(StepParams(x0=np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0]), goal=goal,
                                         u_ref=np.zeros(2)))
    assert sol.success
    worst = float(np.max(np.abs(sol.outputs[:, 5])))
    if limited:
        assert worst <= mdl.turn_rate_max + 1e-9
        assert sol.slack == 0.0
    else:
        assert worst > 1.5 * mdl.turn_rate_max
        assert sol.slack > 0.1
