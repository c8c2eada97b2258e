"""A deterministic way out of symmetric and crossing conflicts: keep right, as far as it takes.

The potential [5.26] only repels: two vehicles head-on, or N converging on
one point, see mirror images of one problem, and each slows down short of
the others instead of swerving. And no plan can swerve late: beyond the
control horizon the terminal law [3.14] drives the plan back onto the goal,
so where the goal trajectory runs into a neighbour's plan the OCP's only
escapes from the conflict at the horizon's end are a violated turn-rate bound
or a dash (decisions D51 measured both). The rule therefore moves the goal
itself, the same way for everyone, as the rules of the road do: the goal
trajectory moves to the right of its heading by the least multiple of a
quarter ``unit`` that keeps it ``clearance`` away from every active
neighbour's plan at every step: up to RANGE units when one neighbour's plan
comes within ``clearance`` of the goal, CROWD_RANGE units when two or more
do (main's roundabout, whose spacing the separation penalty keeps: larger
offsets in a crowd sent eight swapping AUVs dashing through the centre and
circling their goals, decisions D51), CROWD_RANGE units where none clears.
Head-on pairs then pass left to left, a crossing vehicle passes behind one
coming from its right, N-way crossings turn into a roundabout. The offset
relaxes back at RELAX (m/s) once a smaller one clears, so the goal does not
jump back and forth, and at RELAX_FAST once every neighbour plan that comes
within ``margin`` of the own plan moves away from it (their closest approach
is now). Relaxing fast everywhere brought vehicles
back into the crowd sooner and into each other (decisions D91); relaxing at
RELAX everywhere held offsets of 10-15 m for 20-30 s after the crossing had
cleared (D93). The OCP, the potential and its bounds (the small-gain
constants [5.93]) are untouched: only the goal the agent tracks moves, by
at most RANGE units.
"""

from __future__ import annotations

import numpy as np

RANGE = 3.0  # the largest offset, in units, against one neighbour
CROWD_RANGE = 1.0  # against two or more (a roundabout; 3 made the swap of eight dash and circle, D51)
RELAX = 0.5  # m/s: how fast the offset shrinks once a smaller one clears
RELAX_FAST = 2.0  # m/s: once every neighbour near the own plan moves away from it (D93)


def keep_right(goal: np.ndarray, offset: float) -> np.ndarray:
    """The goal trajectory (fleet coordinates x, y, theta, ...) moved ``offset`` to the right of its
    heading at every step."""
    g = np.array(goal, dtype=float)
    th = g[:, 2]
    g[:, 0] += offset * np.sin(th)
    g[:, 1] -= offset * np.cos(th)
    return g


def clearing_offset(goal: np.ndarray, neighbours: np.ndarray, active: np.ndarray, position: tuple[int, ...],
                    clearance: float, unit: float) -> float:
    """The least offset to the right, in quarters of ``unit``, at which the goal trajectory stays
    ``clearance`` from every active neighbour plan at the same step: up to RANGE units against one
    plan near the goal, CROWD_RANGE against more; CROWD_RANGE units when none clears."""
    live = neighbours[active > 0][:, :, list(position)]
    if not len(live):
        return 0.0
    near = np.min(np.linalg.norm(live - goal[None, :, list(position)], axis=2), axis=1) < clearance
    reach = RANGE if np.sum(near) <= 1 else CROWD_RANGE
    for off in unit * np.arange(0.0, reach + 1e-9, 0.25):
        g = keep_right(goal, off)[:, list(position)]
        if np.min(np.linalg.norm(live - g[None], axis=2)) >= clearance:
            return float(off)
    return float(CROWD_RANGE * unit)


def all_apart(own: np.ndarray, neighbours: np.ndarray, active: np.ndarray, position: tuple[int, ...],
              margin: float) -> bool:
    """Whether every active neighbour plan that comes within ``margin`` of the own plan ``own`` (at
    the same steps) is at its closest to it now: moving apart."""
    live = neighbours[active > 0][:, :, list(position)]
    if not len(live):
        return True
    to_own = np.linalg.norm(live - own[None, :, list(position)], axis=2)
    return bool(np.all((np.min(to_own, axis=1) >= margin) | (np.argmin(to_own, axis=1) == 0)))


class RightOfWay:
    """The goal offset of one agent from step to step: at once as large as the conflict needs, back
    to a smaller one at RELAX, at RELAX_FAST where every neighbour near moves away."""

    def __init__(self, unit: float, clearance: float, position: tuple[int, ...], margin: float):
        self.unit, self.clearance, self.position, self.margin = unit, clearance, position, margin
        self.offset = 0.0

    def __call__(self, goal: np.ndarray, neighbours: np.ndarray, active: np.ndarray, dt: float,
                 own: np.ndarray, cap: float = np.inf) -> np.ndarray:
        """The goal moved by the offset, which never exceeds ``cap`` (the way left to a goal that
        holds: a vehicle that has arrived stays, the others go round it; decisions D65). ``own``: the
        agent's last plan at the goal's steps."""
        need = clearing_offset(goal, neighbours, active, self.position, self.clearance, self.unit)
        fast = max(self.offset - RELAX_FAST * dt, 0.0)
        if self.offset > 0 and need <= fast and all_apart(own, neighbours, active, self.position, self.margin):
            self.offset = min(fast, cap)
        else:
            self.offset = min(max(need, self.offset - RELAX * dt), cap)
        return keep_right(goal, self.offset) if self.offset > 0 else goal


def way_clear(position: np.ndarray, point: np.ndarray, nearby: np.ndarray | None, reach: float) -> bool:
    """No neighbour (rows of ``nearby``: positions) within ``reach`` of ``position`` on the side of
    ``point``."""
    if nearby is None or not len(nearby):
        return True
    rel = nearby - position
    return not np.any((rel @ (point - position) > 0) & (np.linalg.norm(rel, axis=1) < reach))
