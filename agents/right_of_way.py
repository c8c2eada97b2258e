"""A deterministic way out of symmetric conflicts: keep right.

The potential [5.26] only repels: two vehicles head-on, or N converging on
one point, see mirror images of one problem, and each slows down short of
the others instead of swerving (they stop, or the goal's pull wins and they
cross). The rule breaks the symmetry the same way for everyone, as the
rules of the road do: while a neighbour's plan comes within ``reach`` of the
agent's own last plan, the agent's goal trajectory moves ``offset`` to the
right of the goal's heading. Head-on pairs then pass each other on the left;
N-way crossings turn into a roundabout. The OCP, the potential and its
bounds (the small-gain constants [5.93]) are untouched: only the goal the
agent tracks moves, by at most ``offset``; decisions D31 records the
measurement against the plain potential.
"""

from __future__ import annotations

import numpy as np


def in_conflict(own_plan: np.ndarray | None, neighbours: np.ndarray, active: np.ndarray,
                position: tuple[int, ...], reach: float) -> bool:
    """Whether any active neighbour's plan comes within ``reach`` of ``own_plan`` at the same step."""
    if own_plan is None or not len(neighbours):
        return False
    cols = list(position)
    d = np.linalg.norm(neighbours[:, :, cols] - own_plan[None, :, cols], axis=2)  # (M, Np+1)
    return bool(np.any(active > 0) and np.min(d[active > 0]) < reach)


def keep_right(goal: np.ndarray, offset: float) -> np.ndarray:
    """The goal trajectory (fleet coordinates x, y, theta, ...) moved ``offset`` to the right of its
    heading at every step."""
    g = np.array(goal, dtype=float)
    th = g[:, 2]
    g[:, 0] += offset * np.sin(th)
    g[:, 1] -= offset * np.cos(th)
    return g
