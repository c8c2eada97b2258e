"""One-step robust controllable set, d_bar and the feasible region (Algorithms 5 and 6).

Algorithm 5 discretises the boundary of X_f into points x_f^i and, for each,
solves Problem 4.4.1 [4.44]-[4.47]

    max over w of  min over u of  -log(x_c' Qf x_c)
    s.t. x_f^i = f~(x_c, u) + w,  x_c' Qf x_c >= a,  x_c in X~_{Nc-1}, u in U, w in W~

i.e. the farthest state (in the Qf metric) that one admissible input brings
onto x_f^i, under the worst disturbance. The disturbance enters additively,
so the outer max is taken over the vertices of the box W~ (documented
choice: the inner value is evaluated at every vertex and the smallest
preimage kept). The inner problem is non-convex; it starts from the outward
normal of the ellipsoid at x_f^i. d_bar = min_i |x_c^i - x_f^i| [4.43].
Algorithm 6 applies the same operator to the boundary points of the previous
set: C_l = C_1(C_{l-1}), X_MPC = X_f U C_1 U ... U C_Nc [4.53].
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from agents.design.lipschitz import box_vertices
from agents.models.base import VehicleModel

# Step along the outward normal for the initial guess, relative to |x_f|.
NORMAL_STEP = 0.05


def ellipse_boundary(Qf: np.ndarray, a: float, n_points: int) -> np.ndarray:
    """Points of {x' Qf x = a} (2-D states), evenly spaced in angle of the unit circle."""
    if Qf.shape != (2, 2):
        raise ValueError(f"controllable set: boundary sampling needs a 2-D state, got {Qf.shape[0]}-D")
    L = np.linalg.cholesky(Qf)  # Qf = L L'
    th = np.linspace(0.0, 2 * np.pi, n_points, endpoint=False)
    circle = np.sqrt(a) * np.column_stack([np.cos(th), np.sin(th)])
    return np.linalg.solve(L.T, circle.T).T


class _Preimage:
    """The inner problem of Problem 4.4.1, compiled once (IPOPT): farthest x_c with f(x_c, u) + w = target."""

    def __init__(self, model: VehicleModel, Qf: np.ndarray):
        n, m = model.n, model.m
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u", m)
        target = ca.SX.sym("target", n)
        w = ca.SX.sym("w", n)
        level = ca.SX.sym("level")
        q = x.T @ ca.DM(Qf) @ x
        nlp = {"x": ca.vertcat(x, u), "p": ca.vertcat(target, w, level), "f": -ca.log(q),
               "g": ca.vertcat(model.f(x, u) + w - target, q - level)}
        self.n, self.m = n, m
        self.solver = ca.nlpsol("preimage", "ipopt", nlp, {"print_time": False, "ipopt.print_level": 0,
                                                           "ipopt.sb": "yes", "error_on_fail": False})

    def solve(self, target, w, level, x_lo, x_hi, u_lo, u_hi, x_guess) -> np.ndarray | None:
        res = self.solver(x0=np.concatenate([x_guess, np.zeros(self.m)]), p=np.concatenate([target, w, [level]]),
                          lbx=np.concatenate([x_lo, u_lo]), ubx=np.concatenate([x_hi, u_hi]),
                          lbg=np.concatenate([np.zeros(self.n), [0.0]]),
                          ubg=np.concatenate([np.zeros(self.n), [np.inf]]))
        if not self.solver.stats()["success"]:
            return None
        return np.asarray(res["x"]).ravel()


@dataclass(frozen=True)
class ControllableSet:
    targets: np.ndarray  # boundary points of the target set
    preimages: np.ndarray  # x_c^i under the worst disturbance (NaN where none exists)
    inputs: np.ndarray  # u^i with f~(x_c^i, u^i) + w^i = target i
    disturbances: np.ndarray  # the worst vertex w^i
    d_bar: float  # [4.43], over the points that have a preimage
    missing: int  # points where some disturbance leaves no admissible preimage


def one_step_set(model: VehicleModel, Qf, targets: np.ndarray, w_lo, w_hi, x_lo, x_hi, u_lo, u_hi,
                 solver: _Preimage | None = None) -> ControllableSet:
    """C_1 of the set bounded by ``targets``: the worst-case farthest preimage of each point."""
    solver = solver or _Preimage(model, Qf)
    w_vertices = box_vertices(np.asarray(w_lo, dtype=float), np.asarray(w_hi, dtype=float))
    pre = np.full_like(targets, np.nan)
    inputs = np.full((len(targets), model.m), np.nan)
    dist = np.full_like(targets, np.nan)
    for i, xt in enumerate(targets):
        normal = Qf @ xt
        guess = xt + NORMAL_STEP * np.linalg.norm(xt) * normal / np.linalg.norm(normal)
        level = float(xt @ Qf @ xt)
        best = None
        for w in w_vertices:  # outer max over w: keep the nearest (worst) preimage
            sol = solver.solve(xt, w, level, x_lo, x_hi, u_lo, u_hi, guess)
            if sol is None:
                best = None  # some disturbance leaves no admissible preimage outside the set
                break
            xc = sol[: model.n]
            if best is None or xc @ Qf @ xc < best[0] @ Qf @ best[0]:
                best = (xc, sol[model.n :], w)
        if best is not None:
            pre[i], inputs[i], dist[i] = best
    ok = ~np.isnan(pre[:, 0])
    d_bar = float(np.min(np.linalg.norm(pre[ok] - targets[ok], axis=1))) if ok.any() else 0.0
    return ControllableSet(targets=targets, preimages=pre, inputs=inputs, disturbances=dist, d_bar=d_bar,
                           missing=int((~ok).sum()))


def feasibility_lhs(Nc: int, L_fx: float, L_fw: float, L_gw: float,
                    xi_x: float, xi_w: float, e_x: float, e_w: float) -> float:
    """Left side of the recursive feasibility condition [3.36] (<= d_bar to hold).

    The quotient (L_fx^(Nc-1) - L_gw^(Nc-1)) / (L_fx - L_gw) is evaluated as
    sum_k L_fx^k L_gw^(Nc-2-k), finite when L_fx = L_gw.
    """
    k = Nc - 1
    quotient = sum(L_fx**j * L_gw ** (k - 1 - j) for j in range(k))
    return L_fx**k * ((L_fx + 1) * xi_x + L_fw * xi_w + e_x) + L_fw * quotient * ((L_gw + 1) * xi_w + e_w)


def feasibility_lhs_multi(Nc: int, L_fx: float, xi_x: float, e_x: float) -> float:
    """[5.48]: L_fx^(Nc-1) ((L_fx + 1) xi_x + e_x)."""
    return L_fx ** (Nc - 1) * ((L_fx + 1) * xi_x + e_x)


def feasible_region(model: VehicleModel, Qf, a, Nc: int, n_points: int, w_lo, w_hi,
                    x_lo_steps, x_hi_steps, u_lo, u_hi) -> list[ControllableSet]:
    """Algorithm 6: C_1 .. C_Nc, C_l built on C_{l-1}'s boundary, states in X~_{Nc-l}."""
    solver = _Preimage(model, Qf)
    sets = []
    targets = ellipse_boundary(Qf, a, n_points)
    for l_ in range(1, Nc + 1):
        k = Nc - l_
        c = one_step_set(model, Qf, targets, w_lo, w_hi, x_lo_steps[k], x_hi_steps[k], u_lo, u_hi, solver)
        sets.append(c)
        ok = ~np.isnan(c.preimages[:, 0])
        # Where no preimage exists the set does not grow: keep the old boundary point.
        targets = np.where(ok[:, None], c.preimages, targets)
    return sets
