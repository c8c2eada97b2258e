"""The supervisor's messages with its agents at their sampling instants: deliveries and measurements
out, plans (carried along the graph) and controls (applied) in; in lockstep, the wait for every
answer. One round trip per agent and instant: the measurement out, its plan and control back."""

from __future__ import annotations

import time

from bus.envelope import Refusal
from bus.keys import RunKeys
from bus.messages import Measurement, encode_measurement
from bus.packet import PacketError
from bus.transport import Inbox, Transport
from supervisor.runtime.boundary import Boundary
from supervisor.runtime.controls import Controls
from supervisor.runtime.faults import Faults
from supervisor.runtime.liveliness import Liveliness
from supervisor.runtime.network.emulator import Emulator
from supervisor.runtime.plant import Plants

ANSWER_TIMEOUT_S = 30.0
POLL_S = 0.2  # lockstep: how often a wait for answers looks for agents that died while solving


class Exchange:
    def __init__(self, transport: Transport, keys: RunKeys, ids: list[int], wall: bool, boundary: Boundary,
                 plants: Plants, net: Emulator, controls: Controls, faults: Faults, live: Liveliness):
        self.keys, self.wall, self.boundary = keys, wall, boundary
        self.plants, self.net, self.controls, self.faults, self.live = plants, net, controls, faults, live
        self.announced = {i: 0 for i in ids}  # deliveries published since the agent's last measurement
        self.inbox = Inbox(transport, keys.plans(), keys.controls())
        self.measure = {i: transport.publisher(keys.measure(i)) for i in ids}
        self.deliver_to = {i: transport.publisher(keys.deliver(i)) for i in ids}

    def handle(self, item, t: float, n: int) -> tuple[str, int]:
        """A plan (carried along the graph) or a control (applied now); returns what it was. A refused
        frame ("bad") answers nothing; an authentic one with invalid content is counted and dropped but
        is its agent's answer (it will not send another: lockstep must not wait for one)."""
        opened = self.boundary.open(*item)
        if opened is None:
            return "bad", -1
        kind, sender, data = opened
        if kind == "plan":
            try:
                self.net.carry(sender, data, t)
            except PacketError as exc:
                self.boundary.rejections.add("plan", sender, Refusal.invalid, exc)
            return "plan", sender
        return self.controls.handle(sender, data, t, n), sender

    def deliver(self, t: float) -> None:
        """The deliveries due by t, each sealed now (the stamp is the delivery's) and counted for the
        measurement that will announce it."""
        for dst, data in self.net.release(t, self.faults.down):
            self.boundary.send(self.deliver_to[dst], self.keys.deliver(dst), data)
            self.announced[dst] += 1
            self.faults.cuts.unreached(dst)

    def send(self, i: int, m: Measurement) -> None:
        self.boundary.send(self.measure[i], self.keys.measure(i), encode_measurement(m))

    def ask(self, due: list[int], t: float, n: int) -> None:
        """Measurements to the agents due; in lockstep, wait until each has sent its plan and control."""
        for i in due:
            # wall: nothing is announced; the agent takes whatever has arrived
            self.send(i, Measurement(step=n, t_ref=t, x=tuple(self.plants.measure(i)),
                                     n_deliveries=0 if self.wall else self.announced[i]))
            self.announced[i] = 0
            self.faults.cuts.unreached(i)
        if self.wall:
            self.controls.asked(due, n)
            return
        waiting = {("plan", i) for i in due} | {("control", i) for i in due}
        asked = time.monotonic()
        while waiting:
            item = self.inbox.get(timeout=POLL_S)
            if item is not None:
                waiting.discard(self.handle(item, t, n))
                continue
            for i in sorted({i for _, i in waiting} - self.live.watch()):  # died while solving
                self.faults.lost(i, t)
                waiting -= {("plan", i), ("control", i)}
            if waiting and time.monotonic() - asked > ANSWER_TIMEOUT_S:
                raise RuntimeError(f"supervisor: no answer from agents {sorted({i for _, i in waiting})} "
                                   f"at t = {t:.2f} s")

    def drain(self, t: float, n: int) -> None:
        """Wall clock: whatever has arrived."""
        for item in self.inbox.drain():
            self.handle(item, t, n)

    def stop(self, step: int, t: float) -> None:
        """The stop message to every agent (with the final state), then no more answers taken."""
        for i in self.measure:
            self.send(i, Measurement(step=step, t_ref=t, x=tuple(self.plants.x[i]), n_deliveries=0, stop=True))
        self.inbox.close()
