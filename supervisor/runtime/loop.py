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

import logging
import math
import os
import signal
import time

from bus.keys import RunKeys
from bus.messages import (
    SUPERVISOR_LOST,
    Beacon,
    Measurement,
    MessageError,
    decode_control,
    decode_fault_request,
    encode_beacon,
    encode_measurement,
)
from bus.session import Inbox, connector, listener, open_session, publisher
from supervisor.reports.event_table import write_event_table
from supervisor.reports.summary import write_summary
from supervisor.runtime.config import SupervisorConfig
from supervisor.runtime.counters import Counters, spread
from supervisor.runtime.faults import Faults
from supervisor.runtime.liveliness import Liveliness
from supervisor.runtime.network.emulator import Emulator
from supervisor.runtime.plant import Plants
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


class Supervisor:
    """One run: the clock and the transport around the plants, the emulator and the faults."""

    def __init__(self, cfg: SupervisorConfig, session):
        self.cfg = cfg
        self.keys = keys = RunKeys(cfg.run)
        self.ids = [p.id for p in cfg.plants]
        self.wall = cfg.clock == "wall"
        self.rec = Recorder(cfg.out / "events.jsonl")
        self.plants = Plants(cfg.plants, cfg.seed, cfg.r_min)
        self.net = Emulator(cfg.receivers, cfg.links, cfg.seed, self.rec)
        self.faults = Faults(cfg.faults, self.rec)
        self.counters = Counters()
        self.next_k = {p.id: p.first_sample() for p in cfg.plants}  # each agent samples on its own clock
        self.announced = {i: 0 for i in self.ids}  # deliveries published since the agent's last measurement
        self.inbox = Inbox(session, keys.plans(), keys.controls())
        self.requests = Inbox(session, keys.fault_requests())  # live faults (the view's buttons)
        self.measure = {i: publisher(session, keys.measure(i)) for i in self.ids}
        self.deliver = {i: publisher(session, keys.deliver(i)) for i in self.ids}
        self.beacon = publisher(session, keys.clock())
        self.live = Liveliness(session, keys)
        self.run0 = time.perf_counter()
        self.epoch = time.time()  # wall clock at reference time 0: what the agents' clocks run on (wall mode)

    # -- faults (decisions D18) --------------------------------------------------------------------

    def _take_down(self, i: int, record: dict) -> None:
        self.plants.u[i] = self.plants.safe(i)
        self.announced[i] = 0
        self.faults.take_down(i, record)

    def _bring_up(self, i: int, t: float, action: str, **mark) -> None:
        self.announced[i] = 0  # it takes only what is delivered from now on
        self.faults.bring_up(i, t, action, **mark)

    def _lost(self, i: int, t: float) -> None:
        log.warning("supervisor: agent %d lost (liveliness) at t %.2f s", i, t)
        self._take_down(i, {"t": t, "action": "agent_lost", "id": i})

    def _apply_fault(self, kind: str, f, t: float, requested: bool = False) -> None:
        mark = {"requested": True} if requested else {}  # a live request's record says so
        if kind in ("kill", "restart"):
            log.info(FAULT_FORMAT, kind, f.id, t)  # `dnmpc up` does it
            if kind == "kill":
                if not self.wall:
                    self.live.wait({f.id}, False, FAULT_TIMEOUT_S, f"fault kill agent {f.id} (needs `dnmpc up`)")
                self._take_down(f.id, {"t": t, "action": "kill_agent", "id": f.id, **mark})
                return
            self.faults.restarting.add(f.id)
            if not self.wall:  # lockstep: simulated time waits for the new process; wall: up when it is
                self.live.wait({f.id}, True, READY_TIMEOUT_S, f"fault restart agent {f.id}")
                self._bring_up(f.id, t, "restart_agent", **mark)
        elif kind == "stall_supervisor":
            log.warning("supervisor: fault: stalling %.1f s (wall) at t %.2f s", f.seconds, t)
            self.faults.note({"t": t, "action": "stall_supervisor", "seconds": f.seconds, **mark})
            time.sleep(f.seconds)  # nothing is measured, delivered or integrated meanwhile
            self.run0 += f.seconds  # wall clock: the world paused with it, the agents' clocks too
            self.epoch += f.seconds
        else:
            log.warning("supervisor: fault: killing the supervisor (SIGKILL) at t %.2f s", t)
            self.rec.event("fault", t=t, action="kill_supervisor")
            self.rec.close()  # the log up to here survives
            os.kill(os.getpid(), signal.SIGKILL)

    def _refusal(self, r) -> str | None:
        """Why a live fault request cannot be carried out now, or None."""
        if r.action == "cut_link":
            return None if (r.id, r.to) in self.net.links else f"no link {r.id} -> {r.to}"
        if r.action != "stall_supervisor" and r.id not in self.ids:
            return f"no agent {r.id}"
        if r.action in ("kill_agent", "restart_agent") and (r.id in self.faults.down) == (r.action == "kill_agent"):
            return f"agent {r.id} is {'down' if r.id in self.faults.down else 'up'}"
        return None

    def _requested(self, t: float) -> None:
        """Live fault requests, applied now as a scheduled fault would be; their records say requested."""
        for _, data in self.requests.drain():
            try:
                r = decode_fault_request(data)
            except MessageError as exc:
                log.warning("supervisor: fault request rejected: %s", exc)
                continue
            if (why := self._refusal(r)) is not None:
                log.warning("supervisor: fault request %s refused: %s", r.action, why)
                continue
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
                self._apply_fault(kind, r, t, requested=True)

    def _faults_and_liveliness(self, t: float) -> None:
        self._requested(t)
        for kind, f in self.faults.due(t):
            self._apply_fault(kind, f, t)
        present, down = self.live.watch(), self.faults.down
        for i in sorted((set(self.ids) - present) - down):  # gone without a schedule: down until back
            self._lost(i, t)
        for i in sorted(down & present):  # back: restarted (wall clock), or by its container's policy
            self._bring_up(i, t, "restart_agent" if i in self.faults.restarting else "agent_back")

    # -- messages ----------------------------------------------------------------------------------

    def _handle(self, item, t: float, n: int) -> tuple[str, int]:
        """A plan (carried along the graph) or a control (applied now); returns what it was."""
        key, data = item
        sender = self.keys.parse_id(key)
        if "/plan/" in key:
            self.net.carry(sender, data, t)
            return "plan", sender
        try:
            c = decode_control(data)
        except MessageError as exc:
            self.net.stats["rejected"] += 1
            log.warning("supervisor: control of agent %d rejected: %s", sender, exc)
            return "bad", sender
        if sender in self.faults.down:  # the last word of a killed process: its vehicle stays without thrust
            return "late", sender
        self.plants.apply(sender, c.u)
        if c.source == SUPERVISOR_LOST:  # unasked: the agent's safe stop on our silence; not an answer
            self.rec.event("control", t=t, id=sender, u=list(c.u), source=c.source, solve_ms=0.0, cost=None,
                           late=False)
            return "unasked", sender
        self.faults.answered(sender, t)
        ps, h = self.cfg.plants[self.ids.index(sender)], self.cfg.h
        late = (n - c.step) * h > ps.T + 1e-9  # past the agent's next sampling instant
        self.counters.answer(c, late, c.offset_estimate - (ps.clock.at(c.step * h) - c.step * h))
        self.rec.event("control", t=t, id=sender, u=list(c.u), source=c.source, solve_ms=c.solve_ms,
                       cost=None if math.isnan(c.cost) else c.cost, late=bool(late), codec_error=c.codec_error)
        return "control", sender

    def _ask(self, due: list[int], t: float, n: int) -> None:
        """Measurements to the agents due; in lockstep, wait until each has sent its plan and control."""
        for i in due:
            # wall: nothing is announced; the agent takes whatever has arrived
            self.measure[i].put(encode_measurement(Measurement(
                step=n, t_ref=t, x=tuple(self.plants.measure(i)),
                n_deliveries=0 if self.wall else self.announced[i])))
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

    def _progress(self, t: float) -> None:
        lost = self.net.lost()
        log.info(PROGRESS_FORMAT, t, self.cfg.duration, t / (time.perf_counter() - self.run0), self.plants.min_sep,
                 lost, lost + self.net.stats["delivered"])

    def _tick(self, n: int, n_steps: int) -> None:
        """Fine step n: beacons and arrivals (wall), faults, deliveries, the agents due, the plants."""
        cfg, t = self.cfg, n * self.cfg.h
        if self.wall:  # pace simulated time to the wall clock, then take whatever has arrived
            ahead = self.run0 + t / cfg.rtf - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)
            for item in self.inbox.drain():
                self._handle(item, t, n)
            if n % round(BEACON_EVERY_S / cfg.h) == 0:  # lockstep needs none: each measurement is a beacon
                self.beacon.put(encode_beacon(Beacon(seq=n // round(BEACON_EVERY_S / cfg.h), t_ref=t,
                                                     epoch=self.epoch, rtf=cfg.rtf)))
        if n and n % round(PROGRESS_EVERY_S / cfg.h) == 0:
            self._progress(t)
        self._faults_and_liveliness(t)
        for dst, data in self.net.release(t, self.faults.down):
            self.deliver[dst].put(data)
            self.announced[dst] += 1
        due = [i for i in self.ids if cfg.plants[self.ids.index(i)].sample_step(self.next_k[i], cfg.h) <= n]
        for i in due:
            self.next_k[i] += 1
        due = [i for i in due if i not in self.faults.down]
        if due and n < n_steps:
            self._ask(due, t, n)
        if n % cfg.record_every == 0:
            self.rec.event("state", t=t, x={str(i): self.plants.x[i].tolist() for i in self.ids})
        self.plants.check()
        if n < n_steps:
            self.plants.step()

    def run(self) -> dict:
        cfg, wall0 = self.cfg, time.perf_counter()
        self.live.wait(set(self.ids), True, READY_TIMEOUT_S, "ready handshake")
        log.info("supervisor: %d agents ready, running %.1f s (%s clock)", len(self.ids), cfg.duration, cfg.clock)
        self.rec.event("start", ids=self.ids, pid=os.getpid())
        n_steps = round(cfg.duration / cfg.h)
        self.run0, self.epoch = time.perf_counter(), time.time()
        for n in range(n_steps + 1):
            self._tick(n, n_steps)
        t_end = n_steps * cfg.h
        self._progress(t_end)  # the end, for the progress bar
        for i in self.ids:
            self.measure[i].put(encode_measurement(Measurement(
                step=n_steps, t_ref=t_end, x=tuple(self.plants.x[i]), n_deliveries=0, stop=True)))
        self.inbox.close()
        self.requests.close()
        self.rec.event("stop", t=t_end)
        self.rec.close()
        return self._core(t_end, time.perf_counter() - wall0)

    def _core(self, sim_s: float, wall_s: float) -> dict:
        d, p = self.net.delays, self.plants
        return {
            "sim_time_s": sim_s, "wall_time_s": wall_s, "min_separation": p.min_sep, "r_min": self.cfg.r_min,
            "collisions": int(p.collisions), "constraint_violations": int(p.violations),
            "packets": self.net.stats, "delay_s": spread(d), **self.counters.core(), "faults": self.faults.log,
        }


def main(cfg: SupervisorConfig) -> int:
    """Run the supervisor of ``cfg`` and write the run's summary; the exit code."""
    with open_session(connector(cfg.endpoint) if cfg.through_router else listener(cfg.endpoint)) as session:
        core = Supervisor(cfg, session).run()
    s = write_summary(cfg.out, cfg.scenario, cfg.seed, cfg.clock, core,
                      [{"role": "supervisor", "id": 0, "pid": os.getpid()}])
    write_event_table(cfg.out)
    log.info("run %s: %.1f s simulated in %.1f s, min separation %.2f (R_min %s), collisions %d, packets %s",
             s["scenario"], s["sim_time_s"], s["wall_time_s"], s["min_separation"], s["r_min"], s["collisions"],
             s["packets"])
    return 0
