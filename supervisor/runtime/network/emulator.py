"""The network emulator: each plan carried along every graph edge from its sender with a delay and a
fate sampled per directed link [5.23], held until its release time, then delivered."""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from bus.packet import PacketError, decode_packet
from supervisor.runtime.network.link_model import Fate, LinkModel
from supervisor.runtime.recorder import Recorder


class Emulator:
    def __init__(self, receivers: dict[int, list[int]], links: dict[tuple[int, int], LinkModel], seed: int,
                 rec: Recorder, tagged: bool = False):
        """``tagged``: plans come out of envelopes whose tags verified under the run key (bus/packet.py)."""
        self.receivers, self.rec, self.tagged = receivers, rec, tagged
        self.links = dict(links)  # a copy: live cuts change it
        # One random stream per link: the plans of one step arrive in whatever order the agents finish,
        # and a shared stream would hand out delays by that race.
        self.rng = {(a, b): np.random.default_rng([seed, 1, a, b]) for a, b in links}
        self.state = {k: {} for k in links}  # burst-loss state of every link
        self.pending: list[tuple[float, int, int, int, bytes]] = []  # (release, sender, seq, receiver, packet)
        self.seq = 0
        self.stats = {"sent": 0, "delivered": 0, "lost_threshold": 0, "lost_random": 0, "lost_link": 0,
                      "rejected": 0, "lost_down": 0}  # lost_down: due while the receiving agent was down
        self.delays: list[float] = []

    def carry(self, sender: int, data: bytes, t: float) -> None:
        """A plan along every edge from its sender: a delay and fate per directed link [5.23]. A packet
        that is not a valid plan of ``sender`` (decoded, its ids the run's) is counted rejected and
        raises PacketError: it is never carried."""
        self.stats["sent"] += 1
        try:
            pkt = decode_packet(data, tagged=self.tagged)
            if pkt.agent_id != sender:  # the envelope bound the key expression to its sender, not the body
                raise PacketError(f"agent_id: {pkt.agent_id} published on the key of agent {sender}")
            if pkt.relay is not None and pkt.relay.origin not in self.receivers:
                raise PacketError(f"relay.origin: {pkt.relay.origin} is no agent of this run")
        except PacketError:
            self.stats["rejected"] += 1
            raise
        plans = 1 + (pkt.relay is not None)
        for dst in self.receivers.get(sender, []):
            link = (sender, dst)
            fate, delay = self.links[link].sample(self.rng[link], t, self.state[link])
            self.stats[str(fate)] += 1
            self.rec.event("packet", t=t, src=sender, dst=dst, fate=str(fate), delay=delay, bytes=len(data),
                           plans=plans, np=pkt.plan.np, n=pkt.plan.n)
            if fate is Fate.delivered:
                self.delays.append(delay)
                self.seq += 1
                heapq.heappush(self.pending, (t + delay, sender, self.seq, dst, data))  # ties: by sender

    def cut(self, links: list[tuple[int, int]], start: float, end: float) -> None:
        """Links carry nothing from start to end (a live fault): one more down interval each."""
        for link in links:
            self.links[link] = replace(self.links[link], down=(*self.links[link].down, (start, end)))

    def release(self, t: float, down: set[int]) -> Iterator[tuple[int, bytes]]:
        """Deliveries due by t, in order of release time; those due to a down agent are counted lost."""
        while self.pending and self.pending[0][0] <= t + 1e-12:
            _, _, _, dst, data = heapq.heappop(self.pending)
            if dst in down:
                self.stats["lost_down"] += 1
                continue
            yield dst, data

    def lost(self) -> int:
        return self.stats["lost_threshold"] + self.stats["lost_random"] + self.stats["lost_link"]
