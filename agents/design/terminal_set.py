"""Terminal set X_f = {x : x' Qf x <= a} and terminal law u = K x (Algorithms 3 and 4).

Algorithm 4 (warm start): a DARE per vertex of the PLDI that covers the model
inside M (agents/design/admissible_set.py) with weights (Q - S~, R), the
largest ellipsoid inside all vertex ellipsoids, K from the DARE at the origin
[4.35]. Algorithm 3 (agents/design/terminal_lmi.py) then optimises the region
under the vertex LMIs, on the scale of M whose region is largest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from agents.design.admissible_set import Polytope, vertex_systems
from agents.design.riccati import dare, lqr_gain
from agents.design.terminal_lmi import TerminalResult, accepted, ellipsoid_volume, terminal_lmi, warm_feasible
from agents.models.base import VehicleModel


@dataclass(frozen=True)
class WarmStart:
    Qf: np.ndarray
    K: np.ndarray
    vertex_P: list[np.ndarray]
    volume: float


def warm_start(vertices, Q_tilde, R, A0, B0) -> WarmStart:
    """Algorithm 4: DARE per vertex, largest ellipsoid in their intersection [4.36]-[4.39], K [4.35].

    The vertex ellipsoids {x' P_v x <= 1} share the origin as centre, where the
    S-procedure reduces to W <= P_v^-1; we maximise log det W under those.
    """
    Ps = []
    for v, (A, B) in enumerate(vertices):
        try:
            Ps.append(dare(A, B, Q_tilde, R))
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ValueError(f"warm start: DARE of vertex {v} has no stabilising solution ({exc})") from None
    n = Q_tilde.shape[0]
    W = cp.Variable((n, n), symmetric=True)
    cons = [np.linalg.inv(P) - W >> 0 for P in Ps]
    cp.Problem(cp.Maximize(cp.log_det(W)), cons).solve(solver=cp.CLARABEL)
    if W.value is None:
        raise ValueError("warm start: the ellipsoid SDP failed")
    Qf = np.linalg.inv(W.value)
    Qf = 0.5 * (Qf + Qf.T)
    return WarmStart(Qf=Qf, K=lqr_gain(A0, B0, Qf, R), vertex_P=Ps, volume=ellipsoid_volume(Qf, 1.0))


@dataclass(frozen=True)
class TerminalDesign:
    M: Polytope
    scale: float
    vertices: list
    warm: WarmStart
    cold: TerminalResult  # Algorithm 4's ellipsoid and gain, scaled to be feasible (not optimised)
    optimised: TerminalResult  # Algorithm 3
    tries: list[tuple[float, float]]  # (scale of M, volume of the accepted region or 0)


# Scales of M tried before refining around the best: METHOD.md 8 tightens M
# "till the problem becomes feasible"; the largest feasible M is not the
# best one (the oscillator's region at scale 0.92 is 70x smaller than at
# 0.6), so the volume is maximised over the scale (decisions D13).
SCALE_GRID = np.linspace(0.05, 1.0, 20)
REFINE_STEPS = 12


def design_terminal(model: VehicleModel, M_stated: Polytope, Q_tilde, R, a: float = 1.0) -> TerminalDesign:
    """Shrink M by a common scale s of its state and input bounds to the s whose accepted
    Algorithm 3 region is largest, then Algorithm 4 and 3 on that M."""
    jac = model.jacobians()
    A0, B0 = (np.asarray(v) for v in jac(np.zeros(model.n), np.zeros(model.m)))
    tries: list[tuple[float, float]] = []

    def volume(s: float) -> float:
        Ms = M_stated.scaled(s)
        res = terminal_lmi(vertex_systems(model, Ms), Q_tilde, R, Ms, a)
        v = res.volume if accepted(res) else 0.0
        tries.append((float(s), v))
        return v

    vols = [volume(s) for s in SCALE_GRID]
    best = int(np.argmax(vols))
    if vols[best] == 0.0:
        raise ValueError("terminal design: no scale of M in (0, 1] gives feasible LMIs")
    lo = SCALE_GRID[max(best - 1, 0)]
    hi = SCALE_GRID[min(best + 1, len(SCALE_GRID) - 1)]
    g = (math.sqrt(5) - 1) / 2  # golden-section refinement of a unimodal volume
    for _ in range(REFINE_STEPS):
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        if volume(x1) >= volume(x2):
            hi = x2
        else:
            lo = x1
    s = max(tries, key=lambda t: t[1])[0]
    M = M_stated.scaled(s)
    vertices = vertex_systems(model, M)
    ws = warm_start(vertices, Q_tilde, R, A0, B0)
    return TerminalDesign(M=M, scale=s, vertices=vertices, warm=ws,
                          cold=warm_feasible(ws.Qf, ws.K, vertices, Q_tilde, R, M, a),
                          optimised=terminal_lmi(vertices, Q_tilde, R, M, a), tries=tries)
