"""CPU seconds of a process's run by phase (`dnmpc bench fleet` reads them from the summary).

Phases are timed on the calling thread's CPU clock, so a phase is charged
only what that thread computed, not the time it waited for a core on a busy
machine. A phase timed inside another is charged to itself only, not to both.
What the process's other threads spent (the transport's: Zenoh's callbacks
and I/O) is the process's CPU less the timing thread's.
"""

from __future__ import annotations

import resource
import time
from collections import Counter
from collections.abc import Callable
from functools import wraps


class Phases:
    def __init__(self):
        self.spent: Counter[str] = Counter()
        self._inner: list[float] = []  # per phase running now, outermost first: what its inner phases took
        self.start()

    def start(self) -> None:
        """From now on: what came before (imports, start-up) is not the run's."""
        self.spent.clear()
        self._process0, self._thread0 = time.process_time(), time.thread_time()

    def timed(self, phase: str, fn: Callable) -> Callable:
        """``fn``, its calls' CPU time charged to ``phase``."""
        @wraps(fn)
        def run(*args, **kwargs):
            self._inner.append(0.0)
            t0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                took = time.thread_time() - t0
                self.spent[phase] += took - self._inner.pop()
                if self._inner:
                    self._inner[-1] += took
        return run

    def seconds(self) -> dict[str, float]:
        """Each phase, ``other`` (the rest of this thread), ``threads`` (the other threads) and ``total``."""
        thread, total = time.thread_time() - self._thread0, time.process_time() - self._process0
        return {**self.spent, "other": thread - sum(self.spent.values()), "threads": total - thread, "total": total}


def peak_rss_mb() -> float:
    """This process's peak resident memory so far: Linux's VmHWM, its own memory's high-water mark.
    Not ru_maxrss, which keeps the peak of the process image before exec: a child that subprocess
    starts from a 170 MB launcher reported 170 MB (decisions D58)."""
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 1024.0
    except (OSError, StopIteration):  # not Linux: the best there is (kB on Linux, bytes on macOS)
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
