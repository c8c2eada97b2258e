"""The supervisor process: true plants, network emulator, reference clock.

Two clocks. wall: simulated time follows the wall clock times a real-time
factor; measurements go out on time, nothing waits, a control is applied
when it arrives, and one arriving after the agent's next sampling instant
is a deadline miss. lockstep (below): reproducible, as fast as the CPUs.

Lockstep: simulated time advances in fine steps h. At each agent's sampling instant it
first releases the deliveries due by then (released by simulated time, so
none overtakes an agent's solve), then sends the agent its measurement,
which announces how many deliveries to take, and waits until every due
agent has answered with its plan and control. Each plan is carried along
every graph edge from its sender with a delay sampled per directed link;
delays above Delta_bar lose the packet [5.23]. Plants integrate the TRUE
dynamics with zero-order-hold controls between instants.
"""

from __future__ import annotations

import heapq
import logging
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.models.base import safe_input
from bus.clock import LocalClock
from bus.keys import RunKeys
from bus.messages import (
    SUPERVISOR_LOST,
    Beacon,
    Measurement,
    MessageError,
    decode_control,
    encode_beacon,
    encode_measurement,
)
from bus.packet import PacketError, decode_packet
from bus.session import Inbox, connector, listener, open_session, publisher
from supervisor.runtime.liveliness import Liveliness
from supervisor.runtime.network.link_model import Fate, LinkModel
from supervisor.runtime.recorder import Recorder

log = logging.getLogger("dnmpc.supervisor")

READY_TIMEOUT_S = 60.0
ANSWER_TIMEOUT_S = 30.0
PROGRESS_EVERY_S = 5.0  # simulated seconds between progress lines
BEACON_EVERY_S = 0.1  # wall mode: reference seconds between clock beacons
# The progress line; `dnmpc up` parses it into its progress bar (supervisor/launch/launcher.py).
PROGRESS_FORMAT = "progress t %.2f / %.2f s  real-time factor %.2f  min separation %.2f  packets lost %d / %d"
# A scheduled agent fault; `dnmpc up` acts on it (kills or restarts the process) and the
# supervisor waits, in lockstep, until the agent's liveliness token says it happened.
FAULT_FORMAT = "fault %s agent %d at t %.2f s"
FAULT_TIMEOUT_S = 20.0


@dataclass(frozen=True)
class PlantSpec:
    id: int
    T: float
    plant: object  # VehicleModel at the fine step h (true parameters)
    x0: np.ndarray
    noise: np.ndarray  # measurement noise, std per state
    x_lower: np.ndarray
    x_upper: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    constrained: tuple[int, ...]
    clock: LocalClock = LocalClock()

    def sample_step(self, k: int, h: float) -> int:
        """The plant step nearest the reference time at which this agent's clock reads k T."""
        return round(self.clock.reference(k * self.T) / h)

    def first_sample(self) -> int:
        """The first k whose instant is not before the run's start."""
        return math.ceil(self.clock.offset / self.T - 1e-9)


@dataclass(frozen=True)
class SupervisorConfig:
    run: str
    endpoint: str
    out: Path
    h: float
    duration: float
    plants: tuple[PlantSpec, ...]
    receivers: dict[int, list[int]]  # sender -> agents that receive from it
    links: dict[tuple[int, int], LinkModel]  # (from, to)
    leader: int
    r_min: float
    seed: int
    record_every: int  # fine steps between recorded states
    clock: str = "lockstep"  # or "wall"
    rtf: float = 1.0  # wall: simulated seconds per wall second
    through_router: bool = False  # connect to a zenohd router at ``endpoint`` instead of listening there
    faults: tuple = ()  # scenario Faults, by time


class Supervisor:
    """One run: the plants, the packets in flight, the faults, and the counters of the summary."""

    def __init__(self, cfg: SupervisorConfig, session):
        self.cfg = cfg
        self.keys = keys = RunKeys(cfg.run)
        self.ids = [p.id for p in cfg.plants]
        self.spec = {p.id: p for p in cfg.plants}
        self.wall = cfg.clock == "wall"
        self.rec = Recorder(cfg.out / "events.jsonl")
        # One random stream per link and per agent's measurement noise: the plans of one step arrive
        # in whatever order the agents finish, and a shared stream would hand out delays by that race.
        self.link_rng = {(a, b): np.random.default_rng([cfg.seed, 1, a, b]) for a, b in cfg.links}
        self.noise_rng = {p.id: np.random.default_rng([cfg.seed, 2, p.id]) for p in cfg.plants}
        self.link_state = {k: {} for k in cfg.links}  # burst-loss state of every link
        self.next_k = {p.id: p.first_sample() for p in cfg.plants}  # each agent samples on its own clock
        self.x = {p.id: np.asarray(p.x0, dtype=float) for p in cfg.plants}
        self.u = {i: self._safe_input(i) for i in self.ids}
        self.pending: list[tuple[float, int, int, int, bytes]] = []  # (release, sender, seq, receiver, packet)
        self.seq = 0
        self.announced = {i: 0 for i in self.ids}  # deliveries published since the agent's last measurement
        self.stats = {"sent": 0, "delivered": 0, "lost_threshold": 0, "lost_random": 0, "lost_link": 0,
                      "rejected": 0, "lost_down": 0}  # lost_down: due while the receiving agent was down
        self.delays, self.solve_ms, self.codec_err, self.sources, self.offset_err = [], [], [], [], []
        self.deadline_misses = 0
        self.min_sep, self.collisions, self.violations = math.inf, 0, 0
        # faults
        self.down: set[int] = set()
        self.fault_log: list[dict] = []
        self.rejoining: dict[int, dict] = {}  # restarted agents until their first control: their record
        self.restarting: set[int] = set()  # scheduled restarts not yet up (wall clock)
        self.schedule = sorted([(f.t, "kill", f) for f in cfg.faults if f.action == "kill_agent"]
                               + [(f.restart_at, "restart", f) for f in cfg.faults
                                  if f.action == "kill_agent" and f.restart_at is not None]
                               + [(f.t, f.action, f) for f in cfg.faults if f.action != "kill_agent"],
                               key=lambda e: e[0])
        # transport
        self.inbox = Inbox(session, keys.plans(), keys.controls())
        self.measure = {i: publisher(session, keys.measure(i)) for i in self.ids}
        self.deliver = {i: publisher(session, keys.deliver(i)) for i in self.ids}
        self.beacon = publisher(session, keys.clock())
        self.live = Liveliness(session, keys)
        self.run0 = time.perf_counter()
        self.epoch = time.time()  # wall clock at reference time 0: what the agents' clocks run on (wall mode)

    def _safe_input(self, i: int) -> np.ndarray:  # a vehicle without its controller: thrust off (D12)
        return safe_input(self.spec[i].u_lower, self.spec[i].u_upper)

    # -- faults (decisions D18) --------------------------------------------------------------------

    def _take_down(self, i: int, record: dict) -> None:
        self.down.add(i)
        self.u[i] = self._safe_input(i)
        self.announced[i] = 0
        self.rejoining.pop(i, None)
        self.fault_log.append(record)
        self.rec.event("fault", **record)

    def _bring_up(self, i: int, t: float, action: str) -> None:
        self.down.discard(i)
        self.restarting.discard(i)
        self.announced[i] = 0  # it takes only what is delivered from now on
        record = {"t": t, "action": action, "id": i, "rejoin_s": None}  # rejoin_s: at its first control
        self.rejoining[i] = record
        self.fault_log.append(record)
        self.rec.event("fault", t=t, action=action, id=i)

    def _lost(self, i: int, t: float) -> None:
        log.warning("supervisor: agent %d lost (liveliness) at t %.2f s", i, t)
        self._take_down(i, {"t": t, "action": "agent_lost", "id": i})

    def _apply_fault(self, kind: str, f, t: float) -> None:
        if kind in ("kill", "restart"):
            log.info(FAULT_FORMAT, kind, f.id, t)  # `dnmpc up` does it
            if kind == "kill":
                if not self.wall:
                    self.live.wait({f.id}, False, FAULT_TIMEOUT_S, f"fault kill agent {f.id} (needs `dnmpc up`)")
                self._take_down(f.id, {"t": t, "action": "kill_agent", "id": f.id})
                return
            self.restarting.add(f.id)
            if not self.wall:  # lockstep: simulated time waits for the new process; wall: up when it is
                self.live.wait({f.id}, True, READY_TIMEOUT_S, f"fault restart agent {f.id}")
                self._bring_up(f.id, t, "restart_agent")
        elif kind == "stall_supervisor":
            log.warning("supervisor: fault: stalling %.1f s (wall) at t %.2f s", f.seconds, t)
            self.fault_log.append({"t": t, "action": "stall_supervisor", "seconds": f.seconds})
            self.rec.event("fault", t=t, action="stall_supervisor", seconds=f.seconds)
            time.sleep(f.seconds)  # nothing is measured, delivered or integrated meanwhile
            self.run0 += f.seconds  # wall clock: the world paused with it, the agents' clocks too
            self.epoch += f.seconds
        else:
            log.warning("supervisor: fault: killing the supervisor (SIGKILL) at t %.2f s", t)
            self.rec.event("fault", t=t, action="kill_supervisor")
            self.rec.close()  # the log up to here survives
            os.kill(os.getpid(), signal.SIGKILL)

    def _faults_and_liveliness(self, t: float) -> None:
        while self.schedule and self.schedule[0][0] <= t + 1e-9:
            _, kind, f = self.schedule.pop(0)
            self._apply_fault(kind, f, t)
        present = self.live.watch()
        for i in sorted((set(self.ids) - present) - self.down):  # gone without a schedule: down until back
            self._lost(i, t)
        for i in sorted(self.down & present):  # back: restarted (wall clock), or by its container's policy
            self._bring_up(i, t, "restart_agent" if i in self.restarting else "agent_back")

    # -- messages ----------------------------------------------------------------------------------

    def _handle(self, item, t: float, n: int) -> tuple[str, int]:
        """A plan (carried along the graph) or a control (applied now); returns what it was."""
        key, data = item
        sender = self.keys.parse_id(key)
        if "/plan/" in key:
            self._carry(sender, data, t)
            return "plan", sender
        try:
            c = decode_control(data)
        except MessageError as exc:
            self.stats["rejected"] += 1
            log.warning("supervisor: control of agent %d rejected: %s", sender, exc)
            return "bad", sender
        if sender in self.down:  # the last word of a killed process: its vehicle stays without thrust
            return "late", sender
        ps = self.spec[sender]
        if c.source == SUPERVISOR_LOST:  # unasked: the agent's safe stop on our silence; not an answer
            self.u[sender] = np.clip(np.asarray(c.u), ps.u_lower, ps.u_upper)
            self.rec.event("control", t=t, id=sender, u=list(c.u), source=c.source, solve_ms=0.0, cost=None,
                           late=False)
            return "unasked", sender
        if sender in self.rejoining:  # a restarted agent's first control: it has rejoined
            record = self.rejoining.pop(sender)
            record["rejoin_s"] = t - record["t"]
        late = (n - c.step) * self.cfg.h > ps.T + 1e-9  # past the agent's next sampling instant
        self.deadline_misses += late
        self.u[sender] = np.clip(np.asarray(c.u), ps.u_lower, ps.u_upper)
        self.solve_ms.append(c.solve_ms)
        self.codec_err.append(c.codec_error)
        self.sources.append(c.source)
        self.offset_err.append(c.offset_estimate - (ps.clock.at(c.step * self.cfg.h) - c.step * self.cfg.h))
        self.rec.event("control", t=t, id=sender, u=list(c.u), source=c.source, solve_ms=c.solve_ms,
                       cost=None if math.isnan(c.cost) else c.cost, late=bool(late))
        return "control", sender

    def _carry(self, sender: int, data: bytes, t: float) -> None:
        """A plan along every edge from its sender: a delay and fate per directed link [5.23]."""
        self.stats["sent"] += 1
        try:  # validated here too: a malformed packet is counted, never carried
            pkt = decode_packet(data)
        except PacketError as exc:
            self.stats["rejected"] += 1
            log.warning("supervisor: packet of agent %d rejected: %s", sender, exc)
            return
        plans = 1 + (pkt.relay is not None)
        for dst in self.cfg.receivers.get(sender, []):
            link = (sender, dst)
            fate, delay = self.cfg.links[link].sample(self.link_rng[link], t, self.link_state[link])
            self.stats[str(fate)] += 1
            self.rec.event("packet", t=t, src=sender, dst=dst, fate=str(fate), delay=delay, bytes=len(data),
                           plans=plans, np=pkt.plan.np, n=pkt.plan.n)
            if fate is Fate.delivered:
                self.delays.append(delay)
                self.seq += 1
                heapq.heappush(self.pending, (t + delay, sender, self.seq, dst, data))  # ties: by sender

    def _release(self, t: float) -> None:
        """Deliveries due by t, in order of release time."""
        while self.pending and self.pending[0][0] <= t + 1e-12:
            _, _, _, dst, data = heapq.heappop(self.pending)
            if dst in self.down:
                self.stats["lost_down"] += 1
                continue
            self.deliver[dst].put(data)
            self.announced[dst] += 1

    def _ask(self, due: list[int], t: float, n: int) -> None:
        """Measurements to the agents due; in lockstep, wait until each has sent its plan and control."""
        for i in due:
            y = self.x[i] + self.noise_rng[i].normal(0.0, 1.0, self.x[i].size) * self.spec[i].noise
            # wall: nothing is announced; the agent takes whatever has arrived
            self.measure[i].put(encode_measurement(Measurement(
                step=n, t_ref=t, x=tuple(y), n_deliveries=0 if self.wall else self.announced[i])))
            self.announced[i] = 0
        if self.wall:
            return
        waiting = {("plan", i) for i in due} | {("control", i) for i in due}
        asked = time.monotonic()
        while waiting:
            item = self.inbox.get(timeout=0.2)
            if item is not None:
                waiting.discard(self._handle(item, t, n))
                continue
            for i in sorted({i for _, i in waiting} - self.live.watch()):  # died while solving
                self._lost(i, t)
                waiting -= {("plan", i), ("control", i)}
            if waiting and time.monotonic() - asked > ANSWER_TIMEOUT_S:
                raise RuntimeError(f"supervisor: no answer from agents {sorted({i for _, i in waiting})} "
                                   f"at t = {t:.2f} s")

    # -- the run -----------------------------------------------------------------------------------

    def _check(self) -> None:
        """True distances against R_min and the constrained states against their boxes."""
        pos = [self.x[i][:2] for i in self.ids]
        for a in range(len(pos)):
            for b in range(a + 1, len(pos)):
                d = float(np.linalg.norm(pos[a] - pos[b]))
                self.min_sep = min(self.min_sep, d)
                self.collisions += d < self.cfg.r_min
        for i in self.ids:
            ps, rows = self.spec[i], list(self.spec[i].constrained)
            xi = self.x[i][rows]
            if np.any(xi < ps.x_lower[rows] - 1e-6) or np.any(xi > ps.x_upper[rows] + 1e-6):
                self.violations += 1

    def _progress(self, t: float) -> None:
        lost = self.stats["lost_threshold"] + self.stats["lost_random"] + self.stats["lost_link"]
        log.info(PROGRESS_FORMAT, t, self.cfg.duration, t / (time.perf_counter() - self.run0), self.min_sep, lost,
                 lost + self.stats["delivered"])

    def run(self) -> dict:
        cfg, wall0 = self.cfg, time.perf_counter()
        self.live.wait(set(self.ids), True, READY_TIMEOUT_S, "ready handshake")
        log.info("supervisor: %d agents ready, running %.1f s (%s clock)", len(self.ids), cfg.duration, cfg.clock)
        self.rec.event("start", ids=self.ids, pid=os.getpid())
        n_steps = round(cfg.duration / cfg.h)
        progress_every = round(PROGRESS_EVERY_S / cfg.h)
        beacon_every = round(BEACON_EVERY_S / cfg.h)
        self.run0, self.epoch = time.perf_counter(), time.time()
        for n in range(n_steps + 1):
            t = n * cfg.h
            if self.wall:  # pace simulated time to the wall clock, then take whatever has arrived
                ahead = self.run0 + t / cfg.rtf - time.perf_counter()
                if ahead > 0:
                    time.sleep(ahead)
                for item in self.inbox.drain():
                    self._handle(item, t, n)
                if n % beacon_every == 0:  # lockstep needs none: each measurement is its agent's beacon
                    self.beacon.put(encode_beacon(Beacon(seq=n // beacon_every, t_ref=t, epoch=self.epoch,
                                                         rtf=cfg.rtf)))
            if n and n % progress_every == 0:
                self._progress(t)
            self._faults_and_liveliness(t)
            self._release(t)
            due = [i for i in self.ids if self.spec[i].sample_step(self.next_k[i], cfg.h) <= n]
            for i in due:
                self.next_k[i] += 1
            due = [i for i in due if i not in self.down]
            if due and n < n_steps:
                self._ask(due, t, n)
            if n % cfg.record_every == 0:
                self.rec.event("state", t=t, x={str(i): self.x[i].tolist() for i in self.ids})
            self._check()
            if n < n_steps:
                for i in self.ids:
                    self.x[i] = self.spec[i].plant.step(self.x[i], self.u[i])
        t_end = n_steps * cfg.h
        self._progress(t_end)  # the end, for the progress bar
        for i in self.ids:
            self.measure[i].put(encode_measurement(Measurement(step=n_steps, t_ref=t_end, x=tuple(self.x[i]),
                                                               n_deliveries=0, stop=True)))
        self.inbox.close()
        self.rec.event("stop", t=t_end)
        self.rec.close()
        return self._core(t_end, time.perf_counter() - wall0)

    def _core(self, sim_s: float, wall_s: float) -> dict:
        pct = lambda v, q: float(np.percentile(v, q)) if len(v) else None  # noqa: E731
        d, s = self.delays, self.solve_ms
        return {
            "sim_time_s": sim_s, "wall_time_s": wall_s, "min_separation": self.min_sep, "r_min": self.cfg.r_min,
            "collisions": int(self.collisions), "constraint_violations": int(self.violations),
            "packets": self.stats,
            "delay_s": {"p50": pct(d, 50), "p95": pct(d, 95), "max": max(d) if d else None},
            "solve_ms": {"p50": pct(s, 50), "p95": pct(s, 95), "max": max(s) if s else None},
            "solver_failures": int(sum(src != "optimal" for src in self.sources)), "solves": len(self.sources),
            "codec_max_error": max(self.codec_err) if self.codec_err else None,
            "clock_offset_error_max": float(np.max(np.abs(self.offset_err))) if self.offset_err else None,
            "deadline_misses": int(self.deadline_misses),
            "faults": self.fault_log,
        }


def main(cfg: SupervisorConfig) -> dict:
    """Run the supervisor of ``cfg``; the counters of its summary."""
    with open_session(connector(cfg.endpoint) if cfg.through_router else listener(cfg.endpoint)) as session:
        return Supervisor(cfg, session).run()
