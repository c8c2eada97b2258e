"""The admissible set M of the terminal design and the PLDI that covers the model inside it.

M is the polytope {(x, u) : c_v x + d_v u <= 1} [4.13], here a box around the
origin; the nominal model inside M is covered by the convex hull of its
Jacobians at the vertices of that box [4.23]-[4.24].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.design.lipschitz import box_vertices
from agents.models.base import VehicleModel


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
