"""One directed link's fate model: a sampled delay, the threshold Delta_bar, losses.

A packet whose sampled delay exceeds Delta_bar counts as lost [5.23]; delays are
independent per direction (Delta_ij != Delta_ji) and per packet. Losses:
independent random loss, Gilbert-Elliott bursts (a two-state Markov chain per
link, stepped once per packet), and link-down intervals and partitions by time.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class Fate(StrEnum):
    delivered = "delivered"
    lost_threshold = "lost_threshold"
    lost_random = "lost_random"
    lost_link = "lost_link"


@dataclass(frozen=True)
class Burst:
    """Gilbert-Elliott: P(good -> bad), P(bad -> good) per packet, loss probability in each state."""

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0


@dataclass(frozen=True)
class LinkModel:
    dist: str
    low: float
    high: float
    threshold: float
    loss: float = 0.0
    burst: Burst | None = None
    down: tuple[tuple[float, float], ...] = ()  # [start, end) intervals, s, when the link carries nothing

    def __post_init__(self):
        if self.dist not in ("uniform", "normal", "pareto", "constant"):
            raise ValueError(f"delay.dist: {self.dist!r} not in uniform, normal, pareto, constant")
        if self.dist == "uniform" and self.high < self.low:
            raise ValueError(f"delay: high ({self.high}) below low ({self.low})")
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss: must be in [0, 1], got {self.loss}")

    def sample(self, rng: np.random.Generator, t: float = 0.0, state: dict | None = None) -> tuple[Fate, float]:
        """(fate, delay in seconds) of one packet sent at t; ``state`` keeps this link's burst state."""
        if self.dist == "uniform":
            d = rng.uniform(self.low, self.high)
        elif self.dist == "normal":  # mean low, standard deviation high, never negative
            d = max(0.0, rng.normal(self.low, self.high))
        elif self.dist == "pareto":  # scale low, shape high
            d = self.low * (1.0 + rng.pareto(self.high))
        else:
            d = self.low
        if any(a <= t < b for a, b in self.down):
            return Fate.lost_link, d
        if self.burst is not None:
            st = state if state is not None else {}
            bad = st.get("bad", False)
            bad = (rng.random() >= self.burst.p_bg) if bad else (rng.random() < self.burst.p_gb)
            st["bad"] = bad
            if rng.random() < (self.burst.loss_bad if bad else self.burst.loss_good):
                return Fate.lost_random, d
        if self.loss and rng.random() < self.loss:
            return Fate.lost_random, d
        if d > self.threshold:
            return Fate.lost_threshold, d
        return Fate.delivered, d
