"""The true plants: every vehicle's state under the TRUE dynamics, zero-order-hold controls between
instants, noisy measurements, and what the summary counts of them (separation, collisions, violations).

The plants of one dynamics (same model, same true parameters) step together: one call of their
CasADi step mapped over the group, which evaluates the same operations per vehicle as a call
each, so the trajectories are bit for bit those of one call per vehicle; at five vehicles the
step costs a fifth as much (a call's overhead, not the arithmetic, dominated).
"""

from __future__ import annotations

import math

import numpy as np

from agents.buffered import Buffered
from agents.models.base import safe_input
from supervisor.runtime.config import PlantSpec


class _Group:
    """Plants of one step function, stepped by one call of it mapped over them, evaluated into
    preallocated arrays (CasADi's buffer API: no conversion of numpy arrays per call, which cost
    more than the integration)."""

    def __init__(self, f, ids: list[int]):
        self.ids, self.n = ids, f.size1_in(0)
        self._f = Buffered(f.map(len(ids)))

    def step(self, x: dict[int, np.ndarray], u: dict[int, np.ndarray]) -> None:
        (xs, us), (out,) = self._f.args, self._f.res
        np.concatenate([x[i] for i in self.ids], out=xs)  # column-major: one column per vehicle
        np.concatenate([u[i] for i in self.ids], out=us)
        self._f.run()
        for i, row in zip(self.ids, out.reshape(len(self.ids), self.n).copy(), strict=True):
            x[i] = row


def _groups(specs: tuple[PlantSpec, ...]) -> list[_Group]:
    """The plants grouped by step function (the same model with the same true parameters)."""
    by_f: dict[str, list[PlantSpec]] = {}
    for p in specs:
        by_f.setdefault(p.plant.f.serialize(), []).append(p)
    return [_Group(ps[0].plant.f, [p.id for p in ps]) for ps in by_f.values()]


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
        self._position = [(p.id, list(p.plant.position)) for p in specs]  # the planar position's rows of x
        boxed = [p for p in specs if p.constrained]  # the constrained rows of every state, end to end
        self._boxed = [(p.id, list(p.constrained)) for p in boxed]
        self._lower = np.concatenate([p.x_lower[list(p.constrained)] - 1e-6 for p in boxed] or [[]])
        self._upper = np.concatenate([p.x_upper[list(p.constrained)] + 1e-6 for p in boxed] or [[]])
        self._first_rows = np.cumsum([0] + [len(p.constrained) for p in boxed])[:-1]

    def safe(self, i: int) -> np.ndarray:  # a vehicle without its controller: thrust off (D12)
        return safe_input(self.spec[i].u_lower, self.spec[i].u_upper)

    def apply(self, i: int, u) -> None:
        """Agent i's control, held until its next one, clipped to its input box (np.clip's values, without
        its dispatch, which cost more than the rest of a control's handling)."""
        spec = self.spec[i]
        self.u[i] = np.minimum(np.maximum(np.asarray(u, dtype=float), spec.u_lower), spec.u_upper)

    def measure(self, i: int) -> np.ndarray:
        return self.x[i] + self.noise_rng[i].normal(0.0, 1.0, self.x[i].size) * self.spec[i].noise

    def step(self) -> None:
        for group in self._groups:
            group.step(self.x, self.u)

    def check(self) -> None:
        """True distances against R_min and the constrained states against their boxes."""
        pos = np.array([self.x[i][cols] for i, cols in self._position])
        a, b = self._pairs
        if len(a):
            d = np.sqrt(((pos[a] - pos[b]) ** 2).sum(axis=1))  # the method: np.sum's dispatch cost as much
            self.min_sep = min(self.min_sep, float(d.min()))
            self.collisions += int(np.count_nonzero(d < self.r_min))
        if self._boxed:
            xc = np.concatenate([self.x[i][rows] for i, rows in self._boxed])
            out = (xc < self._lower) | (xc > self._upper)
            self.violations += int(np.count_nonzero(np.logical_or.reduceat(out, self._first_rows)))
