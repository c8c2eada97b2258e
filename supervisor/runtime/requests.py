"""Live fault requests (the view's buttons; decisions D37) on ``request/fault``: each opened under the
run's key like every frame, decoded, and checked against the run as it is now. A request that is
unsigned, forged, replayed or malformed, or that cannot happen now, is refused and counted (kind
``fault_request``), never fatal, and does nothing."""

from __future__ import annotations

import logging

from bus.envelope import Refusal
from bus.keys import RunKeys
from bus.messages import FaultRequest, MessageError, decode_fault_request
from bus.transport import Inbox, Transport
from supervisor.runtime.boundary import Boundary

log = logging.getLogger("dnmpc.supervisor")

KIND = "fault_request"
SENDER = "client"  # a request names no sender: any client holding the run's key may ask


class FaultRequests:
    def __init__(self, transport: Transport, keys: RunKeys, boundary: Boundary, ids: list[int],
                 links: dict[tuple[int, int], object]):
        self.boundary, self.ids, self.links = boundary, ids, links
        self.inbox = Inbox(transport, keys.fault_requests())

    def _refusal(self, r: FaultRequest, down: set[int]) -> str | None:
        """Why an authentic request cannot be carried out now, or None."""
        if r.action == "cut_link":
            return None if (r.id, r.to) in self.links else f"no link {r.id} -> {r.to}"
        if r.action != "stall_supervisor" and r.id not in self.ids:
            return f"no agent {r.id}"
        if r.action in ("kill_agent", "restart_agent") and (r.id in down) == (r.action == "kill_agent"):
            return f"agent {r.id} is {'down' if r.id in down else 'up'}"
        return None

    def take(self, down: set[int]) -> list[FaultRequest]:
        """The requests arrived since the last call that can be carried out now, oldest first."""
        out = []
        for key, data in self.inbox.drain():
            message = self.boundary.open_from(key, data, KIND, SENDER)
            if message is None:
                continue
            try:
                r = decode_fault_request(message)
            except MessageError as exc:
                self.boundary.rejections.add(KIND, SENDER, Refusal.malformed, exc)
                continue
            if (why := self._refusal(r, down)) is not None:
                log.warning("supervisor: fault request %s refused: %s", r.action, why)  # each: a person asked
                self.boundary.rejections.add(KIND, SENDER, Refusal.invalid, why)
                continue
            out.append(r)
        return out

    def close(self) -> None:
        self.inbox.close()
