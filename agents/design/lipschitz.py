"""Lipschitz constants of a nominal map on its constraint boxes (Assumption 3.2.2).

The Jacobians are analytic (CasADi); their size is maximised over the box by
evaluating every vertex plus uniform random samples, so the result is a
lower estimate of the true supremum that is exact whenever the maximum sits
at a vertex (as for the bilinear oscillator [3.62]). ``measure`` is the
spectral norm (a true Lipschitz constant in the Euclidean norm) or the
spectral radius, which METHOD.md 13 prescribes for the oscillator's L_fx.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from agents.models.base import VehicleModel

SAMPLES = 2000  # random points besides the vertices; the vertex set is exact for bilinear maps


class Measure(StrEnum):
    norm = "norm"
    spectral_radius = "spectral_radius"


@dataclass(frozen=True)
class Lipschitz:
    L_fx: float
    L_fu: float
    points: int
    measure: Measure


def box_vertices(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    return np.array(list(itertools.product(*zip(lower, upper, strict=True))), dtype=float)


def _size(a: np.ndarray, measure: Measure) -> float:
    """The largest size of a stack of square matrices (points, n, n)."""
    if measure is Measure.norm:
        return float(np.linalg.norm(a, 2, axis=(1, 2)).max())
    return float(np.abs(np.linalg.eigvals(a)).max())


def lipschitz_constants(model: VehicleModel, x_lower, x_upper, u_lower, u_upper,
                        measure: Measure = Measure.norm, samples: int = SAMPLES, seed: int = 0) -> Lipschitz:
    """L_fx = max |df/dx|, L_fu = max |df/du| over X x U (vertices and samples)."""
    lo = np.concatenate([x_lower, u_lower])
    hi = np.concatenate([x_upper, u_upper])
    pts = np.vstack([box_vertices(lo, hi), np.random.default_rng(seed).uniform(lo, hi, (samples, lo.size))])
    # Every point in one call of the mapped Jacobian: (n, N n) and (n, N m), a block per point.
    A, B = (np.asarray(v) for v in model.jacobians().map(len(pts))(pts[:, : model.n].T, pts[:, model.n :].T))
    A = A.reshape(model.n, len(pts), model.n).transpose(1, 0, 2)
    B = B.reshape(model.n, len(pts), model.m).transpose(1, 0, 2)
    return Lipschitz(L_fx=_size(A, Measure(measure)), L_fu=float(np.linalg.norm(B, 2, axis=(1, 2)).max()),
                     points=len(pts), measure=Measure(measure))
