"""cheb: per-state Chebyshev least squares in time, degree d, float32 coefficients.

The design matrix pseudo-inverse depends only on (np, d), so encoding is one
small matrix product after the first call.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.polynomial import chebyshev as C

from bus.codecs.base import Codec, CodecError, Trajectory, check_input, unit_time


@lru_cache(maxsize=64)
def _pinv(np_: int, degree: int) -> np.ndarray:
    s = unit_time(np.arange(np_, dtype=float), 0.0, np_ - 1.0)
    return np.linalg.pinv(C.chebvander(s, degree))


class ChebCodec(Codec):
    name = "cheb"
    codec_id = 3
    default_param = 7
    param_range = (0, 64)

    def layout(self, np_, n):
        return [("<f4", n * (self.param + 1))]

    def encode(self, times, states):
        t, x = check_input(times, states)
        if t.size < self.param + 1:
            raise CodecError(f"cheb:{self.param} needs at least {self.param + 1} samples, got {t.size}")
        # Uniform sample grids are what agents send; a non-uniform grid gets its own fit.
        if t.size > 1 and np.allclose(np.diff(t), t[1] - t[0]):
            coef = _pinv(t.size, self.param) @ x
        else:
            coef = np.linalg.lstsq(C.chebvander(unit_time(t, t[0], t[-1]), self.param), x, rcond=None)[0]
        return self.pack(t.size, x.shape[1], coef)

    def _decode(self, parts, times, n):
        coef = parts[0].reshape(self.param + 1, n)
        t0, t1 = times[0], times[-1]

        def fn(t):
            return C.chebvander(unit_time(t, t0, t1), self.param) @ coef

        return Trajectory(fn, t0, t1, n)
