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
from supervisor.network.link_model import Fate, LinkModel
from supervisor.recorder import Recorder

log = logging.getLogger("dnmpc.supervisor")

READY_TIMEOUT_S = 60.0
ANSWER_TIMEOUT_S = 30.0
PROGRESS_EVERY_S = 5.0  # simulated seconds between progress lines
BEACON_EVERY_S = 0.1  # wall mode: reference seconds between clock beacons
# The progress line; `dnmpc up` parses it into its progress bar (supervisor/launcher.py).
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


def main(cfg: SupervisorConfig) -> dict:
    keys = RunKeys(cfg.run)
    # One random stream per link and per agent's measurement noise: the plans of one step arrive in
    # whatever order the agents finish, and a shared stream would hand out delays by that race.
    link_rng = {(a, b): np.random.default_rng([cfg.seed, 1, a, b]) for a, b in cfg.links}
    noise_rng = {p.id: np.random.default_rng([cfg.seed, 2, p.id]) for p in cfg.plants}
    rec = Recorder(cfg.out / "events.jsonl")
    ids = [p.id for p in cfg.plants]
    next_k = {p.id: p.first_sample() for p in cfg.plants}  # each agent samples on its own clock
    x = {p.id: np.asarray(p.x0, dtype=float) for p in cfg.plants}
    u = {p.id: np.clip(np.zeros(p.u_lower.size), p.u_lower, p.u_upper) for p in cfg.plants}
    spec = {p.id: p for p in cfg.plants}
    stats = {"sent": 0, "delivered": 0, "lost_threshold": 0, "lost_random": 0, "lost_link": 0, "rejected": 0,
             "lost_down": 0}  # lost_down: due while the receiving agent was down
    delays, solve_ms, codec_err, sources, offset_err = [], [], [], [], []
    deadline_misses = 0
    wall = cfg.clock == "wall"
    min_sep, collisions, violations = math.inf, 0, 0
    pending: list[tuple[float, int, int, int, bytes]] = []  # (release, sender, seq, receiver, packet)
    link_state = {k: {} for k in cfg.links}  # burst-loss state of every link
    seq = 0
    wall0 = time.perf_counter()
    n_steps = round(cfg.duration / cfg.h)
    with open_session(connector(cfg.endpoint) if cfg.through_router else listener(cfg.endpoint)) as session:
        inbox = Inbox(session, keys.plans(), keys.controls())
        measure = {i: publisher(session, keys.measure(i)) for i in ids}
        deliver = {i: publisher(session, keys.deliver(i)) for i in ids}
        beacon = publisher(session, keys.clock())
        alive = session.liveliness().declare_subscriber(keys.alive_all(), history=True)
        present: set[int] = set()  # agents whose liveliness token is up

        def watch() -> None:
            """Take the liveliness changes that have arrived."""
            while (sample := alive.try_recv()) is not None:
                if "/alive/agent/" in str(sample.key_expr):
                    i = keys.parse_id(str(sample.key_expr))
                    (present.add if str(sample.kind) == "SampleKind.PUT" else present.discard)(i)

        def await_liveliness(want: set[int], up: bool, timeout: float, what: str) -> None:
            deadline = time.monotonic() + timeout
            while (want - present) if up else (want & present):
                if time.monotonic() > deadline:
                    raise RuntimeError(f"supervisor: {what}: agents {sorted(want - present if up else want & present)}"
                                       f" not {'up' if up else 'gone'} within {timeout:.0f} s")
                time.sleep(0.01)
                watch()

        await_liveliness(set(ids), True, READY_TIMEOUT_S, "ready handshake")
        log.info("supervisor: %d agents ready, running %.1f s (%s clock)", len(ids), cfg.duration, cfg.clock)
        rec.event("start", ids=ids, pid=os.getpid())
        announced = {i: 0 for i in ids}
        down: set[int] = set()
        fault_log: list[dict] = []
        rejoining: dict[int, dict] = {}  # restarted agents until their first control: their fault record
        restarting: set[int] = set()  # scheduled restarts not yet up (wall clock)
        schedule = sorted([(f.t, "kill", f) for f in cfg.faults if f.action == "kill_agent"]
                          + [(f.restart_at, "restart", f) for f in cfg.faults
                             if f.action == "kill_agent" and f.restart_at is not None]
                          + [(f.t, f.action, f) for f in cfg.faults if f.action != "kill_agent"],
                          key=lambda e: e[0])

        def safe_input(i: int) -> np.ndarray:  # a vehicle without its controller: thrust off (D12)
            return np.clip(np.zeros(spec[i].u_lower.size), spec[i].u_lower, spec[i].u_upper)

        def take_down(i: int, t: float, record: dict) -> None:
            down.add(i)
            u[i] = safe_input(i)
            announced[i] = 0
            rejoining.pop(i, None)
            fault_log.append(record)
            rec.event("fault", **record)

        def bring_up(i: int, t: float, action: str) -> None:
            down.discard(i)
            restarting.discard(i)
            announced[i] = 0  # it takes only what is delivered from now on
            record = {"t": t, "action": action, "id": i, "rejoin_s": None}  # rejoin_s: at its first control
            rejoining[i] = record
            fault_log.append(record)
            rec.event("fault", t=t, action=action, id=i)

        def apply_fault(kind: str, f, t: float) -> None:
            nonlocal run0, epoch
            if kind in ("kill", "restart"):
                log.info(FAULT_FORMAT, kind, f.id, t)  # `dnmpc up` does it
                if kind == "kill":
                    if not wall:
                        await_liveliness({f.id}, False, FAULT_TIMEOUT_S, f"fault kill agent {f.id} (needs `dnmpc up`)")
                    take_down(f.id, t, {"t": t, "action": "kill_agent", "id": f.id})
                    return
                restarting.add(f.id)
                if not wall:  # lockstep: simulated time waits for the new process; wall: up when it is
                    await_liveliness({f.id}, True, READY_TIMEOUT_S, f"fault restart agent {f.id}")
                    bring_up(f.id, t, "restart_agent")
            elif kind == "stall_supervisor":
                log.warning("supervisor: fault: stalling %.1f s (wall) at t %.2f s", f.seconds, t)
                fault_log.append({"t": t, "action": "stall_supervisor", "seconds": f.seconds})
                rec.event("fault", t=t, action="stall_supervisor", seconds=f.seconds)
                time.sleep(f.seconds)  # nothing is measured, delivered or integrated meanwhile
                run0 += f.seconds  # wall clock: the world paused with it, the agents' clocks too
                epoch += f.seconds
            else:
                log.warning("supervisor: fault: killing the supervisor (SIGKILL) at t %.2f s", t)
                rec.event("fault", t=t, action="kill_supervisor")
                rec.close()  # the log up to here survives
                os.kill(os.getpid(), signal.SIGKILL)
        progress_every = round(PROGRESS_EVERY_S / cfg.h)
        run0 = time.perf_counter()
        epoch = time.time()  # wall clock at reference time 0: what the agents' clocks run on (wall mode)
        beacon_every = round(BEACON_EVERY_S / cfg.h)

        def progress(t: float) -> None:
            lost = stats["lost_threshold"] + stats["lost_random"] + stats["lost_link"]
            log.info(PROGRESS_FORMAT, t, cfg.duration, t / (time.perf_counter() - run0), min_sep, lost,
                     lost + stats["delivered"])

        def handle(item, t: float, n: int) -> tuple[str, int]:
            """A plan (carried along the graph) or a control (applied now); returns what it was."""
            nonlocal seq, deadline_misses
            key, data = item
            sender = keys.parse_id(key)
            if "/plan/" in key:
                stats["sent"] += 1
                try:  # validated here too: a malformed packet is counted, never carried
                    pkt = decode_packet(data)
                except PacketError as exc:
                    stats["rejected"] += 1
                    log.warning("supervisor: packet of agent %d rejected: %s", sender, exc)
                    return "plan", sender
                plans = 1 + (pkt.relay is not None)
                for dst in cfg.receivers.get(sender, []):
                    fate, delay = cfg.links[(sender, dst)].sample(link_rng[(sender, dst)], t,
                                                                  link_state[(sender, dst)])
                    stats[str(fate)] += 1
                    rec.event("packet", t=t, src=sender, dst=dst, fate=str(fate), delay=delay, bytes=len(data),
                              plans=plans, np=pkt.plan.np, n=pkt.plan.n)
                    if fate is Fate.delivered:
                        delays.append(delay)
                        seq += 1
                        heapq.heappush(pending, (t + delay, sender, seq, dst, data))  # ties: by sender
                return "plan", sender
            try:
                c = decode_control(data)
            except MessageError as exc:
                stats["rejected"] += 1
                log.warning("supervisor: control of agent %d rejected: %s", sender, exc)
                return "bad", sender
            if sender in down:  # the last word of a killed process: its vehicle stays without thrust
                return "late", sender
            ps = spec[sender]
            if c.source == SUPERVISOR_LOST:  # unasked: the agent's safe stop on our silence; not an answer
                u[sender] = np.clip(np.asarray(c.u), ps.u_lower, ps.u_upper)
                rec.event("control", t=t, id=sender, u=list(c.u), source=c.source, solve_ms=0.0, cost=None,
                          late=False)
                return "unasked", sender
            if sender in rejoining:  # a restarted agent's first control: it has rejoined
                record = rejoining.pop(sender)
                record["rejoin_s"] = t - record["t"]
            late = (n - c.step) * cfg.h > ps.T + 1e-9  # past the agent's next sampling instant
            deadline_misses += late
            u[sender] = np.clip(np.asarray(c.u), ps.u_lower, ps.u_upper)
            solve_ms.append(c.solve_ms)
            codec_err.append(c.codec_error)
            sources.append(c.source)
            offset_err.append(c.offset_estimate - (ps.clock.at(c.step * cfg.h) - c.step * cfg.h))
            rec.event("control", t=t, id=sender, u=list(c.u), source=c.source, solve_ms=c.solve_ms,
                      cost=None if math.isnan(c.cost) else c.cost, late=bool(late))
            return "control", sender

        for n in range(n_steps + 1):
            t = n * cfg.h
            if wall:  # pace simulated time to the wall clock, then take whatever has arrived
                ahead = run0 + t / cfg.rtf - time.perf_counter()
                if ahead > 0:
                    time.sleep(ahead)
                for item in inbox.drain():
                    handle(item, t, n)
            if n and n % progress_every == 0:
                progress(t)
            if wall and n % beacon_every == 0:  # lockstep needs none: each measurement is its agent's beacon
                beacon.put(encode_beacon(Beacon(seq=n // beacon_every, t_ref=t, epoch=epoch, rtf=cfg.rtf)))
            while schedule and schedule[0][0] <= t + 1e-9:
                _, kind, f = schedule.pop(0)
                apply_fault(kind, f, t)
            watch()
            for i in sorted((set(ids) - present) - down):  # gone without a schedule: down until it returns
                log.warning("supervisor: agent %d lost (liveliness) at t %.2f s", i, t)
                take_down(i, t, {"t": t, "action": "agent_lost", "id": i})
            for i in sorted(down & present):  # back: restarted (wall clock), or by its container's policy
                bring_up(i, t, "restart_agent" if i in restarting else "agent_back")
            while pending and pending[0][0] <= t + 1e-12:
                _, _, _, dst, data = heapq.heappop(pending)
                if dst in down:
                    stats["lost_down"] += 1
                    continue
                deliver[dst].put(data)
                announced[dst] += 1
            due = [i for i in ids if spec[i].sample_step(next_k[i], cfg.h) <= n]
            for i in due:
                next_k[i] += 1
            due = [i for i in due if i not in down]
            if due and n < n_steps:
                waiting = {("plan", i) for i in due} | {("control", i) for i in due}
                for i in due:
                    # wall: nothing is announced; the agent takes whatever has arrived
                    y = x[i] + noise_rng[i].normal(0.0, 1.0, x[i].size) * spec[i].noise  # noisy measurement
                    measure[i].put(encode_measurement(Measurement(step=n, t_ref=t, x=tuple(y),
                                                                  n_deliveries=0 if wall else announced[i])))
                    announced[i] = 0
                asked = time.monotonic()
                while not wall and waiting:  # lockstep: every due agent answers before time moves
                    item = inbox.get(timeout=0.2)
                    if item is not None:
                        waiting.discard(handle(item, t, n))
                        continue
                    watch()
                    for i in sorted({i for _, i in waiting} - present):  # died while solving
                        log.warning("supervisor: agent %d lost (liveliness) at t %.2f s", i, t)
                        take_down(i, t, {"t": t, "action": "agent_lost", "id": i})
                        waiting -= {("plan", i), ("control", i)}
                    if waiting and time.monotonic() - asked > ANSWER_TIMEOUT_S:
                        raise RuntimeError(f"supervisor: no answer from agents "
                                           f"{sorted({i for _, i in waiting})} at t = {t:.2f} s")
            if n % cfg.record_every == 0:
                rec.event("state", t=t, x={str(i): x[i].tolist() for i in ids})
            pos = [x[i][:2] for i in ids]
            for a in range(len(ids)):
                for b in range(a + 1, len(ids)):
                    d = float(np.linalg.norm(pos[a] - pos[b]))
                    min_sep = min(min_sep, d)
                    collisions += d < cfg.r_min
            for i in ids:
                ps = spec[i]
                rows = list(ps.constrained)
                if np.any(x[i][rows] < ps.x_lower[rows] - 1e-6) or np.any(x[i][rows] > ps.x_upper[rows] + 1e-6):
                    violations += 1
            if n < n_steps:
                for i in ids:
                    x[i] = spec[i].plant.step(x[i], u[i])
        progress(n_steps * cfg.h)  # the end, for the progress bar
        for i in ids:
            measure[i].put(encode_measurement(Measurement(step=n_steps, t_ref=n_steps * cfg.h, x=tuple(x[i]),
                                                          n_deliveries=0, stop=True)))
        inbox.close()
    rec.event("stop", t=n_steps * cfg.h)
    rec.close()
    wall_s = time.perf_counter() - wall0
    pct = lambda v, q: float(np.percentile(v, q)) if len(v) else None  # noqa: E731
    return {
        "sim_time_s": n_steps * cfg.h, "wall_time_s": wall_s, "min_separation": min_sep, "r_min": cfg.r_min,
        "collisions": int(collisions), "constraint_violations": int(violations), "packets": stats,
        "delay_s": {"p50": pct(delays, 50), "p95": pct(delays, 95), "max": max(delays) if delays else None},
        "solve_ms": {"p50": pct(solve_ms, 50), "p95": pct(solve_ms, 95), "max": max(solve_ms) if solve_ms else None},
        "solver_failures": int(sum(s != "optimal" for s in sources)), "solves": len(sources),
        "codec_max_error": max(codec_err) if codec_err else None,
        "clock_offset_error_max": float(np.max(np.abs(offset_err))) if offset_err else None,
        "deadline_misses": int(deadline_misses),
        "faults": fault_log,
    }
