"""The supervisor's side of the run's envelope (bus/envelope.py): every frame from an agent opened and
checked where it arrives, every frame to one sealed, and what was refused, by kind and sender."""

from __future__ import annotations

import logging

from bus.envelope import EnvelopeError, Opener, Refusal, Sealer
from bus.keys import RunKeys
from bus.rejections import Rejections
from bus.transport import Publisher

log = logging.getLogger("dnmpc.supervisor")


class Boundary:
    def __init__(self, keys: RunKeys, ids: list[int], key: bytes | None):
        self.keys, self.ids = keys, set(ids)
        self.sealer, self.opener = Sealer(key), Opener(key)
        self.rejections = Rejections(log, "supervisor")
        self.agent_rejections: dict[int, dict[str, int]] = {}  # each agent's refusals, from its latest control

    @property
    def authenticated(self) -> bool:
        return self.opener.key is not None

    def open(self, key: str, data: bytes) -> tuple[str, int, bytes] | None:
        """(kind, sender, message) of a frame from an agent; None, counted, when it is refused."""
        kind = "plan" if "/plan/" in key else "control"
        try:
            sender = self.keys.parse_id(key)
        except ValueError as exc:
            self.rejections.add(kind, key.rsplit("/", 1)[-1], Refusal.invalid, exc)
            return None
        if sender not in self.ids:
            self.rejections.add(kind, sender, Refusal.invalid, f"agent {sender} is not in the scenario")
            return None
        message = self.open_from(key, data, kind, sender)
        return None if message is None else (kind, sender, message)

    def open_from(self, key: str, data: bytes, kind: str, sender: object) -> bytes | None:
        """The message of a frame, its sender named by the caller (an agent's id, or a client that is no
        agent: a live fault request); None, counted under ``kind`` and ``sender``, when it is refused:
        unsigned or forged in a keyed run, replayed, stale."""
        try:
            return self.opener.open(key, data)
        except EnvelopeError as exc:
            self.rejections.add(kind, sender, exc.reason, exc)
            return None

    def send(self, pub: Publisher, key: str, message: bytes) -> None:
        pub.put(self.sealer.seal(key, message))

    def rejected(self) -> dict:
        """The summary's ``rejected``: what the supervisor refused (by reason; by kind and sender) and what
        each agent refused (by kind, as its latest control said)."""
        agents = {str(i): r for i, r in sorted(self.agent_rejections.items()) if r}
        mine = self.rejections.summary()
        return {"total": mine["total"] + sum(sum(r.values()) for r in agents.values()), "supervisor": mine,
                "agents": agents}
