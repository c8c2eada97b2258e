"""Which agents are up, from their liveliness tokens (bus/keys.py: alive/agent/<id>)."""

from __future__ import annotations

import threading
import time

from bus.keys import RunKeys
from bus.transport import Transport


class Liveliness:
    def __init__(self, transport: Transport, keys: RunKeys):
        self._keys, self._lock = keys, threading.Lock()
        self._present: set[int] = set()
        self._sub = transport.watch_alive(keys.alive_all(), self._on_alive)

    def _on_alive(self, key: str, present: bool) -> None:
        kind, i = self._keys.classify(key)
        if kind == "alive/agent":
            with self._lock:
                (self._present.add if present else self._present.discard)(i)

    def watch(self) -> set[int]:
        """The agents up now."""
        with self._lock:
            return set(self._present)

    def wait(self, want: set[int], up: bool, timeout: float, what: str) -> None:
        """Until every agent in ``want`` is up (or gone); a clear error after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while pending := (want - self.watch() if up else want & self.watch()):
            if time.monotonic() > deadline:
                raise RuntimeError(f"supervisor: {what}: agents {sorted(pending)} not {'up' if up else 'gone'} "
                                   f"within {timeout:.0f} s")
            time.sleep(0.01)

    def close(self) -> None:
        self._sub.undeclare()
