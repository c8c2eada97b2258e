"""The lockstep run without processes or Zenoh: the supervisor's own loop (plants, network emulator,
recorder, summary) with every agent called in turn where `dnmpc up` would publish to its process.

Same scenario and seed, same plant trajectories as `dnmpc up --clock lockstep`
(tests/supervisor/test_inprocess.py checks it): in lockstep the agents'
answers depend only on what they are sent, never on timing, and every
random stream is per link or per agent. What it leaves out is what only
processes have: faults (kills, restarts, stalls), wall-clock pacing and
liveliness. Used by `dnmpc bench transitions` for its Monte Carlo.
"""

from __future__ import annotations

import logging
from collections import deque
from pathlib import Path

from agents.agent import Agent
from bus.messages import decode_measurement
from supervisor.reports.summary import write_summary
from supervisor.runtime.config import SupervisorConfig
from supervisor.runtime.loop import Supervisor

log = logging.getLogger("dnmpc.supervisor")


class _AgentPort:
    """The supervisor's publisher to one agent: a measurement is answered at once, deliveries wait
    for the next measurement (which announces them)."""

    def __init__(self, agent: Agent, outbox: deque, keys):
        self.agent, self.outbox, self.keys = agent, outbox, keys
        self.delivered: deque[bytes] = deque()

    def measurement(self, data: bytes) -> None:
        m = decode_measurement(data)
        if m.stop:
            return
        taken = [self.delivered.popleft() for _ in range(m.n_deliveries)]
        packet, control = self.agent.answer(m, taken, self.agent.lockstep_now(m))
        i = self.agent.cfg.id
        self.outbox.extend([(self.keys.plan(i), packet), (self.keys.control(i), control)])


class _Put:
    def __init__(self, fn):
        self.put = fn


class _Outbox(deque):
    """What the agents sent, in the order they sent it: the supervisor's inbox."""

    def get(self, timeout: float | None = None):
        return self.popleft() if self else None

    def drain(self) -> list:
        out = list(self)
        self.clear()
        return out

    def close(self) -> None:
        self.clear()


class _Everyone:
    """Liveliness where nothing can die: every agent is up."""

    def __init__(self, ids):
        self.present = set(ids)

    def watch(self) -> set[int]:
        return self.present

    def wait(self, want, up, timeout, what) -> None:
        return None


class InProcessSupervisor(Supervisor):
    def __init__(self, cfg: SupervisorConfig, agents: dict[int, Agent]):
        if cfg.clock != "lockstep":
            raise ValueError("in-process runs are lockstep only")
        if cfg.faults:
            raise ValueError("in-process runs have no processes to fault: use `dnmpc up`")
        self._agents = agents
        super().__init__(cfg, session=None)

    def _connect(self, session) -> None:
        self.inbox = _Outbox()
        ports = {i: _AgentPort(self._agents[i], self.inbox, self.keys) for i in self.ids}
        self.measure = {i: _Put(ports[i].measurement) for i in self.ids}
        self.deliver = {i: _Put(ports[i].delivered.append) for i in self.ids}
        self.beacon = _Put(lambda data: None)  # lockstep sends none
        self.live = _Everyone(self.ids)


def run(cfg: SupervisorConfig, agents: dict[int, Agent]) -> dict:
    """One lockstep run in this process; the summary, written to cfg.out like `dnmpc up`'s."""
    Path(cfg.out).mkdir(parents=True, exist_ok=True)
    core = InProcessSupervisor(cfg, agents).run()
    return write_summary(cfg.out, cfg.scenario, cfg.seed, cfg.clock, core, [])
