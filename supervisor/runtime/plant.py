"""The true plants: every vehicle's state under the TRUE dynamics, zero-order-hold controls between
instants, noisy measurements, and what the summary counts of them (separation, collisions, violations)."""

from __future__ import annotations

import math

import numpy as np

from agents.models.base import safe_input
from supervisor.runtime.config import PlantSpec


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

    def safe(self, i: int) -> np.ndarray:  # a vehicle without its controller: thrust off (D12)
        return safe_input(self.spec[i].u_lower, self.spec[i].u_upper)

    def apply(self, i: int, u) -> None:
        """Agent i's control, held until its next one, clipped to its input box."""
        self.u[i] = np.clip(np.asarray(u), self.spec[i].u_lower, self.spec[i].u_upper)

    def measure(self, i: int) -> np.ndarray:
        return self.x[i] + self.noise_rng[i].normal(0.0, 1.0, self.x[i].size) * self.spec[i].noise

    def step(self) -> None:
        for i in self.ids:
            self.x[i] = self.spec[i].plant.step(self.x[i], self.u[i])

    def check(self) -> None:
        """True distances against R_min and the constrained states against their boxes."""
        pos = [self.spec[i].plant.planar(self.x[i]) for i in self.ids]
        for a in range(len(pos)):
            for b in range(a + 1, len(pos)):
                d = float(np.linalg.norm(pos[a] - pos[b]))
                self.min_sep = min(self.min_sep, d)
                self.collisions += d < self.r_min
        for i in self.ids:
            ps, rows = self.spec[i], list(self.spec[i].constrained)
            xi = self.x[i][rows]
            if np.any(xi < ps.x_lower[rows] - 1e-6) or np.any(xi > ps.x_upper[rows] + 1e-6):
                self.violations += 1
