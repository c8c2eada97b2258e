"""Shared machinery of the trajectory codecs: payload layout checks, time scaling."""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import ClassVar

import numpy as np


class CodecError(ValueError):
    """Bad codec input or payload; the message names what is wrong."""


class Trajectory:
    """A decoded plan: ``traj(times)`` returns an array (len(times), n).

    ``t_start``/``t_end`` bound the span the sender planned; outside it the
    values are the codec's extrapolation, and a receiver recovers the tail
    with its nominal model instead [5.22].
    """

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], t_start: float, t_end: float, n: int):
        self._fn = fn
        self.t_start = float(t_start)
        self.t_end = float(t_end)
        self.n = n

    def __call__(self, times) -> np.ndarray:
        t = np.atleast_1d(np.asarray(times, dtype=float))
        return self._fn(t)


class Codec(ABC):
    """One compression method with one integer parameter (degree, hidden units, ...)."""

    name: ClassVar[str]
    codec_id: ClassVar[int]
    default_param: ClassVar[int] = 0
    param_range: ClassVar[tuple[int, int]] = (0, 0)

    def __init__(self, param: int):
        lo, hi = self.param_range
        if not lo <= param <= hi:
            raise CodecError(f"codec {self.name}: parameter must be in [{lo}, {hi}], got {param}")
        self.param = param

    @property
    def spec(self) -> str:
        return self.name if self.param_range == (0, 0) else f"{self.name}:{self.param}"

    @abstractmethod
    def layout(self, np_: int, n: int) -> list[tuple[str, int]]:
        """Payload as consecutive little-endian float segments (dtype, count)."""

    @abstractmethod
    def encode(self, times: np.ndarray, states: np.ndarray) -> bytes: ...

    @abstractmethod
    def _decode(self, parts: list[np.ndarray], times: np.ndarray, n: int) -> Trajectory: ...

    def payload_size(self, np_: int, n: int) -> int:
        return _runs(type(self), self.param, np_, n)[1]

    def check_payload(self, payload: bytes, np_: int, n: int) -> list[np.ndarray]:
        """Split ``payload`` into its segments; reject a wrong size or non-finite numbers."""
        runs, expected = _runs(type(self), self.param, np_, n)
        if len(payload) != expected:
            raise CodecError(
                f"{self.spec}: payload has {len(payload)} bytes, expected {expected} for np={np_}, n={n}"
            )
        parts, offset = [], 0
        for dt, total, counts in runs:
            run = np.frombuffer(payload, dtype=dt, count=total, offset=offset)
            offset += run.nbytes
            run = run.astype(np.float64)  # an inf or NaN stays one
            if not np.isfinite(run).all():
                raise CodecError(f"{self.spec}: payload holds non-finite numbers")
            start = 0
            for count in counts:
                parts.append(run[start:start + count])
                start += count
        return parts

    def decode(self, payload: bytes, times: np.ndarray, n: int) -> Trajectory:
        """Decode a payload planned on the sender's sample ``times``."""
        times = np.asarray(times, dtype=float)
        return self._decode(self.check_payload(payload, len(times), n), times, n)

    def pack(self, np_: int, n: int, *arrays: np.ndarray) -> bytes:
        out = []
        with np.errstate(over="ignore"):  # an overflow becomes inf, rejected just below (one context: a tenth of it)
            for (dt, count), a in zip(self.layout(np_, n), arrays, strict=True):
                a = np.asarray(a, dtype=dt).ravel()
                if a.size != count:
                    raise CodecError(f"{self.spec}: segment of {a.size} numbers, expected {count}")
                if not np.isfinite(a).all():
                    raise CodecError(f"{self.spec}: value out of range of {np.dtype(dt).name}")
                out.append(a.tobytes())
        return b"".join(out)


@functools.lru_cache(maxsize=64)  # bounded: (np, n) come from received packets; a run has a few
def _runs(codec: type[Codec], param: int, np_: int, n: int) -> tuple[tuple, int]:
    """A layout's runs of consecutive segments of one dtype, each read and checked as one array:
    (dtype, numbers, the segments' counts) per run, and the payload's size in bytes. Worked out once
    per codec and plan shape, not at every decode."""
    runs: list[tuple[np.dtype, list[int]]] = []
    for dt, count in codec(param).layout(np_, n):
        if runs and runs[-1][0] == np.dtype(dt):
            runs[-1][1].append(count)
        else:
            runs.append((np.dtype(dt), [count]))
    return (tuple((dt, sum(counts), tuple(counts)) for dt, counts in runs),
            sum(dt.itemsize * sum(counts) for dt, counts in runs))


def check_input(times, states) -> tuple[np.ndarray, np.ndarray]:
    """Validate an encoder's input: strictly increasing times, finite (np, n) states."""
    t = np.asarray(times, dtype=float)
    x = np.asarray(states, dtype=float)
    if t.ndim != 1 or x.ndim != 2 or x.shape[0] != t.size or t.size == 0:
        raise CodecError(f"states must be (len(times), n), got times {t.shape}, states {x.shape}")
    if not (np.isfinite(t).all() and np.isfinite(x).all()):
        raise CodecError("times and states must be finite")
    if t.size > 1 and (t[1:] <= t[:-1]).any():
        raise CodecError("times must be strictly increasing")
    return t, x


def unit_time(times: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Map [t0, t1] to [-1, 1] (a one-sample plan maps to 0)."""
    span = t1 - t0
    if span <= 0:
        return np.zeros_like(times)
    return 2.0 * (times - t0) / span - 1.0
