"""Codec error guard: every plan sent within the compression bound xi_N the tightening assumes [5.20].

The sender decodes its own payload and measures the largest position error
against the plan it encoded. Above xi_N it escalates for that packet along a
ladder of ever more exact codecs: the configured one, f16, raw32, and raw64,
which is exact; the first within the bound is sent. The next packet starts
again from the configured codec, so the escalation lasts only while it is
needed. A larger network first (nn:16) was tried and dropped: it also kept
the bound, but v5's formation RMS after settling went from 1.11 to 2.66
(decisions D32); with f16 next it is 1.11.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from bus.codecs import Codec, codec_from_spec


@dataclass(frozen=True)
class Guarded:
    payload: bytes
    codec: Codec  # the rung sent
    error: float  # its largest position error, as decoded by a receiver
    escalated: bool


def ladder(spec: str) -> list[Codec]:
    """The codecs tried in order for a configured ``spec``; always ends with the exact raw64."""
    base = codec_from_spec(spec)
    rungs = [base]
    for name in ("f16", "raw32", "raw64"):
        if all(c.name != name for c in rungs):
            rungs.append(codec_from_spec(name))
    return rungs


def position_error(codec: Codec, payload: bytes, times: np.ndarray, states: np.ndarray,
                   position: tuple[int, ...]) -> float:
    back = codec.decode(payload, times, states.shape[1])(times)
    cols = list(position)
    return float(np.max(np.abs(back[:, cols] - states[:, cols])))


class CodecGuard:
    def __init__(self, spec: str, xi_N: float, position: tuple[int, ...] = (0, 1)):
        if not xi_N >= 0:
            raise ValueError(f"xi_N: must be >= 0, got {xi_N}")
        self.rungs = ladder(spec)
        self.xi_N = xi_N
        self.position = position
        self.escalations: Counter[str] = Counter()  # packets sent with each escalated rung, by spec
        self.max_error = 0.0  # the largest error of any packet sent

    def encode(self, times: np.ndarray, states: np.ndarray) -> Guarded:
        for k, codec in enumerate(self.rungs):
            payload = codec.encode(times, states)
            err = position_error(codec, payload, times, states, self.position)
            if err <= self.xi_N or k == len(self.rungs) - 1:
                break
        if k:
            self.escalations[codec.spec] += 1
        self.max_error = max(self.max_error, err)
        return Guarded(payload, codec, err, bool(k))
