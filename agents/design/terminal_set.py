"""Terminal set X_f = {x : x' Qf x <= a} and terminal law u = K x (Algorithms 3 and 4).

The admissible set is the polytope M = {(x, u) : c_v x + d_v u <= 1} [4.13];
the nominal model inside M is covered by the PLDI of its Jacobians at the
vertices of M's box [4.23]-[4.24]. Algorithm 4 (warm start): a DARE per
vertex with weights (Q - S~, R), the largest ellipsoid inside all vertex
ellipsoids, K from the DARE at the origin [4.35]. Algorithm 3: maximise
log det W1 under the vertex LMIs [4.27]-[4.31], Qf = W1^-1, K = W2 W1^-1
[4.33]. Every solution is accepted only after its LMIs are re-checked by
eigenvalues and K is checked to stabilise every vertex system. Algorithm 3
is a convex SDP solved to its global optimum by an interior-point method
(Clarabel), so "warm-started" means: the optimised region is compared with
the region Algorithm 4's (Qf, K) certify on their own (decisions D13).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.linalg as sl

from agents.design.lipschitz import box_vertices
from agents.design.riccati import dare, lqr_gain
from agents.models.base import VehicleModel

# Eigenvalue tolerance of the LMI re-check, relative to the matrix's largest
# entry: conic solvers stop at ~1e-8 relative gaps, so a true solution passes
# and an "optimal_inaccurate" point of an infeasible problem does not.
LMI_TOL = 1e-6
# Spectral radius that counts as stabilising: strictly inside the unit circle.
STABLE_RADIUS = 1.0 - 1e-9


@dataclass(frozen=True)
class Polytope:
    """M as a box: x_lo <= x <= x_hi, u_lo <= u <= u_hi (origin strictly inside)."""

    x_lo: np.ndarray
    x_hi: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray

    def __post_init__(self):
        for name in ("x_lo", "u_lo"):
            if np.any(getattr(self, name) >= 0):
                raise ValueError(f"M.{name}: lower bounds must be negative (origin inside M)")
        for name in ("x_hi", "u_hi"):
            if np.any(getattr(self, name) <= 0):
                raise ValueError(f"M.{name}: upper bounds must be positive (origin inside M)")

    def scaled(self, s: float) -> Polytope:
        return Polytope(s * self.x_lo, s * self.x_hi, s * self.u_lo, s * self.u_hi)

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(C, D) of [4.13]: one row per bound, c_v x + d_v u <= 1."""
        n, m = self.x_lo.size, self.u_lo.size
        C, D = [], []
        for i in range(n):
            for b in (self.x_hi[i], self.x_lo[i]):
                c = np.zeros(n)
                c[i] = 1.0 / b
                C.append(c)
                D.append(np.zeros(m))
        for i in range(m):
            for b in (self.u_hi[i], self.u_lo[i]):
                d = np.zeros(m)
                d[i] = 1.0 / b
                C.append(np.zeros(n))
                D.append(d)
        return np.array(C), np.array(D)


def vertex_systems(model: VehicleModel, M: Polytope) -> list[tuple[np.ndarray, np.ndarray]]:
    """(A_v, B_v): Jacobians of f~ at the 2^(n+m) vertices of M [4.23]-[4.24]."""
    jac = model.jacobians()
    pts = box_vertices(np.concatenate([M.x_lo, M.u_lo]), np.concatenate([M.x_hi, M.u_hi]))
    return [tuple(np.asarray(v) for v in jac(p[: model.n], p[model.n :])) for p in pts]


def ellipsoid_volume(Qf: np.ndarray, a: float) -> float:
    n = Qf.shape[0]
    unit = math.pi ** (n / 2) / math.gamma(n / 2 + 1)
    return float(unit * a ** (n / 2) / math.sqrt(np.linalg.det(Qf)))


def spectral_radius_max(vertices, K: np.ndarray) -> float:
    return float(max(np.max(np.abs(np.linalg.eigvals(A + B @ K))) for A, B in vertices))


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
class TerminalResult:
    Qf: np.ndarray
    K: np.ndarray
    a: float
    volume: float
    min_lmi_eigenvalue: float  # relative to each LMI's scale; >= -LMI_TOL when accepted
    spectral_radius_max: float
    status: str


def _lmis(W1, W2, vertices, Qs, Rs, C, D, a):
    """The matrices of [4.27]-[4.31] as cvxpy expressions (or numbers, for numpy inputs)."""
    n, m = Qs.shape[0], Rs.shape[0]
    bmat = cp.bmat if isinstance(W1, cp.Expression) else np.block
    out = []
    for A, B in vertices:
        AW = A @ W1 + B @ W2
        out.append(bmat([
            [W1, AW.T, W1 @ Qs, W2.T @ Rs],
            [AW, W1, np.zeros((n, n)), np.zeros((n, m))],
            [Qs @ W1, np.zeros((n, n)), np.eye(n), np.zeros((n, m))],
            [Rs @ W2, np.zeros((m, n)), np.zeros((m, n)), np.eye(m)],
        ]))
    for c, d in zip(C, D, strict=True):
        row = c[None, :] @ W1 + d[None, :] @ W2
        out.append(bmat([[np.array([[1.0 / a]]), row], [row.T, W1]]))
    return out


def min_relative_eigenvalue(mats) -> float:
    worst = math.inf
    for M in mats:
        M = 0.5 * (M + M.T)
        worst = min(worst, float(np.linalg.eigvalsh(M).min() / max(1.0, np.max(np.abs(M)))))
    return worst


class _Algorithm3:
    """The SDP of [4.27]-[4.31] built once per shape with cvxpy Parameters (DPP), so that
    the bisection over M re-solves it without compiling it again.

    It is posed in coordinates scaled by M's half-widths, x = Tx x~, u = Tu u~:
    the data are O(1) there (W1 of the oscillator is O(1e-3) unscaled, where
    Clarabel stopped at "optimal_inaccurate").
    """

    def __init__(self, n: int, m: int, n_vertices: int, n_rows: int, a: float):
        self.W1 = cp.Variable((n, n), symmetric=True)
        self.W2 = cp.Variable((m, n))
        self.A = [cp.Parameter((n, n)) for _ in range(n_vertices)]
        self.B = [cp.Parameter((n, m)) for _ in range(n_vertices)]
        self.Qs = cp.Parameter((n, n))
        self.Rs = cp.Parameter((m, m))
        self.C = cp.Parameter((n_rows, n))
        self.D = cp.Parameter((n_rows, m))
        W1, W2 = self.W1, self.W2
        zn, znm = np.zeros((n, n)), np.zeros((n, m))
        cons = [W1 >> 0]
        for A, B in zip(self.A, self.B, strict=True):
            AW = A @ W1 + B @ W2
            L = cp.bmat([[W1, AW.T, W1 @ self.Qs, W2.T @ self.Rs],
                         [AW, W1, zn, znm],
                         [self.Qs @ W1, zn, np.eye(n), znm],
                         [self.Rs @ W2, znm.T, znm.T, np.eye(m)]])
            cons.append(0.5 * (L + L.T) >> 0)
        for v in range(n_rows):
            row = self.C[v : v + 1, :] @ W1 + self.D[v : v + 1, :] @ W2
            L = cp.bmat([[np.array([[1.0 / a]]), row], [row.T, W1]])
            cons.append(0.5 * (L + L.T) >> 0)
        self.problem = cp.Problem(cp.Maximize(cp.log_det(W1)), cons)


_CACHE: dict[tuple, _Algorithm3] = {}


def terminal_lmi(vertices, Q_tilde, R, M: Polytope, a: float = 1.0) -> TerminalResult:
    """Algorithm 3: maximise log det W1 subject to [4.27]-[4.31]; re-check every LMI."""
    n, m = Q_tilde.shape[0], R.shape[0]
    C, D = M.rows()
    Tx = np.diag(np.maximum(-M.x_lo, M.x_hi))
    Tu = np.diag(np.maximum(-M.u_lo, M.u_hi))
    Tx_inv = np.linalg.inv(Tx)
    key = (n, m, len(vertices), len(C), a)
    if key not in _CACHE:
        _CACHE[key] = _Algorithm3(*key)
    sdp = _CACHE[key]
    for par, (A, _) in zip(sdp.A, vertices, strict=True):
        par.value = Tx_inv @ A @ Tx
    for par, (_, B) in zip(sdp.B, vertices, strict=True):
        par.value = Tx_inv @ B @ Tu
    sdp.Qs.value = sl.sqrtm(Tx @ Q_tilde @ Tx).real
    sdp.Rs.value = sl.sqrtm(Tu @ R @ Tu).real
    sdp.C.value, sdp.D.value = C @ Tx, D @ Tu
    nan = TerminalResult(np.full((n, n), np.nan), np.full((m, n), np.nan), a, 0.0, -math.inf, math.inf, "")
    try:
        with warnings.catch_warnings():  # "may be inaccurate": the eigenvalue re-check below decides
            warnings.simplefilter("ignore", UserWarning)
            sdp.problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        return TerminalResult(**{**nan.__dict__, "status": f"solver error: {exc}"})
    if sdp.W1.value is None or sdp.problem.status not in ("optimal", "optimal_inaccurate"):
        return TerminalResult(**{**nan.__dict__, "status": str(sdp.problem.status)})
    if np.linalg.eigvalsh(sdp.W1.value).min() <= 0:  # an inaccurate point of an infeasible problem
        return TerminalResult(**{**nan.__dict__, "status": f"{sdp.problem.status}: W1 not positive definite"})
    # Back to physical coordinates: W1 = Tx W1~ Tx, W2 = Tu W2~ Tx.
    w1 = Tx @ sdp.W1.value @ Tx
    w2 = Tu @ sdp.W2.value @ Tx
    scaled = _lmis(sdp.W1.value, sdp.W2.value, [(p.value, q.value) for p, q in zip(sdp.A, sdp.B, strict=True)],
                   sdp.Qs.value, sdp.Rs.value, sdp.C.value, sdp.D.value, a)
    lmi_min = min(min_relative_eigenvalue(scaled), float(np.linalg.eigvalsh(sdp.W1.value).min()))
    Qf = np.linalg.inv(w1)
    Qf = 0.5 * (Qf + Qf.T)
    K = w2 @ np.linalg.inv(w1)
    return TerminalResult(Qf=Qf, K=K, a=a, volume=ellipsoid_volume(Qf, a), min_lmi_eigenvalue=lmi_min,
                          spectral_radius_max=spectral_radius_max(vertices, K), status=str(sdp.problem.status))


def accepted(res: TerminalResult) -> bool:
    return res.min_lmi_eigenvalue >= -LMI_TOL and res.spectral_radius_max < STABLE_RADIUS


def warm_feasible(ws: WarmStart, vertices, Q_tilde, R, M: Polytope, a: float = 1.0) -> TerminalResult:
    """Algorithm 4's (Qf, K) made a feasible point of Algorithm 3 without optimising:
    W1 = c Qf^-1, W2 = K W1 with the largest c (bisection) whose LMIs all pass the
    eigenvalue check. Its volume is what the warm start alone certifies."""
    Qs, Rs = sl.sqrtm(Q_tilde).real, sl.sqrtm(R).real
    C, D = M.rows()
    W0 = np.linalg.inv(ws.Qf)

    def ok(c: float) -> bool:
        w1 = c * W0
        return min_relative_eigenvalue(_lmis(w1, ws.K @ w1, vertices, Qs, Rs, C, D, a)) >= 0.0

    lo, hi = 0.0, 1.0
    while ok(hi) and hi < 1e6:
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    if lo == 0.0:
        n, m = Q_tilde.shape[0], R.shape[0]
        return TerminalResult(np.full((n, n), np.nan), np.full((m, n), np.nan), a, 0.0, -math.inf,
                              spectral_radius_max(vertices, ws.K), "warm start not a feasible point at any level")
    Qf = ws.Qf / lo
    return TerminalResult(Qf=Qf, K=ws.K, a=a, volume=ellipsoid_volume(Qf, a), min_lmi_eigenvalue=0.0,
                          spectral_radius_max=spectral_radius_max(vertices, ws.K), status="feasible")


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
    return TerminalDesign(M=M, scale=s, vertices=vertices, warm=ws, cold=warm_feasible(ws, vertices, Q_tilde, R, M, a),
                          optimised=terminal_lmi(vertices, Q_tilde, R, M, a), tries=tries)
