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
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bus.keys import RunKeys
from bus.messages import Measurement, MessageError, decode_control, encode_measurement
from bus.packet import PacketError, decode_packet
from bus.session import Inbox, listener, open_session, publisher
from supervisor.network.link_model import Fate, LinkModel
from supervisor.recorder import Recorder

log = logging.getLogger("dnmpc.supervisor")

READY_TIMEOUT_S = 60.0
ANSWER_TIMEOUT_S = 30.0
PROGRESS_EVERY_S = 5.0  # simulated seconds between progress lines
# The progress line; `dnmpc up` parses it into its progress bar (supervisor/launcher.py).
PROGRESS_FORMAT = "progress t %.2f / %.2f s  real-time factor %.2f  min separation %.2f  packets lost %d / %d"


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
    clock_offset: float = 0.0  # local = (1 + drift) reference + offset
    clock_drift: float = 0.0

    def local_time(self, t: float) -> float:
        return (1.0 + self.clock_drift) * t + self.clock_offset

    def sample_step(self, k: int, h: float) -> int:
        """The plant step nearest the reference time at which this agent's clock reads k T."""
        return round((k * self.T - self.clock_offset) / (1.0 + self.clock_drift) / h)

    def first_sample(self) -> int:
        """The first k whose instant is not before the run's start."""
        return math.ceil(self.clock_offset / self.T - 1e-9)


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


def main(cfg: SupervisorConfig) -> dict:
    keys = RunKeys(cfg.run)
    rng = np.random.default_rng(cfg.seed)
    rec = Recorder(cfg.out / "events.jsonl")
    ids = [p.id for p in cfg.plants]
    next_k = {p.id: p.first_sample() for p in cfg.plants}  # each agent samples on its own clock
    x = {p.id: np.asarray(p.x0, dtype=float) for p in cfg.plants}
    u = {p.id: np.clip(np.zeros(p.u_lower.size), p.u_lower, p.u_upper) for p in cfg.plants}
    spec = {p.id: p for p in cfg.plants}
    stats = {"sent": 0, "delivered": 0, "lost_threshold": 0, "lost_random": 0, "lost_link": 0, "rejected": 0}
    delays, solve_ms, codec_err, sources, offset_err = [], [], [], [], []
    deadline_misses = 0
    wall = cfg.clock == "wall"
    min_sep, collisions, violations = math.inf, 0, 0
    pending: list[tuple[float, int, int, bytes]] = []
    link_state = {k: {} for k in cfg.links}  # burst-loss state of every link
    seq = 0
    wall0 = time.perf_counter()
    n_steps = round(cfg.duration / cfg.h)
    with open_session(listener(cfg.endpoint)) as session:
        inbox = Inbox(session, keys.plans(), keys.controls())
        measure = {i: publisher(session, keys.measure(i)) for i in ids}
        deliver = {i: publisher(session, keys.deliver(i)) for i in ids}
        alive = session.liveliness().declare_subscriber(keys.alive_all(), history=True)
        ready, deadline = set(), time.monotonic() + READY_TIMEOUT_S
        while len(ready) < len(ids):  # ready handshake: every agent's liveliness token
            sample = alive.try_recv()
            if sample is None:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"supervisor: agents {sorted(set(ids) - ready)} not ready "
                                       f"within {READY_TIMEOUT_S:.0f} s")
                time.sleep(0.01)
                continue
            if str(sample.kind) == "SampleKind.PUT" and "/alive/agent/" in str(sample.key_expr):
                ready.add(keys.parse_id(str(sample.key_expr)))
        log.info("supervisor: %d agents ready, running %.1f s (%s clock)", len(ids), cfg.duration, cfg.clock)
        rec.event("start", ids=ids, pid=os.getpid())
        announced = {i: 0 for i in ids}
        progress_every = round(PROGRESS_EVERY_S / cfg.h)
        run0 = time.perf_counter()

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
                    fate, delay = cfg.links[(sender, dst)].sample(rng, t, link_state[(sender, dst)])
                    stats[str(fate)] += 1
                    rec.event("packet", t=t, src=sender, dst=dst, fate=str(fate), delay=delay, bytes=len(data),
                              plans=plans, np=pkt.plan.np, n=pkt.plan.n)
                    if fate is Fate.delivered:
                        delays.append(delay)
                        seq += 1
                        heapq.heappush(pending, (t + delay, seq, dst, data))
                return "plan", sender
            try:
                c = decode_control(data)
            except MessageError as exc:
                stats["rejected"] += 1
                log.warning("supervisor: control of agent %d rejected: %s", sender, exc)
                return "bad", sender
            ps = spec[sender]
            late = (n - c.step) * cfg.h > ps.T + 1e-9  # past the agent's next sampling instant
            deadline_misses += late
            u[sender] = np.clip(np.asarray(c.u), ps.u_lower, ps.u_upper)
            solve_ms.append(c.solve_ms)
            codec_err.append(c.codec_error)
            sources.append(c.source)
            offset_err.append(c.offset_estimate - (ps.local_time(c.step * cfg.h) - c.step * cfg.h))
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
            while pending and pending[0][0] <= t + 1e-12:
                _, _, dst, data = heapq.heappop(pending)
                deliver[dst].put(data)
                announced[dst] += 1
            due = [i for i in ids if spec[i].sample_step(next_k[i], cfg.h) <= n]
            for i in due:
                next_k[i] += 1
            if due and n < n_steps:
                waiting = {("plan", i) for i in due} | {("control", i) for i in due}
                for i in due:
                    # wall: nothing is announced; the agent takes whatever has arrived
                    y = x[i] + rng.normal(0.0, 1.0, x[i].size) * spec[i].noise  # noisy measurement
                    measure[i].put(encode_measurement(Measurement(step=n, t_ref=t, x=tuple(y),
                                                                  n_deliveries=0 if wall else announced[i],
                                                                  local_time=spec[i].local_time(t))))
                    announced[i] = 0
                while not wall and waiting:  # lockstep: every due agent answers before time moves
                    item = inbox.get(timeout=ANSWER_TIMEOUT_S)
                    if item is None:
                        raise RuntimeError(f"supervisor: no answer from agents "
                                           f"{sorted({i for _, i in waiting})} at t = {t:.2f} s")
                    waiting.discard(handle(item, t, n))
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
    }
