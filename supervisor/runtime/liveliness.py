"""Which agents are up, from their Zenoh liveliness tokens (bus/keys.py: alive/agent/<id>)."""

from __future__ import annotations

import time

import zenoh

from bus.envelope import Refusal
from bus.keys import RunKeys
from bus.rejections import Rejections


class Liveliness:
    """Liveliness tokens carry no payload to authenticate: a token is believed only for an agent id of
    the run (others are refused and counted). Zenoh reports a key's end only when its last token is
    gone (measured: a second token on agent 2's key, undeclared, sends nothing), so a stranger's token
    cannot fake an agent's death; it could hide one while it lives (the router's access control keeps
    strangers off those keys, deploy/zenoh)."""

    def __init__(self, session: zenoh.Session, keys: RunKeys, ids: set[int], rejections: Rejections):
        self._keys, self._ids, self._rejections = keys, ids, rejections
        self._sub = session.liveliness().declare_subscriber(keys.alive_all(), history=True)
        self.present: set[int] = set()

    def watch(self) -> set[int]:
        """Take the changes that have arrived; the agents up now."""
        while (sample := self._sub.try_recv()) is not None:
            key = str(sample.key_expr)
            if "/alive/agent/" not in key:
                continue
            try:
                i = self._keys.parse_id(key)
                if i not in self._ids:
                    raise ValueError(f"agent {i} is not in the scenario")
            except ValueError as exc:
                self._rejections.add("alive", key.rsplit("/", 1)[-1], Refusal.invalid, exc)
                continue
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
