"""Uncompressed codecs: raw64 (the baseline of [5.19]) and raw32; decoded by linear interpolation."""

from __future__ import annotations

import numpy as np

from bus.codecs.base import Codec, Trajectory, check_input


def interpolator(grid: np.ndarray, values: np.ndarray) -> Trajectory:
    """Piecewise-linear trajectory through (grid, values), held constant beyond the ends."""

    def fn(t: np.ndarray) -> np.ndarray:
        if grid.size == 1:
            return np.repeat(values[:1], t.size, axis=0)
        tc = np.clip(t, grid[0], grid[-1])
        k = np.clip(np.searchsorted(grid, tc) - 1, 0, grid.size - 2)
        w = ((tc - grid[k]) / (grid[k + 1] - grid[k]))[:, None]
        return (1.0 - w) * values[k] + w * values[k + 1]

    return Trajectory(fn, grid[0], grid[-1], values.shape[1])


class Raw64Codec(Codec):
    name = "raw64"
    codec_id = 0
    dtype = "<f8"

    def layout(self, np_, n):
        return [(self.dtype, np_ * n)]

    def encode(self, times, states):
        t, x = check_input(times, states)
        return self.pack(t.size, x.shape[1], x)

    def _decode(self, parts, times, n):
        return interpolator(times, parts[0].reshape(len(times), n))


class Raw32Codec(Raw64Codec):
    name = "raw32"
    codec_id = 1
    dtype = "<f4"
