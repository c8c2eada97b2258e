"""The solve loop of one agent: warm start, solve, and a counted fallback chain.

Every step: warm-start from the previous solution shifted by one step and
solve. When the solver fails (or its answer is infeasible), fall back, in
order, to
  1. the previous plan shifted by one step, while it has decisions left
     (recursive feasibility makes it the method's candidate solution; its
     constraint residual from the current state is logged),
  2. the terminal law u = sat(u_ref + K e) when the state is in X_f,
  3. a safe stop: the zero input projected into U (the AUV cuts its thrust).
Each fallback is counted and logged with the solver's status.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from agents.ocp.problem import StepParams
from agents.ocp.solver import FEASIBILITY_TOL, OcpSolver, Solution

log = logging.getLogger("dnmpc.agent")


class Source(StrEnum):
    optimal = "optimal"
    shifted_plan = "shifted_plan"
    terminal_law = "terminal_law"
    safe_stop = "safe_stop"


@dataclass
class ControlStep:
    u: np.ndarray
    source: Source
    solution: Solution  # the plan actually followed (a fallback's is evaluated, not optimised)
    solver_status: str
    solve_ms: float
    iterations: int


def shift(U: np.ndarray, k: int = 1) -> np.ndarray:
    """Drop the first k decisions, repeat the last one: the receding-horizon warm start."""
    return np.vstack([U[k:], np.repeat(U[-1:], k, axis=0)])


class Controller:
    def __init__(self, solver: OcpSolver):
        self.solver = solver
        self.counts: Counter[str] = Counter()
        self._last_U: np.ndarray | None = None  # decisions of the last plan followed
        self._age = 0  # steps since that plan was optimal

    def reset(self) -> None:
        self._last_U, self._age = None, 0

    def step(self, sp: StepParams) -> ControlStep:
        warm = None if self._last_U is None else shift(self._last_U)
        sol = self.solver.solve(sp, warm)
        self.counts["solves"] += 1
        if sol.success:
            self._last_U, self._age = sol.U, 0
            return ControlStep(sol.U[0], Source.optimal, sol, sol.status, sol.solve_ms, sol.iterations)
        self.counts["solver_failures"] += 1
        fallback = self._fallback(sp)
        self.counts[fallback.source] += 1
        log.warning("solve failed (%s, %d iterations): falling back to %s",
                    sol.status, sol.iterations, fallback.source)
        fallback.solver_status, fallback.solve_ms, fallback.iterations = sol.status, sol.solve_ms, sol.iterations
        return fallback

    def _fallback(self, sp: StepParams) -> ControlStep:
        pb, mdl = self.solver.problem, self.solver.problem.model
        if self._last_U is not None and self._age + 1 < pb.Nc:
            U = shift(self._last_U)
            plan = self.solver.evaluate(sp, U)
            if plan.slack > FEASIBILITY_TOL:
                log.warning("shifted plan exceeds the state constraints by %.3g from the current state", plan.slack)
            self._last_U, self._age = U, self._age + 1
            return ControlStep(U[0], Source.shifted_plan, plan, "", 0.0, 0)
        self.reset()
        z0 = np.asarray(mdl.output(sp.x0, mdl.safe_input())).ravel()
        e0 = z0 - np.asarray(sp.goal)[0]
        if pb.terminal_level is not None and e0 @ pb.Qf @ e0 <= pb.terminal_level:
            u_ref = np.zeros(mdl.m) if sp.u_ref is None else np.asarray(sp.u_ref, dtype=float)
            u = np.asarray(self.solver.terminal_law(z0, np.asarray(sp.goal)[0], u_ref)).ravel()
            return ControlStep(u, Source.terminal_law, self.solver.evaluate(sp, np.tile(u, (pb.Nc, 1))), "", 0.0, 0)
        u = mdl.safe_input()
        return ControlStep(u, Source.safe_stop, self.solver.evaluate(sp, np.tile(u, (pb.Nc, 1))), "", 0.0, 0)
