"""Leader reference: a point moving along the way-point polyline at a cruise speed.

The AUV's thrust is forward only and its terminal speed is 12/mu1 = 80, so a
bare way-point goal makes it dash past; the reference instead moves at the
cruise speed (METHOD.md 13) and the fleet follows it. Its fleet coordinates
are (x, y, theta, v cos theta, v sin theta, 0), theta the segment heading.
"""

from __future__ import annotations

import numpy as np


class WaypointPath:
    def __init__(self, waypoints, speed: float, t0: float = 0.0):
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) < 2:
            raise ValueError(f"waypoints: expected at least two (x, y) rows, got shape {wp.shape}")
        seg = np.diff(wp, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        if np.any(lengths <= 0):
            raise ValueError("waypoints: consecutive way-points must differ")
        if not speed > 0:
            raise ValueError(f"speed: must be positive, got {speed}")
        self.waypoints = wp
        self.speed = float(speed)
        self.t0 = float(t0)
        self._cum = np.concatenate([[0.0], np.cumsum(lengths)])
        self._heading = np.arctan2(seg[:, 1], seg[:, 0])
        self.duration = self._cum[-1] / self.speed

    def segment(self, t) -> np.ndarray:
        s = np.clip(self.speed * (np.asarray(t, dtype=float) - self.t0), 0.0, self._cum[-1])
        return np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._heading) - 1)

    def __call__(self, t) -> np.ndarray:
        """Fleet coordinates at times ``t``, shape (len(t), 6); the end point is held at rest."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = np.clip(self.speed * (t - self.t0), 0.0, self._cum[-1])
        k = self.segment(t)
        th = self._heading[k]
        along = s - self._cum[k]
        pos = self.waypoints[k] + along[:, None] * np.column_stack([np.cos(th), np.sin(th)])
        moving = (self.speed * (t - self.t0) < self._cum[-1]).astype(float)
        v = self.speed * moving
        return np.column_stack([pos, th, v * np.cos(th), v * np.sin(th), np.zeros_like(t)])


def unwrap_heading(goal: np.ndarray, theta_now: float, column: int = 2) -> np.ndarray:
    """Shift goal headings by multiples of 2 pi to lie nearest ``theta_now``, continuous in time."""
    g = np.array(goal, dtype=float)
    th = np.unwrap(g[:, column])
    th += 2 * np.pi * np.round((theta_now - th[0]) / (2 * np.pi))
    g[:, column] = th
    return g
