"""The supervisor's run loop: reference clock, plants, network emulator and faults, one step at a time.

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

import gc
import logging
import math
import os
import time

from bus import events
from bus.keys import RunKeys
from bus.messages import Beacon, encode_beacon
from bus.phases import Phases, peak_rss_mb
from bus.session import Tls, connector, listener, open_session
from bus.transport import Transport, ZenohTransport
from supervisor.reports.event_table import write_event_table
from supervisor.reports.summary import write_summary
from supervisor.runtime.boundary import Boundary
from supervisor.runtime.config import SupervisorConfig
from supervisor.runtime.controls import Controls, spread
from supervisor.runtime.exchange import Exchange
from supervisor.runtime.faults import READY_TIMEOUT_S, Faults
from supervisor.runtime.liveliness import Liveliness
from supervisor.runtime.network.emulator import Emulator
from supervisor.runtime.network.real_links import CutLog
from supervisor.runtime.plant import Plants
from supervisor.runtime.recorder import Recorder
from supervisor.runtime.requests import FaultRequests

log = logging.getLogger("dnmpc.supervisor")

PROGRESS_EVERY_S = 5.0  # simulated seconds between progress lines
BEACON_EVERY_S = 0.1  # wall mode: reference seconds between clock beacons


class Supervisor:
    """One run: the clock and the transport around the plants, the emulator and the faults."""

    def __init__(self, cfg: SupervisorConfig, transport: Transport, key: bytes | None = None):
        self.cfg = cfg
        self.keys = keys = RunKeys(cfg.run)
        self.ids = [p.id for p in cfg.plants]
        self.boundary = Boundary(keys, self.ids, key)  # every frame opened or sealed under the run's key
        self.wall = cfg.clock == "wall"
        self.rec = Recorder(cfg.out / "events.jsonl")
        self.plants = Plants(cfg.plants, cfg.seed, cfg.r_min)
        self.net = Emulator(cfg.receivers, cfg.links, cfg.seed, self.rec, tagged=self.boundary.authenticated)
        self.next_k = {p.id: p.first_sample() for p in cfg.plants}  # each agent samples on its own clock
        self.due_at = {p.id: p.sample_step(self.next_k[p.id], cfg.h) for p in cfg.plants}  # its fine step
        self.beacon = transport.publisher(keys.clock())
        self.live = Liveliness(transport, keys, set(self.ids), self.boundary.rejections)
        self.faults = Faults(cfg.faults, self.rec, self.live, self.wall, self._take_down, self._bring_up,
                             CutLog(cfg.real_links, self.net.stats))
        self.requests = FaultRequests(transport, keys, self.boundary, self.ids, self.net.links)  # the view's
        self.controls = Controls(cfg, self.plants, self.faults, self.rec, self.boundary)
        self.exchange = Exchange(transport, keys, self.ids, self.wall, self.boundary, self.plants, self.net,
                                 self.controls, self.faults, self.live)
        self.token = transport.token(keys.alive("supervisor"))  # agents watch it
        self.run0 = time.perf_counter()
        self.epoch = time.time()  # wall clock at reference time 0: what the agents' clocks run on (wall mode)
        self.cpu = Phases()  # this thread's loop against the transport's threads

    # -- faults (decisions D18) --------------------------------------------------------------------

    def _take_down(self, i: int, record: dict) -> None:
        self.plants.u[i] = self.plants.safe(i)
        self.exchange.announced[i] = 0
        self.controls.awaiting.pop(i, None)
        self.faults.take_down(i, record)

    def _bring_up(self, i: int, t: float, action: str, **mark) -> None:
        self.exchange.announced[i] = 0  # it takes only what is delivered from now on
        self.faults.bring_up(i, t, action, **mark)

    def _requested(self, t: float) -> float:
        """Live fault requests, carried out now as a scheduled fault would be, their records saying
        requested; the wall seconds stalled."""
        stalled = 0.0
        for r in self.requests.take(self.faults.down):
            log.warning("supervisor: fault requested: %s at t %.2f s", r, t)
            if r.action in ("cut_link", "partition"):
                links = [(r.id, r.to)] if r.action == "cut_link" else [ln for ln in self.net.links if r.id in ln]
                self.net.cut(links, t, t + r.seconds)
                where = ({"from": r.id, "to": r.to} if r.action == "cut_link"
                         else {"groups": [[r.id], [i for i in self.ids if i != r.id]]})
                self.faults.note({"t": t, "action": "link_down" if r.action == "cut_link" else "partition",
                                  "end": t + r.seconds, **where, "requested": True})
            else:  # the request has the id and seconds a scheduled fault has
                kind = {"kill_agent": "kill", "restart_agent": "restart"}.get(r.action, r.action)
                stalled += self.faults.apply(kind, r, t, requested=True)
        return stalled

    # -- the run -----------------------------------------------------------------------------------

    def _progress(self, t: float) -> None:
        lost, sep = self.net.lost(), self.plants.min_sep
        events.emit(events.Progress(t=t, total=self.cfg.duration, rtf=t / (time.perf_counter() - self.run0),
                                    min_separation=None if math.isinf(sep) else sep, lost=lost,
                                    packets=lost + self.net.stats["delivered"]))

    def _pace(self, t: float, n: int) -> None:
        """Wall clock: simulated time paced to the wall clock, whatever has arrived taken, beacons."""
        cfg = self.cfg
        ahead = self.run0 + t / cfg.rtf - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)
        self.exchange.drain(t, n)
        if n % round(BEACON_EVERY_S / cfg.h) == 0:  # lockstep needs none: each measurement is a beacon
            self.boundary.send(self.beacon, self.keys.clock(), encode_beacon(Beacon(
                seq=n // round(BEACON_EVERY_S / cfg.h), t_ref=t, epoch=self.epoch, rtf=cfg.rtf)))

    def _due(self, n: int) -> list[int]:
        """The agents whose sampling instant is fine step n (or passed), their next instants set."""
        due = [i for i in self.ids if self.due_at[i] <= n]
        for i in due:
            self.next_k[i] += 1
            self.due_at[i] = self.cfg.plants[self.ids.index(i)].sample_step(self.next_k[i], self.cfg.h)
        return [i for i in due if i not in self.faults.down]

    def _tick(self, n: int, n_steps: int) -> None:
        """Fine step n: beacons and arrivals (wall), faults, deliveries, the agents due, the plants."""
        cfg, t = self.cfg, n * self.cfg.h
        if self.wall:
            self._pace(t, n)
        if n and n % round(PROGRESS_EVERY_S / cfg.h) == 0:
            self._progress(t)
        stalled = self._requested(t) + self.faults.act(t, self.ids)
        self.run0 += stalled  # wall clock: the world paused with the supervisor, the agents' clocks too
        self.epoch += stalled
        self.exchange.deliver(t)
        due = self._due(n)
        if due and n < n_steps:
            self.exchange.ask(due, t, n)
        if n % cfg.record_every == 0:
            self.rec.event("state", t=t, x={str(i): self.plants.x[i].tolist() for i in self.ids})
        self.plants.check()
        if n < n_steps:
            self.plants.step()
        self.rec.flush()  # crash safety: every fine step's events are on disk before the next

    def run(self) -> dict:
        cfg, wall0 = self.cfg, time.perf_counter()
        self.live.wait(set(self.ids), True, READY_TIMEOUT_S, "ready handshake")
        log.info("supervisor: %d agents ready, running %.1f s (%s clock)", len(self.ids), cfg.duration, cfg.clock)
        self.rec.event("start", ids=self.ids, pid=os.getpid(), wall=time.time())  # wall: the loop's time
        n_steps = round(cfg.duration / cfg.h)
        gc.freeze()  # what start-up built lives to the end: the collector need not walk it every step
        self.run0, self.epoch = time.perf_counter(), time.time()
        self.cpu.start()
        for n in range(n_steps + 1):
            self._tick(n, n_steps)
        gc.unfreeze()  # an in-process run's caller goes on
        t_end = n_steps * cfg.h
        self._progress(t_end)  # the end, for the progress bar
        self.exchange.stop(n_steps, t_end)
        self.requests.close()
        self.live.close()
        self.token.undeclare()
        self.rec.event("stop", t=t_end, wall=time.time())
        self.rec.close()
        return self._core(t_end, time.perf_counter() - wall0)

    def _core(self, sim_s: float, wall_s: float) -> dict:
        d, p = self.net.delays, self.plants
        return {
            "sim_time_s": sim_s, "wall_time_s": wall_s, "min_separation": p.min_sep, "r_min": self.cfg.r_min,
            "collisions": int(p.collisions), "constraint_violations": int(p.violations),
            "packets": {**self.net.stats, "rejected": self.net.stats["rejected"] + self.controls.rejected},
            "delay_s": spread(d), **self.controls.core(), "faults": self.faults.log,
            "rejected": self.boundary.rejected(), "authenticated": self.boundary.authenticated,
            "network_real": self.faults.cuts.summary(),
        }


def main(cfg: SupervisorConfig, key: bytes | None = None, tls: Tls | None = None) -> int:
    """Run the supervisor of ``cfg`` and write the run's summary; the exit code. Messages are sealed and
    opened under ``key`` (None: an --insecure run)."""
    (cfg.out / "summary.json").unlink(missing_ok=True)  # a run directory used before: never its old summary
    make = connector if cfg.through_router else listener
    with open_session(make(cfg.endpoint, tls=tls, lease_ms=cfg.lease_ms)) as session:
        sup = Supervisor(cfg, ZenohTransport(session), key)
        core = sup.run()
        cpu = sup.cpu.seconds()
    s = write_summary(cfg.out, cfg.scenario, cfg.seed, cfg.clock, core,
                      [{"role": "supervisor", "id": 0, "pid": os.getpid()}])
    write_event_table(cfg.out)
    log.info("run %s: %.1f s simulated in %.1f s, min separation %.2f (R_min %s), collisions %d, packets %s",
             s.scenario, s.sim_time_s, s.wall_time_s, s.min_separation, s.r_min, s.collisions,
             s.packets.model_dump())
    events.emit(events.Done(id=0, counts={}, rss_mb=peak_rss_mb(), cpu_s=cpu))
    events.emit(events.Summary(path=str(cfg.out / "summary.json"), complete=True))
    return 0
