"""`dnmpc bench solver`: per-agent OCP solve time in a collision-relevant closed loop.

Three AUVs [5.94] on crossing references at 1 unit/s: agent 0 heads east
along y = 0, agent 1 north along x = 0 three seconds behind it, agent 2
south along x = 10 three and a half seconds ahead of it. Unperturbed, the
pairs (0, 1) and (0, 2) would pass 2.1 and 4.95 apart, inside R_min = 5, so
every agent has two neighbours and the potential [5.26] is active. Each
agent cooperates with the others (S^ij = 0.25 Q, alignment = the offset of
their references). (Three agents converging on one point at the same time
is a degenerate case for this potential: see docs/decisions.md D6.) The
closed loop runs 200 steps with the default solver (the dense SQP of
agents/ocp/sqp.py, its functions compiled to C: the first run of a horizon
compiles them, untimed, agents/ocp/codegen.py); the baseline re-solves agent 0's every problem of the
same run with IPOPT at its default options, interleaved step by step.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from agents.controller import Controller
from agents.models import build_model
from agents.ocp import CollisionSpec, OcpProblem, OcpSolver, SolverKind
from agents.ocp.codegen import Codegen
from agents.reference import WaypointPath
from agents.simulate import SimAgent, simulate

Q = np.diag([0.1, 0.1, 1, 0.1, 0.1, 1])
R = np.diag([0.01, 0.01])
R_MIN = 5.0
SPEED = 1.0
STEPS = 200
# (start, end) of each reference: crossings 3 s apart (see the module docstring)
ROUTES = (((-10.0, 0.0), (40.0, 0.0)), ((0.0, -13.0), (0.0, 37.0)), ((10.0, 13.0), (10.0, -37.0)))


def stats(ms) -> dict:
    ms = np.asarray(ms)
    return {"p50": float(np.median(ms)), "p95": float(np.percentile(ms, 95)), "max": float(ms.max())}


def crossing_fleet(Np: int, Nc: int):
    mdl = build_model("auv", 0.1)
    paths = [WaypointPath([a, b], SPEED) for a, b in ROUTES]
    agents, problems = [], []
    for i, (s, e) in enumerate(ROUTES):
        heading = np.arctan2(e[1] - s[1], e[0] - s[0])
        x0 = np.array([*s, heading, SPEED * np.cos(heading), SPEED * np.sin(heading), 0.0])
        others = tuple(j for j in range(3) if j != i)
        pb = OcpProblem(model=mdl, Np=Np, Nc=Nc, Q=Q, R=R, S=(0.25 * Q,) * 2,
                        collision=CollisionSpec(r_min=R_MIN), constrained_states=(5,))
        problems.append(pb)

        def goal(t, plans, i=i, Np=Np):
            return paths[i](t + 0.1 * np.arange(Np + 1)), np.full(2, 0.15 * SPEED / 2)

        def align(t, i=i, others=others):
            return np.array([paths[i](t)[0] - paths[j](t)[0] for j in others])

        solver = OcpSolver(pb, codegen=Codegen.wait)
        agents.append((SimAgent(Controller(solver), mdl, x0, goal, neighbours=others), align))
    return agents, problems


# Control horizon: measured at Np = 20 (200 steps, 600 solves, before the
# SQP evaluated into numpy buffers): Nc = 5 p50 1.79 ms, 2 failures; Nc = 8
# 2.14 ms, 0 failures; Nc = 10 2.71 ms, 1 failure. The Hessian of the
# Lagrangian grows with the decision count.
NC = 8


def run_one(Np: int, Nc: int = NC, steps: int = STEPS) -> dict:
    fleet, problems = crossing_fleet(Np, Nc)
    baseline = OcpSolver(problems[0], SolverKind.ipopt)
    base_ms, base_fail, base_cost = [], 0, []
    aligns = [a for _, a in fleet]
    agents = [s for s, _ in fleet]

    def observer(k, i, sp):
        sp.align = aligns[i](k * 0.1)
        if i == 0:
            sol = baseline.solve(sp)
            base_ms.append(sol.solve_ms)
            nonlocal base_fail
            base_fail += 0 if sol.success else 1
            base_cost.append(sol.cost if sol.success else np.nan)

    t0 = time.perf_counter()
    res = simulate(agents, steps, observer=observer)
    wall = time.perf_counter() - t0
    ms = np.concatenate(res.solve_ms)
    failures = sum(c.get("solver_failures", 0) for c in res.counts)
    pos = [res.trajectory(i)[:, :2] for i in range(3)]
    sep = min(np.linalg.norm(pos[a] - pos[b], axis=1).min() for a in range(3) for b in range(a + 1, 3))
    # Same problems, two solvers: the optimal values must agree where both converged.
    c_sqp = np.asarray(res.costs[0])  # NaN where a fallback was followed
    both = np.isfinite(c_sqp) & np.isfinite(base_cost)
    rel_gap = float(np.max(np.abs(c_sqp[both] - np.array(base_cost)[both]) / np.maximum(1.0, np.abs(c_sqp[both]))))
    return {
        "np": Np, "nc": Nc, "steps": steps, "agents": 3, "solves": int(ms.size),
        "solve_ms": stats(ms), "baseline_solve_ms": stats(base_ms),
        "speedup_p50": float(np.median(base_ms) / np.median(ms)),
        "failures": int(failures), "baseline_failures": int(base_fail),
        "iterations_p50": float(np.median(np.concatenate(res.iterations))),
        "max_cost_gap_vs_baseline": rel_gap,
        "min_separation": float(sep), "r_min": R_MIN, "wall_s": wall,
    }


def run(horizons=(20, 40), steps: int = STEPS) -> dict:
    runs = []
    for Np in horizons:
        print(f"bench solver: Np={Np}, {steps} steps", file=sys.stderr)
        runs.append(run_one(Np, steps=steps))
    return {**runs[0], "runs": runs}


def table(result: dict) -> str:
    return "\n".join(
        f"Np={r['np']:>2} Nc={r['nc']}: solve p50 {r['solve_ms']['p50']:.2f} ms, p95 {r['solve_ms']['p95']:.2f} ms, "
        f"max {r['solve_ms']['max']:.1f} ms, failures {r['failures']}/{r['solves']}; IPOPT p50 "
        f"{r['baseline_solve_ms']['p50']:.2f} ms ({r['speedup_p50']:.1f}x); min separation "
        f"{r['min_separation']:.2f} (R_min {r['r_min']})" for r in result["runs"])
