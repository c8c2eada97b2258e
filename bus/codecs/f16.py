"""f16: the first sample in float64, the rest as float16 offsets from it.

Offsets rather than absolute values keep precision for large positions: the
error is relative to the distance travelled within the horizon, not to the
distance from the origin.
"""

from __future__ import annotations

import numpy as np

from bus.codecs.base import Codec, check_input
from bus.codecs.raw import interpolator


class F16Codec(Codec):
    name = "f16"
    codec_id = 2

    def layout(self, np_, n):
        return [("<f8", n), ("<f2", (np_ - 1) * n)]

    def encode(self, times, states):
        t, x = check_input(times, states)
        return self.pack(t.size, x.shape[1], x[0], x[1:] - x[0])

    def _decode(self, parts, times, n):
        x0 = parts[0]
        values = np.vstack([x0, x0 + parts[1].reshape(len(times) - 1, n)])
        return interpolator(times, values)
