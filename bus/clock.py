"""Agent clocks: the emulated hardware clock of an agent and its offset estimate from beacons.

An agent's clock reads local = (1 + drift) t + offset at reference time t
(its scenario's clock). In lockstep, reference time is simulated time and
each measurement says what it is, so the agent's estimate is exact. In wall
mode reference time runs at rtf times the wall clock from the epoch the
supervisor's beacons carry, so an agent reads its own clock whenever it
likes; each beacon (the reference time at its sending) read on arrival
gives one sample local - t_ref of the offset, too large by the beacon's
transit. The estimate is the smallest recent sample, NTP's minimum-delay
filter: the least delayed beacon is the nearest to the truth. The window
is short so that drift (offset growing by drift per second) stays below
the transit it filters.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

ESTIMATE_WINDOW = 5  # beacons; at one per 0.1 s a drift of 2e-4 moves the offset 1e-4 s meanwhile


@dataclass(frozen=True)
class LocalClock:
    offset: float = 0.0  # s, local - reference at t = 0
    drift: float = 0.0  # local runs (1 + drift) times as fast as reference time

    def at(self, t: float) -> float:
        """What this clock reads at reference time ``t``."""
        return (1.0 + self.drift) * t + self.offset

    def reference(self, local: float) -> float:
        """The reference time at which this clock reads ``local``."""
        return (local - self.offset) / (1.0 + self.drift)


class OffsetEstimator:
    """Offset (local - reference) from beacons: the minimum of the last ESTIMATE_WINDOW samples."""

    def __init__(self, window: int = ESTIMATE_WINDOW):
        self._samples: deque[float] = deque(maxlen=window)
        self._lock = threading.Lock()  # beacons arrive on Zenoh's thread, the agent reads on its own

    def add(self, local_at_arrival: float, t_ref: float) -> None:
        with self._lock:
            self._samples.append(local_at_arrival - t_ref)

    @property
    def estimate(self) -> float | None:
        with self._lock:
            return min(self._samples) if self._samples else None
