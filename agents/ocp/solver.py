"""Compile an OcpProblem once into a CasADi NLP; solve it every step with new parameters.

Single shooting: the decisions are u_0..u_{Nc-1} only; states are rolled out
with the nominal model, and u_l = sat(u_ref + K (z_l - g_l)) for l >= Nc
[3.14]. The multiplicative potential J (1 + Phi) [5.27] couples all stages,
so the NLP is dense anyway and single shooting keeps it smallest (m Nc
variables) for the dense SQP of agents/ocp/sqp.py.

Tightened state boxes [5.42] enter through the constraint bounds (lbg/ubg),
which CasADi takes at every call, so the tightening radii change nothing that
is compiled. Inputs stay hard (decision bounds); the state boxes and the
terminal set are soft: one slack s >= 0 per constrained row and step
relaxes it, and the cost pays the exact L1 penalty mu sum(s) (docs/decisions.md
D29; a slack shared by the horizon let the plan spend a violation the
terminal law's tail forced anyway at every step, the first included). So the NLP, and every QP of
the SQP started from a point whose slacks cover its violation, has a
solution from any measured state; where the hard problem is feasible and mu
exceeds its multipliers, the slacks are 0 at the optimum.
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from enum import StrEnum

import casadi as ca
import numpy as np

from agents.ocp.collision_potential import separation_penalty, smooth_potential
from agents.ocp.problem import OcpProblem, PotentialMode, StepParams
from agents.ocp.sqp import DenseSqp, SqpOptions

# Constraint residual accepted as feasible after a solve: well above the
# solvers' own primal tolerance (1e-6), far below any physical margin.
FEASIBILITY_TOL = 1e-5
class SolverKind(StrEnum):
    sqp = "sqp"  # agents/ocp/sqp.py with qpOASES: the default, chosen by `dnmpc bench solver`
    ipopt = "ipopt"  # IPOPT with its default options: the benchmark baseline


_IPOPT_OPTIONS = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "error_on_fail": False}


@dataclass
class Solution:
    success: bool
    status: str
    iterations: int
    solve_ms: float
    U: np.ndarray  # (Nc, m) decisions
    inputs: np.ndarray  # (Np, m) all inputs, terminal law included
    states: np.ndarray  # (Np+1, n) nominal prediction
    outputs: np.ndarray  # (Np+1, nz) fleet-coordinate plan
    cost: float  # J~ = J (1 + Phi) or J + w Phi (+ the slack penalty): the optimal value V
    J: float
    phi: float  # smooth potential at the solution
    max_violation: float  # of the softened constraints and the input bounds
    slack: float  # the largest slack: by how much a state box or the terminal set is exceeded


class OcpSolver:
    """The compiled solver of one OcpProblem; ``solve`` per step."""

    def __init__(self, problem: OcpProblem, kind: SolverKind = SolverKind.sqp, sqp: SqpOptions | None = None):
        self.problem = problem
        self.kind = SolverKind(kind)
        pb, mdl = problem, problem.model
        n, m, nz, Np, Nc, M = mdl.n, mdl.m, mdl.nz, pb.Np, pb.Nc, pb.n_neighbours
        U = ca.SX.sym("U", m, Nc)
        x0 = ca.SX.sym("x0", n)
        goal = ca.SX.sym("goal", nz, Np + 1)
        u_ref = ca.SX.sym("u_ref", m)
        plans = [ca.SX.sym(f"z{j}", nz, Np + 1) for j in range(M)]
        active = ca.SX.sym("active", M)
        align = ca.SX.sym("align", nz, M)
        rho = ca.SX.sym("rho", Np + 1)  # rho_x,k + rho_w,k of [5.24]
        rows = list(pb.constrained_states)
        n_terminal = (Np + 1 - Nc) if pb.terminal_level is not None else 0
        n_slack = Np * len(rows) + n_terminal
        slack = ca.SX.sym("slack", n_slack)  # one per hard row: the boxes step by step, then the terminal set

        # J = |r|^2 with r the stacked weighted residuals of [5.95].
        LQ, LR, LQf = (ca.DM(_sqrtm(a)) for a in (pb.Q, pb.R, pb.Qf))
        LS = [ca.DM(_sqrtm(s)) for s in pb.S]
        ulo, uhi = ca.DM(mdl.u_lower), ca.DM(mdl.u_upper)
        zs_, gs_, us_ = ca.SX.sym("z", nz), ca.SX.sym("g", nz), ca.SX.sym("u_ref", m)
        e = zs_ - gs_
        if pb.heading_frame:  # fleet coordinates (x, y, theta, xdot, ydot, thetadot): rotate by -theta_g
            c, s = ca.cos(gs_[2]), ca.sin(gs_[2])
            e = ca.vertcat(c * e[0] + s * e[1], -s * e[0] + c * e[1], e[2],
                           c * e[3] + s * e[4], -s * e[3] + c * e[4], e[5:])
        # u = sat(u_ref + K (z - g)) [3.14]; the controller's terminal-law fallback uses it too
        self.terminal_law = ca.Function("terminal_law", [zs_, gs_, us_],
                                        [ca.fmin(ca.fmax(us_ + ca.DM(pb.K) @ e, ulo), uhi)])
        x = x0
        xs, zs, us, res = [x0], [], [], []
        for k in range(Np):
            if k < Nc:
                u = U[:, k]
            else:  # terminal law about the goal [3.14], saturated to U
                z_pre = mdl.output(x, us[-1])
                u = self.terminal_law(z_pre, goal[:, k], u_ref)
            z = mdl.output(x, u)
            res += [LQ @ (z - goal[:, k]), LR @ u]
            for j in range(M):
                res.append(ca.sqrt(active[j]) * (LS[j] @ (z - plans[j][:, k] + align[:, j])))
            zs.append(z)
            us.append(u)
            x = mdl.f(x, u)
            xs.append(x)
        z_end = mdl.output(x, us[-1])
        zs.append(z_end)
        res.append(LQf @ (z_end - goal[:, Np]))
        residuals = ca.vertcat(*res)
        J = ca.sumsqr(residuals)

        phi = separation = 0
        if pb.collision is not None and M:
            pos = list(mdl.position)
            Z = ca.horzcat(*zs).T
            for j in range(M):
                phi += active[j] * smooth_potential(Z[:, pos], plans[j].T[:, pos], rho, pb.collision)
                separation += active[j] * separation_penalty(Z[:, pos], plans[j].T[:, pos], rho, pb.collision)
        if pb.collision is None:
            cost = J
        elif pb.collision.mode is PotentialMode.multiplicative:
            cost = J * (1 + phi) + pb.potential_scale * phi  # [5.27] with the cost floor J0 (decisions D6)
        else:
            cost = J + pb.potential_scale * phi  # [5.95]
        if pb.collision is not None:  # the pairwise separation beside the potential (decisions D-T1)
            cost = cost + pb.collision.separation_weight * separation
        cost = cost + pb.slack_penalty * ca.sum1(slack)  # exact L1 penalty of the soft constraints

        # Hard rows h(U) kept for the residual of a plan; each is softened by its slack in g:
        # x - s <= hi and x + s >= lo for the boxes, e' Qf e - s <= a for the terminal set.
        hard = []
        for k in range(1, Np + 1):  # tightened state boxes X~_l [5.42]
            if rows:
                hard.append(xs[k][rows])
        if pb.terminal_level is not None:  # terminal set x~_l in X_f, k = Nc..Np [5.16]
            for k in range(Nc, Np + 1):
                e = zs[k] - goal[:, k]
                hard.append(e.T @ ca.DM(pb.Qf) @ e)
        h = ca.vertcat(*hard) if hard else ca.SX(0, 1)
        self._n_box, self._n_terminal, self._n_slack, self._rows = Np * len(rows), n_terminal, n_slack, rows
        nb = self._n_box
        g = [h - slack, h[:nb] + slack[:nb]]  # upper rows (boxes, terminal set), lower rows (boxes)

        p = ca.vertcat(x0, ca.vec(goal), u_ref, *[ca.vec(z) for z in plans], active, ca.vec(align), rho)
        w = ca.vertcat(ca.vec(U), slack)
        gvec = ca.vertcat(*g) if g else ca.SX(0, 1)
        nlp = {"x": w, "p": p, "f": cost, "g": gvec}
        with _stdout_to_stderr():  # qpOASES prints its licence banner on stdout when built
            if self.kind is SolverKind.sqp:
                self._solver = DenseSqp(w, p, cost, gvec, sqp or SqpOptions(), n_scale=Nc * m)
            else:
                self._solver = ca.nlpsol("ocp", "ipopt", nlp, _IPOPT_OPTIONS)
        self._trajectory = ca.Function(
            "trajectory", [w, p], [ca.horzcat(*xs).T, ca.horzcat(*zs).T, ca.horzcat(*us).T, J, phi, cost, gvec,
                                   h]
        )
        self._lbx = np.concatenate([np.tile(mdl.u_lower, Nc), np.zeros(n_slack)])
        self._ubx = np.concatenate([np.tile(mdl.u_upper, Nc), np.full(n_slack, np.inf)])
        self.n_params = p.size1()

    def pack(self, sp: StepParams) -> np.ndarray:
        """Parameter vector of a step; missing neighbour data means inactive neighbours."""
        pb, mdl = self.problem, self.problem.model
        nz, Np, M = mdl.nz, pb.Np, pb.n_neighbours
        goal = _shape("goal", sp.goal, (Np + 1, nz))
        u_ref = np.zeros(mdl.m) if sp.u_ref is None else _shape("u_ref", sp.u_ref, (mdl.m,))
        plans = np.zeros((M, Np + 1, nz)) if sp.neighbours is None else _shape(
            "neighbours", sp.neighbours, (M, Np + 1, nz))
        active = (np.ones(M) if sp.neighbours is not None else np.zeros(M)) if sp.active is None else _shape(
            "active", sp.active, (M,))
        align = np.zeros((M, nz)) if sp.align is None else _shape("align", sp.align, (M, nz))
        rho = np.zeros(Np + 1)
        for name, r in (("rho_x", sp.rho_x), ("rho_w", sp.rho_w)):
            if r is not None:
                rho = rho + _shape(name, r, (Np + 1,))
        # CasADi vec() is column-major: a (nz, K) symbol is stored time-major as rows of z.
        return np.concatenate([
            _shape("x0", sp.x0, (mdl.n,)), goal.ravel(), u_ref,
            *[plans[j].ravel() for j in range(M)], active, align.ravel(), rho,
        ])

    def hard_bounds(self, sp: StepParams) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the hard rows: the tightened boxes [5.42] per step, then the terminal set [5.16]."""
        pb, mdl = self.problem, self.problem.model
        rows = self._rows
        rho_x = np.zeros(pb.Np + 1) if sp.rho_x is None else np.asarray(sp.rho_x, dtype=float)
        lo = [mdl.x_lower[rows] + rho_x[k] for k in range(1, pb.Np + 1)]
        hi = [mdl.x_upper[rows] - rho_x[k] for k in range(1, pb.Np + 1)]
        lo.append(np.full(self._n_terminal, -np.inf))
        hi.append(np.full(self._n_terminal, pb.terminal_level or 0.0))
        return np.concatenate(lo), np.concatenate(hi)

    def bounds(self, sp: StepParams) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the softened rows g: upper rows (boxes, terminal set), then lower rows (boxes)."""
        lo, hi = self.hard_bounds(sp)
        nb = self._n_box
        return (np.concatenate([np.full(len(hi), -np.inf), lo[:nb]]),
                np.concatenate([hi, np.full(nb, np.inf)]))

    def slacks(self, sp: StepParams, U: np.ndarray) -> np.ndarray:
        """The smallest slacks that make decisions U feasible: each hard row's violation."""
        p = self.pack(sp)
        h = np.asarray(self._trajectory(np.concatenate([np.ravel(U), np.zeros(self._n_slack)]), p)[-1]).ravel()
        lo, hi = self.hard_bounds(sp)
        return np.maximum(np.maximum(lo - h, h - hi), 0.0)

    def solve(self, sp: StepParams, warm: np.ndarray | None = None) -> Solution:
        """Solve one step; ``warm`` is a (Nc, m) initial guess (e.g. the shifted last solution)."""
        pb, mdl = self.problem, self.problem.model
        p = self.pack(sp)
        lbg, ubg = self.bounds(sp)
        if warm is None:
            warm = np.tile(np.clip(np.zeros(mdl.m) if sp.u_ref is None else sp.u_ref, mdl.u_lower, mdl.u_upper),
                           (pb.Nc, 1))
        warm = np.clip(np.asarray(warm, dtype=float), mdl.u_lower, mdl.u_upper)
        # Slacks that cover the warm start's violation: the SQP starts feasible, so its QPs are too.
        w0 = np.concatenate([warm.ravel(), self.slacks(sp, warm)])
        t0 = time.perf_counter()
        if self.kind is SolverKind.sqp:
            res = self._solver.solve(w0, p, self._lbx, self._ubx, lbg, ubg)
            solve_ms = 1e3 * (time.perf_counter() - t0)
            w, ok, status, iters = res.w, res.success, res.status, res.iterations
        else:
            res = self._solver(x0=w0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=lbg, ubg=ubg)
            solve_ms = 1e3 * (time.perf_counter() - t0)
            stats = self._solver.stats()
            ok, status, iters = bool(stats["success"]), str(stats["return_status"]), int(stats["iter_count"])
            w = np.asarray(res["x"]).ravel()
        return self._solution(w, p, lbg, ubg, ok, status, iters, solve_ms)

    def evaluate(self, sp: StepParams, U: np.ndarray) -> Solution:
        """The plan, cost and slacks of given decisions (no optimisation)."""
        p = self.pack(sp)
        lbg, ubg = self.bounds(sp)
        w = np.concatenate([np.asarray(U, dtype=float).ravel(), self.slacks(sp, U)])
        return self._solution(w, p, lbg, ubg, True, "evaluated", 0, 0.0)

    def _solution(self, w, p, lbg, ubg, ok, status, iters, solve_ms) -> Solution:
        pb, mdl = self.problem, self.problem.model
        xs, zs, us, J, phi, cost, g, _ = (np.asarray(v) for v in self._trajectory(w, p))
        g = g.ravel()
        viol = float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0)))
        u_viol = float(max(np.max(self._lbx - w, initial=0.0), np.max(w - self._ubx, initial=0.0)))
        viol = max(viol, u_viol)
        finite = bool(np.all(np.isfinite(w)) and np.isfinite(cost).all())
        success = ok and finite and viol <= FEASIBILITY_TOL
        if ok and not success:
            status = f"{status} (rejected: {'non-finite' if not finite else f'violation {viol:.2e}'})"
        nu = pb.Nc * mdl.m
        return Solution(
            success=success, status=status, iterations=iters, solve_ms=solve_ms,
            U=w[:nu].reshape(pb.Nc, mdl.m), inputs=us, states=xs, outputs=zs,
            cost=float(cost.item()), J=float(J.item()), phi=float(phi.item()), max_violation=viol,
            slack=float(np.max(w[nu:], initial=0.0)),
        )


@contextmanager
def _stdout_to_stderr():
    """Send what C++ code writes to file descriptor 1 to stderr for a while
    (stdout carries `--json` output and must hold nothing else)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _sqrtm(a: np.ndarray) -> np.ndarray:
    """Symmetric square root of a positive semidefinite matrix."""
    vals, vecs = np.linalg.eigh(a)
    return vecs @ np.diag(np.sqrt(np.maximum(vals, 0.0))) @ vecs.T


def _shape(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    return a
