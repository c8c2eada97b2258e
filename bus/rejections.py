"""Counts of the messages a process refused, by kind and sender, each kind logged once.

A refused message is dropped and counted, never fatal (ARCHITECTURE.md). The
counts go into the run's summary: the supervisor's directly, an agent's in
each control it sends (bus/messages.py ``Control.rejected``).
"""

from __future__ import annotations

import logging
import threading
from collections import Counter

MAX_SENDER_CHARS = 16  # a sender named by a hostile key expression is cut to this in logs and counts


class Rejections:
    def __init__(self, log: logging.Logger, who: str):
        self._log, self._who = log, who
        self.by: Counter[tuple[str, str]] = Counter()  # (kind, sender) -> refused messages
        self.reasons: Counter[str] = Counter()
        self._lock = threading.Lock()  # Zenoh callbacks (an agent's beacons) count too

    def add(self, kind: str, sender: object, reason: str, why: object) -> None:
        sender = str(sender)[:MAX_SENDER_CHARS]
        with self._lock:
            first = not any(k == kind for k, _ in self.by)
            self.by[kind, sender] += 1
            self.reasons[reason] += 1
        if first:  # once per kind: a flood of forgeries must not flood the log
            self._log.warning("%s: %s from %s refused (%s): %s; further %s refusals are only counted",
                              self._who, kind, sender, reason, str(why)[:200], kind)

    @property
    def total(self) -> int:
        return sum(self.by.values())

    def by_kind(self) -> tuple[tuple[str, int], ...]:
        """(kind, refused) sorted by kind: what an agent's controls carry (``Control.rejected``)."""
        out: Counter[str] = Counter()
        with self._lock:
            for (kind, _), n in self.by.items():
                out[kind] += n
        return tuple(sorted(out.items()))

    def summary(self) -> dict:
        """{"total", "by_reason": {reason: n}, "by_kind": {kind: {sender: n}}}."""
        by_kind: dict[str, dict[str, int]] = {}
        for (kind, sender), n in sorted(self.by.items()):
            by_kind.setdefault(kind, {})[sender] = n
        return {"total": self.total, "by_reason": dict(sorted(self.reasons.items())), "by_kind": by_kind}
