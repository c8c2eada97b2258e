"""Which agents are up, from their Zenoh liveliness tokens (bus/keys.py: alive/agent/<id>)."""

from __future__ import annotations

import time

import zenoh

from bus.keys import RunKeys


class Liveliness:
    def __init__(self, session: zenoh.Session, keys: RunKeys):
        self._keys = keys
        self._sub = session.liveliness().declare_subscriber(keys.alive_all(), history=True)
        self.present: set[int] = set()

    def watch(self) -> set[int]:
        """Take the changes that have arrived; the agents up now."""
        while (sample := self._sub.try_recv()) is not None:
            if "/alive/agent/" in str(sample.key_expr):
                i = self._keys.parse_id(str(sample.key_expr))
                (self.present.add if str(sample.kind) == "SampleKind.PUT" else self.present.discard)(i)
        return self.present

    def wait(self, want: set[int], up: bool, timeout: float, what: str) -> None:
        """Until every agent in ``want`` is up (or gone); a clear error after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while pending := (want - self.watch() if up else want & self.watch()):
            if time.monotonic() > deadline:
                raise RuntimeError(f"supervisor: {what}: agents {sorted(pending)} not {'up' if up else 'gone'} "
                                   f"within {timeout:.0f} s")
            time.sleep(0.01)
