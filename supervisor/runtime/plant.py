"""The true plants: every vehicle's state under the TRUE dynamics, zero-order-hold controls between
instants, noisy measurements, and what the summary counts of them (separation, collisions, violations).

The plants of one dynamics (same model, same true parameters) step together: one call of their
CasADi step mapped over the group, which evaluates the same operations per vehicle as a call
each, so the trajectories are bit for bit those of one call per vehicle, for a fifth of the cost
at five vehicles (the call's overhead, not the arithmetic, dominates).
"""

from __future__ import annotations

import math

import numpy as np

from agents.models.base import safe_input
from supervisor.runtime.config import PlantSpec


def _groups(specs: tuple[PlantSpec, ...]) -> list[tuple[object, list[int]]]:
    """(the step mapped over the group, ids) per set of plants with the same step function."""
    by_f: dict[str, list[PlantSpec]] = {}
    for p in specs:
        by_f.setdefault(p.plant.f.serialize(), []).append(p)
    return [(ps[0].plant.f.map(len(ps)), [p.id for p in ps]) for ps in by_f.values()]


class Plants:
    def __init__(self, specs: tuple[PlantSpec, ...], seed: int, r_min: float):
        self.spec = {p.id: p for p in specs}
        self.ids = [p.id for p in specs]
        self.r_min = r_min
        # One stream per agent: a shared one would hand out noise by the order the agents answer in.
        self.noise_rng = {p.id: np.random.default_rng([seed, 2, p.id]) for p in specs}
        self.x = {p.id: np.asarray(p.x0, dtype=float) for p in specs}
        self.u = {i: self.safe(i) for i in self.ids}
        self.min_sep, self.collisions, self.violations = math.inf, 0, 0
        self._groups = _groups(specs)
        self._pairs = np.triu_indices(len(specs), 1)
        boxed = [p for p in specs if p.constrained]  # the constrained rows of every state, end to end
        self._boxed = [(p.id, list(p.constrained)) for p in boxed]
        self._lower = np.concatenate([p.x_lower[list(p.constrained)] - 1e-6 for p in boxed] or [[]])
        self._upper = np.concatenate([p.x_upper[list(p.constrained)] + 1e-6 for p in boxed] or [[]])
        self._first_rows = np.cumsum([0] + [len(p.constrained) for p in boxed])[:-1]

    def safe(self, i: int) -> np.ndarray:  # a vehicle without its controller: thrust off (D12)
        return safe_input(self.spec[i].u_lower, self.spec[i].u_upper)

    def apply(self, i: int, u) -> None:
        """Agent i's control, held until its next one, clipped to its input box."""
        self.u[i] = np.clip(np.asarray(u), self.spec[i].u_lower, self.spec[i].u_upper)

    def measure(self, i: int) -> np.ndarray:
        return self.x[i] + self.noise_rng[i].normal(0.0, 1.0, self.x[i].size) * self.spec[i].noise

    def step(self) -> None:
        for f, ids in self._groups:
            xs = np.asarray(f(np.column_stack([self.x[i] for i in ids]), np.column_stack([self.u[i] for i in ids])))
            for i, x in zip(ids, np.ascontiguousarray(xs.T), strict=True):
                self.x[i] = x

    def check(self) -> None:
        """True distances against R_min and the constrained states against their boxes."""
        pos = np.array([self.spec[i].plant.planar(self.x[i]) for i in self.ids])
        a, b = self._pairs
        if len(a):
            d = np.sqrt(np.sum((pos[a] - pos[b]) ** 2, axis=1))
            self.min_sep = min(self.min_sep, float(d.min()))
            self.collisions += int(np.count_nonzero(d < self.r_min))
        if self._boxed:
            xc = np.concatenate([self.x[i][rows] for i, rows in self._boxed])
            out = (xc < self._lower) | (xc > self._upper)
            self.violations += int(np.count_nonzero(np.logical_or.reduceat(out, self._first_rows)))
