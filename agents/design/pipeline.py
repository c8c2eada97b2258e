"""Algorithm 1 for a single system: offline design (Alg. 2-6) and the online run.

Offline: Lipschitz constants, prediction-error bounds and tightened sets
(Alg. 2), terminal ingredients (Alg. 4 then 3, with M tightened until the
LMIs are feasible), the one-step controllable set and d_bar (Alg. 5), the
recursive feasibility condition [3.36], the feasible region (Alg. 6).
Online (Example 4.6.1): the true plant with its disturbance, the nominal
model in the controller with the tightened constraints and the terminal set.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from agents.controller import Controller
from agents.design.admissible_set import Polytope
from agents.design.controllable_set import ellipse_boundary, feasibility_lhs, feasible_region, one_step_set
from agents.design.lipschitz import Measure, lipschitz_constants
from agents.design.terminal_set import TerminalDesign, design_terminal
from agents.design.tightening import rho_single, tighten_box
from agents.models.base import VehicleModel
from agents.ocp import OcpProblem, OcpSolver
from agents.simulate import SimAgent, simulate


@dataclass(frozen=True)
class DesignInputs:
    model: VehicleModel  # nominal [3.62]
    plant: VehicleModel  # true [3.59]
    Np: int
    Nc: int
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    x0: np.ndarray
    xi_x: float
    xi_w: float
    e_x_rel: float  # |f - f~| <= e_x_rel |x| over X
    e_w_rel: float  # |g - g~| <= e_w_rel |w| over W
    L_fw: float
    L_gw: float
    w_max: np.ndarray  # |w_i| <= w_max_i
    lipschitz_measure: Measure
    S_tilde_factor: float
    terminal_level: float
    M_x_max: np.ndarray
    M_u_max: np.ndarray
    boundary_points: int
    disturbance_decay: float  # w+ = decay w + phi [3.60]
    phi_max: float
    steps: int
    seed: int


@dataclass
class Design:
    report: dict
    rho_x: np.ndarray
    rho_w: np.ndarray
    x_lo: np.ndarray  # tightened boxes, (Np+1, n)
    x_hi: np.ndarray
    terminal: TerminalDesign
    c1: object
    sets: list


def design(inp: DesignInputs) -> Design:
    m = inp.model
    t0 = time.perf_counter()
    lip = lipschitz_constants(m, m.x_lower, m.x_upper, m.u_lower, m.u_upper, measure=inp.lipschitz_measure)
    e_x = inp.e_x_rel * float(np.linalg.norm(np.maximum(-m.x_lower, m.x_upper)))
    e_w = inp.e_w_rel * float(np.linalg.norm(inp.w_max))
    rho_x, rho_w = rho_single(inp.Np, lip.L_fx, inp.L_fw, inp.L_gw, inp.xi_x, inp.xi_w, e_x, e_w)  # [3.19]-[3.20]
    x_lo, x_hi = tighten_box(m.x_lower, m.x_upper, rho_x)  # [3.29]
    t_alg2 = time.perf_counter() - t0

    t0 = time.perf_counter()
    Q_tilde = inp.Q - inp.S_tilde_factor * inp.S
    M = Polytope(-inp.M_x_max, inp.M_x_max, -inp.M_u_max, inp.M_u_max)
    term = design_terminal(m, M, Q_tilde, inp.R, inp.terminal_level)
    t_alg34 = time.perf_counter() - t0

    Qf, a = term.optimised.Qf, inp.terminal_level
    k = inp.Nc - 1
    w_hi = inp.w_max - rho_w[k]  # W~_{Nc-1}
    t0 = time.perf_counter()
    c1 = one_step_set(m, Qf, ellipse_boundary(Qf, a, inp.boundary_points), -w_hi, w_hi,
                      x_lo[k], x_hi[k], m.u_lower, m.u_upper)
    t_alg5 = time.perf_counter() - t0
    lhs = feasibility_lhs(inp.Nc, lip.L_fx, inp.L_fw, inp.L_gw, inp.xi_x, inp.xi_w, e_x, e_w)  # [3.36]

    t0 = time.perf_counter()
    sets = feasible_region(m, Qf, a, inp.Nc, inp.boundary_points, -w_hi, w_hi, x_lo, x_hi, m.u_lower, m.u_upper)
    t_alg6 = time.perf_counter() - t0
    report = {
        "lipschitz": {"L_fx": lip.L_fx, "L_fu": lip.L_fu, "L_fw": inp.L_fw, "L_gw": inp.L_gw,
                      "measure": str(lip.measure), "points": lip.points},
        "bounds": {"xi_x": inp.xi_x, "xi_w": inp.xi_w, "e_x": e_x, "e_w": e_w},
        "rho_x": rho_x.tolist(), "rho_w": rho_w.tolist(),
        "tightened": {"lower": x_lo.tolist(), "upper": x_hi.tolist()},
        "M": {"scale": term.scale, "x_max": term.M.x_hi.tolist(), "u_max": term.M.u_hi.tolist(),
              "tries": [{"scale": s, "volume": v} for s, v in term.tries]},
        "warm_start": {"Qf": term.warm.Qf.tolist(), "K": term.warm.K.tolist()},
        "terminal": {"Qf": Qf.tolist(), "K": term.optimised.K.tolist(), "a": a,
                     "volume_cold": term.cold.volume, "volume_warm": term.optimised.volume,
                     "vertex_spectral_radius_max": term.optimised.spectral_radius_max,
                     "min_lmi_eigenvalue": term.optimised.min_lmi_eigenvalue, "status": term.optimised.status},
        "controllable": {"d_bar": c1.d_bar, "n_points": inp.boundary_points, "missing": c1.missing},
        "feasibility": {"lhs": lhs, "d_bar": c1.d_bar, "holds": bool(c1.missing == 0 and lhs <= c1.d_bar)},
        "x_mpc": {"n_sets": len(sets) + 1, "missing": [s.missing for s in sets]},
        "timings_s": {"alg2": t_alg2, "alg3_4": t_alg34, "alg5": t_alg5, "alg6": t_alg6},
    }
    return Design(report, rho_x, rho_w, x_lo, x_hi, term, c1, sets)


def online(inp: DesignInputs, d: Design) -> tuple[dict, object]:
    """Example 4.6.1: regulate the true plant from x0 to the origin for ``steps`` samples."""
    m = inp.model
    term = d.terminal.optimised
    pb = OcpProblem(model=m, Np=inp.Np, Nc=inp.Nc, Q=inp.Q, R=inp.R, Qf=term.Qf, K=term.K,
                    terminal_level=inp.terminal_level)
    ctl = Controller(OcpSolver(pb))
    rng = np.random.default_rng(inp.seed)
    w = np.zeros(m.n)

    def disturbance(k, x):  # [3.60]: w+ = decay w + phi, |phi| <= phi_max, normally distributed
        nonlocal w
        w = inp.disturbance_decay * w + np.clip(rng.normal(0, inp.phi_max / 3, m.n), -inp.phi_max, inp.phi_max)
        return w

    def goal(t, plans):
        return np.zeros((inp.Np + 1, m.nz)), None

    agent = SimAgent(ctl, inp.plant, inp.x0, goal, rho_x=d.rho_x, disturbance=disturbance)
    t0 = time.perf_counter()
    res = simulate([agent], inp.steps)
    wall = time.perf_counter() - t0
    x = res.trajectory(0)
    u = res.inputs[0]
    tol = 1e-9
    violations = int(np.sum(np.any((x < m.x_lower - tol) | (x > m.x_upper + tol), axis=1))
                     + np.sum(np.any((u < m.u_lower - tol) | (u > m.u_upper + tol), axis=1)))
    tail = x[-len(x) // 5 :]
    report = {"steps": inp.steps, "compute_s": float(np.sum(res.solve_ms[0]) / 1e3), "wall_s": wall,
              "solve_ms_p50": float(np.median(res.solve_ms[0])), "violations": violations,
              "solver_failures": int(res.counts[0].get("solver_failures", 0)),
              # Algorithm 1 guarantees recursive feasibility: the soft constraints' slacks stay 0
              "slack_max": float(np.max(res.slacks[0], initial=0.0)),
              "slack_steps": int(np.sum(res.slacks[0] > 0)),
              "settled_radius": float(np.max(np.linalg.norm(tail, axis=1))),
              "final_state": x[-1].tolist(),
              "in_terminal_set_at_end": bool(x[-1] @ term.Qf @ x[-1] <= inp.terminal_level)}
    return report, res
