"""Reconstruct a neighbour's plan on the receiver's own grid, recovering its tail [5.21]-[5.22].

A plan received at t was compressed at t - Delta; the receiver evaluates it
at its own instants t + l T^i, l = 0..Np^i. Instants past the end of the
sender's horizon are re-predicted with the nominal information model g~
from the last recovered sample [5.22]: in fleet coordinates (x, y, theta,
xdot, ydot, thetadot), constant velocity and turn rate.
"""

from __future__ import annotations

import numpy as np

from bus.codecs import Trajectory


def constant_velocity_tail(last: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """g~ of a fleet vehicle: positions and heading advance with the last rates."""
    last = np.asarray(last, dtype=float)
    out = np.repeat(last[None, :], len(dt), axis=0)
    if last.size >= 6:
        out[:, 0] += last[3] * dt
        out[:, 1] += last[4] * dt
        out[:, 2] += last[5] * dt
    return out


def resample(traj: Trajectory, times: np.ndarray, tail=constant_velocity_tail) -> tuple[np.ndarray, int]:
    """Values at ``times`` (rows) and how many of them were recovered by ``tail``."""
    times = np.asarray(times, dtype=float)
    inside = times <= traj.t_end + 1e-9
    out = np.empty((times.size, traj.n))
    if inside.any():
        out[inside] = traj(times[inside])
    n_tail = int((~inside).sum())
    if n_tail:
        last = traj(np.array([traj.t_end]))[0]
        out[~inside] = tail(last, times[~inside] - traj.t_end)
    return out, n_tail
