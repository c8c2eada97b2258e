"""Prediction-error bounds and tightened constraints (Algorithms 2 and 8).

The bounds are computed by their recursions, which equal the closed forms of
Lemma 3.2.1 [3.19]-[3.20] and Lemma 5.3.1 [5.30]-[5.33] term by term and
never divide by zero when L = 1 or L_fx = L_gw:

    rho_w,0 = xi_w,  rho_w,l+1 = L_gw rho_w,l + e_w
    rho_x,0 = xi_x,  rho_x,l+1 = L_fx rho_x,l + L_fw rho_w,l + e_x
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def geometric(L: float, n: int) -> float:
    """sum_{k<n} L^k = (L^n - 1)/(L - 1), without dividing by zero at L = 1."""
    return float(sum(L**k for k in range(n)))


def rho_single(Np: int, L_fx: float, L_fw: float, L_gw: float,
               xi_x: float, xi_w: float, e_x: float, e_w: float) -> tuple[np.ndarray, np.ndarray]:
    """rho_x,l and rho_w,l for l = 0..Np (Lemma 3.2.1, [3.19]-[3.20])."""
    rx, rw = np.empty(Np + 1), np.empty(Np + 1)
    rx[0], rw[0] = xi_x, xi_w
    for k in range(Np):
        rw[k + 1] = L_gw * rw[k] + e_w
        rx[k + 1] = L_fx * rx[k] + L_fw * rw[k] + e_x
    return rx, rw


def own_error(Np: int, L_fx: float, xi_x: float, e_x: float) -> np.ndarray:
    """L_fx^l xi_x + e_x (L_fx^l - 1)/(L_fx - 1): [5.30] and the first branch of [5.32]."""
    return np.array([L_fx**k * xi_x + e_x * geometric(L_fx, k) for k in range(Np + 1)])


@dataclass(frozen=True)
class NeighbourBound:
    """What agent i knows of neighbour j: its L_fx, xi_x, e_x, and the delay Delta_ij in samples."""

    L_fx: float
    xi_x: float
    e_x: float
    delay_steps: int


def rho_multi(Np: int, L_fx: float, xi_x: float, e_x: float, neighbours: list[NeighbourBound],
              L_gw: float, e_w: float, xi_N: float) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Lemma 5.3.1: rho_x,l [5.30], rho_w,l = sum_j r_l^ij [5.31]-[5.33], and each r^ij.

    For l < Np - Delta_ij the neighbour's own prediction error plus the
    compression error xi_N; from Np - Delta_ij on, the tail re-predicted with
    g~ grows from rho_bar with L_gw and e_w [5.22].
    """
    rx = own_error(Np, L_fx, xi_x, e_x)
    per = []
    for nb in neighbours:
        if not 0 <= nb.delay_steps <= Np:
            raise ValueError(f"delay_steps: must be in [0, Np={Np}], got {nb.delay_steps}")
        split = Np - nb.delay_steps
        first = own_error(Np, nb.L_fx, nb.xi_x, nb.e_x) + xi_N
        rho_bar = first[split]
        r = first.copy()
        for k in range(split, Np + 1):
            m = k - split
            r[k] = L_gw**m * rho_bar + e_w * geometric(L_gw, m)
        per.append(r)
    rw = np.sum(per, axis=0) if per else np.zeros(Np + 1)
    return rx, rw, per


def tighten_box(lower: np.ndarray, upper: np.ndarray, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X~_l = X ~ B(rho_l) [3.29], [5.42]: every bound of the box moves in by rho_l.

    Returns (lower, upper), each (len(rho), n). Raises if a set becomes empty.
    """
    lo = np.asarray(lower, dtype=float)[None, :] + np.asarray(rho)[:, None]
    hi = np.asarray(upper, dtype=float)[None, :] - np.asarray(rho)[:, None]
    bad = np.argwhere(lo > hi)
    if bad.size:
        k, i = bad[0]
        raise ValueError(f"tightening: X~_{k} is empty in state {i} (rho = {rho[k]:.3g} exceeds half its width)")
    return lo, hi
