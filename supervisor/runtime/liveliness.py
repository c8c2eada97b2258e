"""Which agents are up, from their liveliness tokens (bus/keys.py: alive/agent/<id>)."""

from __future__ import annotations

import threading
import time

from bus.envelope import Refusal
from bus.keys import RunKeys
from bus.rejections import Rejections
from bus.transport import Transport


class Liveliness:
    """Liveliness tokens carry no payload to authenticate: a token is believed only for an agent id of
    the run (others are refused and counted). Zenoh reports a key's end only when its last token is
    gone (measured: a second token on agent 2's key, undeclared, sends nothing), so a stranger's token
    cannot fake an agent's death; it could hide one while it lives (the router's access control keeps
    strangers off those keys, deploy/zenoh)."""

    def __init__(self, transport: Transport, keys: RunKeys, ids: set[int], rejections: Rejections):
        self._keys, self._ids, self._rejections = keys, ids, rejections
        self._lock = threading.Lock()
        self._present: set[int] = set()
        self._sub = transport.watch_alive(keys.alive_all(), self._on_alive)

    def _on_alive(self, key: str, present: bool) -> None:
        try:
            kind, i = self._keys.classify(key)
            if kind != "alive/agent":
                return
            if i not in self._ids:
                raise ValueError(f"agent {i} is not in the scenario")
        except ValueError as exc:
            self._rejections.add("alive", key.rsplit("/", 1)[-1], Refusal.invalid, exc)
            return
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
