"""One directed link's fate model: a sampled delay, the threshold Delta_bar, random loss.

A packet whose sampled delay exceeds Delta_bar counts as lost [5.23]; delays are
independent per direction (Delta_ij != Delta_ji) and per packet.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class Fate(StrEnum):
    delivered = "delivered"
    lost_threshold = "lost_threshold"
    lost_random = "lost_random"


@dataclass(frozen=True)
class LinkModel:
    dist: str
    low: float
    high: float
    threshold: float
    loss: float = 0.0

    def __post_init__(self):
        if self.dist not in ("uniform", "normal", "pareto", "constant"):
            raise ValueError(f"delay.dist: {self.dist!r} not in uniform, normal, pareto, constant")
        if self.dist == "uniform" and self.high < self.low:
            raise ValueError(f"delay: high ({self.high}) below low ({self.low})")
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss: must be in [0, 1], got {self.loss}")

    def sample(self, rng: np.random.Generator) -> tuple[Fate, float]:
        """(fate, delay in seconds) of one packet."""
        if self.dist == "uniform":
            d = rng.uniform(self.low, self.high)
        elif self.dist == "normal":  # mean low, standard deviation high, never negative
            d = max(0.0, rng.normal(self.low, self.high))
        elif self.dist == "pareto":  # scale low, shape high
            d = self.low * (1.0 + rng.pareto(self.high))
        else:
            d = self.low
        if self.loss and rng.random() < self.loss:
            return Fate.lost_random, d
        if d > self.threshold:
            return Fate.lost_threshold, d
        return Fate.delivered, d
