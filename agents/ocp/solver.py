"""Compile an OcpProblem once into a CasADi NLP (agents/ocp/nlp.py); solve it every step with new parameters.

Every solve starts from slacks that cover the warm start's violation, so the
NLP, and every QP of the SQP, has a solution from any measured state; where
the hard problem is feasible and mu exceeds its multipliers, the slacks are 0
at the optimum (docs/decisions.md D29).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import StrEnum

import casadi as ca
import numpy as np

from agents.buffered import Buffered
from agents.ocp.codegen import Codegen
from agents.ocp.nlp import transcribe
from agents.ocp.problem import OcpProblem, StepParams
from agents.ocp.sqp import DenseSqp, SqpOptions

# Constraint residual accepted as feasible after a solve: well above the
# solvers' own primal tolerance (1e-6), far below any physical margin.
FEASIBILITY_TOL = 1e-5


class SolverKind(StrEnum):
    sqp = "sqp"  # agents/ocp/sqp.py with DAQP: the default, chosen by `dnmpc bench solver`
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

    def __init__(self, problem: OcpProblem, kind: SolverKind = SolverKind.sqp, sqp: SqpOptions | None = None,
                 codegen: Codegen | None = None):
        """``codegen``: how the SQP's functions are compiled (agents/ocp/codegen.py; None: $DNMPC_CODEGEN)."""
        self.problem = problem
        self.kind = SolverKind(kind)
        nlp = transcribe(problem)
        if self.kind is SolverKind.sqp:
            self._solver = DenseSqp(nlp.w, nlp.p, nlp.cost, nlp.g, sqp or SqpOptions(),
                                    n_scale=problem.Nc * problem.model.m, codegen=codegen)
        else:
            self._solver = ca.nlpsol("ocp", "ipopt", {"x": nlp.w, "p": nlp.p, "f": nlp.cost, "g": nlp.g},
                                     _IPOPT_OPTIONS)
        self.terminal_law = nlp.terminal_law
        # through its buffer: the DM call cost 330 us of CPU against 54, twice per solve (decisions D71)
        self._trajectory = Buffered(nlp.trajectory)
        self._n_box, self._n_terminal, self._n_slack, self._rows = nlp.n_box, nlp.n_terminal, nlp.n_slack, nlp.rows
        self._lbx, self._ubx = nlp.lbx, nlp.ubx
        self.n_params = nlp.p.size1()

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
        lo = (mdl.x_lower[rows] + rho_x[1:, None]).ravel()  # step by step, k = 1..Np
        hi = (mdl.x_upper[rows] - rho_x[1:, None]).ravel()
        return (np.concatenate([lo, np.full(self._n_terminal, -np.inf)]),
                np.concatenate([hi, np.full(self._n_terminal, pb.terminal_level or 0.0)]))

    def bounds(self, sp: StepParams) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the softened rows g: upper rows (boxes, terminal set), then lower rows (boxes)."""
        lo, hi = self.hard_bounds(sp)
        nb = self._n_box
        return (np.concatenate([np.full(len(hi), -np.inf), lo[:nb]]),
                np.concatenate([hi, np.full(nb, np.inf)]))

    def slacks(self, sp: StepParams, U: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """The smallest slacks that make decisions U feasible: each hard row's violation (p: sp packed)."""
        p = self.pack(sp) if p is None else p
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
        w0 = np.concatenate([warm.ravel(), self.slacks(sp, warm, p)])
        t0 = time.perf_counter()
        if self.kind is SolverKind.sqp:
            res = self._solver.solve(w0, p, self._lbx, self._ubx, lbg, ubg)
            w, ok, status, iters = res.w, res.success, res.status, res.iterations
            if not ok:
                w, ok, status = self._repaired(sp, p, w, w0, status)
            solve_ms = 1e3 * (time.perf_counter() - t0)
        else:
            res = self._solver(x0=w0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=lbg, ubg=ubg)
            solve_ms = 1e3 * (time.perf_counter() - t0)
            stats = self._solver.stats()
            ok, status, iters = bool(stats["success"]), str(stats["return_status"]), int(stats["iter_count"])
            w = np.asarray(res["x"]).ravel()
        return self._solution(w, p, lbg, ubg, ok, status, iters, solve_ms)

    def _repaired(self, sp: StepParams, p: np.ndarray, w: np.ndarray, w0: np.ndarray, status: str):
        """A failed SQP's last iterate with its slacks raised to its rows' violation (decisions D57).

        Only the softened rows can be violated there (the inputs are clipped to U): the soft OCP is
        feasible at every U, so the iterate's inputs with covering slacks are a plan of the problem.
        It is taken when it costs less than the warm start (the shifted plan a fallback would fly)."""
        nu = self.problem.Nc * self.problem.model.m
        U = np.clip(w[:nu], self._lbx[:nu], self._ubx[:nu])
        if not np.all(np.isfinite(U)):
            return w, False, status
        repaired = np.concatenate([U, self.slacks(sp, U, p)])
        cost, start = (float(np.asarray(self._trajectory(v, p)[5]).item()) for v in (repaired, w0))
        if np.isfinite(cost) and cost < start:
            return repaired, True, f"{status}; slacks raised to the iterate's violation"
        return w, False, status

    def evaluate(self, sp: StepParams, U: np.ndarray) -> Solution:
        """The plan, cost and slacks of given decisions (no optimisation)."""
        p = self.pack(sp)
        lbg, ubg = self.bounds(sp)
        w = np.concatenate([np.asarray(U, dtype=float).ravel(), self.slacks(sp, U, p)])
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


def _shape(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    return a
