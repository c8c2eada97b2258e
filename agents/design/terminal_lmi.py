"""Algorithm 3: the terminal set's LMIs [4.27]-[4.31], solved and re-checked.

Maximise log det W1 under the vertex LMIs; then Qf = W1^-1 and K = W2 W1^-1
[4.33]. Every solution is accepted only after its LMIs are re-checked by
eigenvalues and K is checked to stabilise every vertex system. The SDP is
convex and solved to its global optimum by an interior-point method
(Clarabel), so a warm start cannot improve it: Algorithm 4's (Qf, K) is
instead scaled to a feasible point of the same LMIs, the region it
certifies on its own (decisions D13).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.linalg as sl

from agents.design.admissible_set import Polytope

# Eigenvalue tolerance of the LMI re-check, relative to the matrix's largest
# entry: conic solvers stop at ~1e-8 relative gaps, so a true solution passes
# and an "optimal_inaccurate" point of an infeasible problem does not.
LMI_TOL = 1e-6
# Spectral radius that counts as stabilising: strictly inside the unit circle.
STABLE_RADIUS = 1.0 - 1e-9


def ellipsoid_volume(Qf: np.ndarray, a: float) -> float:
    """The volume of {x : x' Qf x <= a}."""
    n = Qf.shape[0]
    unit = math.pi ** (n / 2) / math.gamma(n / 2 + 1)
    return float(unit * a ** (n / 2) / math.sqrt(np.linalg.det(Qf)))


def spectral_radius_max(vertices, K: np.ndarray) -> float:
    return float(max(np.max(np.abs(np.linalg.eigvals(A + B @ K))) for A, B in vertices))


@dataclass(frozen=True)
class TerminalResult:
    Qf: np.ndarray
    K: np.ndarray
    a: float
    volume: float
    min_lmi_eigenvalue: float  # relative to each LMI's scale; >= -LMI_TOL when accepted
    spectral_radius_max: float
    status: str


def _failed(n: int, m: int, a: float, status: str, rho: float = math.inf) -> TerminalResult:
    return TerminalResult(np.full((n, n), np.nan), np.full((m, n), np.nan), a, 0.0, -math.inf, rho, status)


def lmi_blocks(W1, W2, vertices, Qs, Rs, C, D, a: float) -> list:
    """The matrices of [4.27]-[4.31], one per vertex and one per row of M: cvxpy expressions
    for cvxpy inputs (the SDP), numbers for numpy inputs (the re-check)."""
    n, m = Qs.shape[0], Rs.shape[0]
    bmat = cp.bmat if isinstance(W1, cp.Expression) else np.block
    zn, znm = np.zeros((n, n)), np.zeros((n, m))
    out = []
    for A, B in vertices:
        AW = A @ W1 + B @ W2
        out.append(bmat([[W1, AW.T, W1 @ Qs, W2.T @ Rs],
                         [AW, W1, zn, znm],
                         [Qs @ W1, zn, np.eye(n), znm],
                         [Rs @ W2, znm.T, znm.T, np.eye(m)]]))
    for v in range(C.shape[0]):
        row = C[v : v + 1, :] @ W1 + D[v : v + 1, :] @ W2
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
        blocks = lmi_blocks(self.W1, self.W2, list(zip(self.A, self.B, strict=True)), self.Qs, self.Rs,
                            self.C, self.D, a)
        cons = [self.W1 >> 0] + [0.5 * (L + L.T) >> 0 for L in blocks]
        self.problem = cp.Problem(cp.Maximize(cp.log_det(self.W1)), cons)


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
    try:
        with warnings.catch_warnings():  # "may be inaccurate": the eigenvalue re-check below decides
            warnings.simplefilter("ignore", UserWarning)
            sdp.problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        return _failed(n, m, a, f"solver error: {exc}")
    if sdp.W1.value is None or sdp.problem.status not in ("optimal", "optimal_inaccurate"):
        return _failed(n, m, a, str(sdp.problem.status))
    if np.linalg.eigvalsh(sdp.W1.value).min() <= 0:  # an inaccurate point of an infeasible problem
        return _failed(n, m, a, f"{sdp.problem.status}: W1 not positive definite")
    # Back to physical coordinates: W1 = Tx W1~ Tx, W2 = Tu W2~ Tx.
    w1 = Tx @ sdp.W1.value @ Tx
    w2 = Tu @ sdp.W2.value @ Tx
    scaled = lmi_blocks(sdp.W1.value, sdp.W2.value, [(p.value, q.value) for p, q in zip(sdp.A, sdp.B, strict=True)],
                        sdp.Qs.value, sdp.Rs.value, sdp.C.value, sdp.D.value, a)
    lmi_min = min(min_relative_eigenvalue(scaled), float(np.linalg.eigvalsh(sdp.W1.value).min()))
    Qf = np.linalg.inv(w1)
    Qf = 0.5 * (Qf + Qf.T)
    K = w2 @ np.linalg.inv(w1)
    return TerminalResult(Qf=Qf, K=K, a=a, volume=ellipsoid_volume(Qf, a), min_lmi_eigenvalue=lmi_min,
                          spectral_radius_max=spectral_radius_max(vertices, K), status=str(sdp.problem.status))


def accepted(res: TerminalResult) -> bool:
    return res.min_lmi_eigenvalue >= -LMI_TOL and res.spectral_radius_max < STABLE_RADIUS


def warm_feasible(Qf0: np.ndarray, K: np.ndarray, vertices, Q_tilde, R, M: Polytope, a: float = 1.0) -> TerminalResult:
    """Algorithm 4's (Qf0, K) made a feasible point of Algorithm 3 without optimising:
    W1 = c Qf0^-1, W2 = K W1 with the largest c (bisection) whose LMIs all pass the
    eigenvalue check. Its volume is what the warm start alone certifies."""
    Qs, Rs = sl.sqrtm(Q_tilde).real, sl.sqrtm(R).real
    C, D = M.rows()
    W0 = np.linalg.inv(Qf0)

    def ok(c: float) -> bool:
        w1 = c * W0
        return min_relative_eigenvalue(lmi_blocks(w1, K @ w1, vertices, Qs, Rs, C, D, a)) >= 0.0

    lo, hi = 0.0, 1.0
    while ok(hi) and hi < 1e6:
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    if lo == 0.0:
        return _failed(Q_tilde.shape[0], R.shape[0], a, "warm start not a feasible point at any level",
                       spectral_radius_max(vertices, K))
    Qf = Qf0 / lo
    return TerminalResult(Qf=Qf, K=K, a=a, volume=ellipsoid_volume(Qf, a), min_lmi_eigenvalue=0.0,
                          spectral_radius_max=spectral_radius_max(vertices, K), status="feasible")
