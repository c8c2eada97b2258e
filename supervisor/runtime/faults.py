"""Process faults (decisions D18): the scenario's schedule by simulated time, which agents are down,
and the record of every fault for the summary (a restarted agent's rejoin time at its first control)."""

from __future__ import annotations

import logging
import os
import signal
import time
from collections.abc import Callable

from bus import events
from supervisor.runtime.liveliness import Liveliness
from supervisor.runtime.network.real_links import CutLog
from supervisor.runtime.recorder import Recorder

log = logging.getLogger("dnmpc.supervisor")

READY_TIMEOUT_S = 120.0  # for agents to come up (start, restart): twenty nn agents import torch on 2 cores
FAULT_TIMEOUT_S = 20.0  # lockstep: for `dnmpc up` to carry out a scheduled kill


def schedule(faults: tuple, cuts: tuple = ()) -> list[tuple[float, str, object]]:
    """(t, kind, fault) by time: a kill_agent is a kill and, with restart_at, a restart; a real link's
    cut a cut and a restore (stable: a restore comes before a cut that starts at its end)."""
    kills = [f for f in faults if f.action == "kill_agent"]
    return sorted([(f.t, "kill", f) for f in kills]
                  + [(f.restart_at, "restart", f) for f in kills if f.restart_at is not None]
                  + [(f.t, f.action, f) for f in faults if f.action != "kill_agent"]
                  + [e for c in cuts for e in ((c.start, "cut", c), (c.end, "restore", c))], key=lambda e: e[0])


class Faults:
    """``down(i, record)`` and ``up(i, t, action, **mark)`` are the supervisor's: what it does to a vehicle
    whose agent goes down or comes back. ``cuts``: a cluster run's real link cuts (decisions D26)."""

    def __init__(self, faults: tuple, rec: Recorder, live: Liveliness, wall: bool,
                 down: Callable[[int, dict], None], up: Callable[..., None], cuts: CutLog):
        self.rec, self.live, self.wall, self._down, self._up, self.cuts = rec, live, wall, down, up, cuts
        self.pending = schedule(faults, cuts.links.cuts if cuts.links else ())
        self.down: set[int] = set()
        self.log: list[dict] = []
        self.rejoining: dict[int, dict] = {}  # restarted agents until their first control: their record
        self.restarting: set[int] = set()  # scheduled restarts not yet up (wall clock)

    def due(self, t: float) -> list[tuple[str, object]]:
        out = []
        while self.pending and self.pending[0][0] <= t + 1e-9:
            out.append(self.pending.pop(0)[1:])
        return out

    def note(self, record: dict) -> None:
        self.log.append(record)
        self.rec.event("fault", **record)

    def take_down(self, i: int, record: dict) -> None:
        self.down.add(i)
        self.rejoining.pop(i, None)
        self.note(record)

    def bring_up(self, i: int, t: float, action: str, **mark) -> None:
        self.down.discard(i)
        self.restarting.discard(i)
        cut = self.cuts.back(i, t)  # its session reconnected after a cut?
        action = "link_restored" if cut is not None else action
        record = {"t": t, "action": action, "id": i, "rejoin_s": None, **mark}  # rejoin_s: at its first control
        if cut is not None:
            cut["_fault"] = record
        self.rejoining[i] = record
        self.log.append(record)
        self.rec.event("fault", t=t, action=action, id=i, **mark)

    def answered(self, i: int, t: float) -> None:
        """Agent i's control at t: a restarted agent's first one is its rejoining."""
        record = self.rejoining.pop(i, None)
        if record is not None:
            record["rejoin_s"] = t - record["t"]

    def act(self, t: float, ids: list[int]) -> float:
        """The faults due by t, then the liveliness of every agent; the wall seconds stalled."""
        stalled = sum(self.apply(kind, f, t) for kind, f in self.due(t))
        present = self.live.watch()
        for i in sorted((set(ids) - present) - self.down):  # gone without a schedule: down until back
            self.lost(i, t)
        for i in sorted((self.down & present) - self.cuts.held()):
            # back: restarted (wall clock), reconnected after its link's return, or by its container's policy
            self._up(i, t, "restart_agent" if i in self.restarting else "agent_back")
        return stalled

    def lost(self, i: int, t: float) -> None:
        if (cut := self.cuts.noticed(i, t)) is not None:
            log.warning("supervisor: agent %d unreachable (link cut) at t %.2f s, %.2f s after the cut",
                        i, t, cut["detect_wall_s"])
            self._down(i, {"t": t, "action": "link_cut", "id": i})
            return
        log.warning("supervisor: agent %d lost (liveliness) at t %.2f s", i, t)
        self._down(i, {"t": t, "action": "agent_lost", "id": i})

    def _cut(self, c, t: float) -> None:
        """Bring agent c.id's interface down. Lockstep: simulated time waits until the network notices
        (the agent's liveliness goes when the Zenoh lease runs out), then the agent is down, as a
        killed one is; wall clock: it goes down when liveliness says so (decisions D26)."""
        log.warning("supervisor: fault: link of agent %d cut at t %.2f s", c.id, t)
        self.cuts.cut(c)
        if not self.wall:
            self.live.wait({c.id}, False, FAULT_TIMEOUT_S, f"link cut of agent {c.id}")
            self.lost(c.id, t)

    def _restore(self, c, t: float) -> None:
        """Bring the interface up again. Lockstep: simulated time waits until the agent's session has
        reconnected (its liveliness is back); wall clock: it is up when it is."""
        log.warning("supervisor: fault: link of agent %d restored at t %.2f s", c.id, t)
        if self.cuts.restore(c) and not self.wall:
            self.live.wait({c.id}, True, READY_TIMEOUT_S, f"link restore of agent {c.id}")
            self._up(c.id, t, "link_restored")

    def apply(self, kind: str, f, t: float, requested: bool = False) -> float:
        """One fault now, scheduled or ``requested`` live (its record says so); the wall seconds stalled."""
        mark = {"requested": True} if requested else {}
        if kind in ("cut", "restore"):
            (self._cut if kind == "cut" else self._restore)(f, t)
            return 0.0
        if kind in ("kill", "restart"):  # `dnmpc up` does it; in lockstep we wait until its token says so
            log.info("supervisor: fault: %s agent %d at t %.2f s", kind, f.id, t)
            events.emit(events.FaultRequest(action=kind, id=f.id, t=t))
            if kind == "kill":
                if not self.wall:
                    self.live.wait({f.id}, False, FAULT_TIMEOUT_S, f"fault kill agent {f.id} (needs `dnmpc up`)")
                self._down(f.id, {"t": t, "action": "kill_agent", "id": f.id, **mark})
                return 0.0
            self.restarting.add(f.id)
            if not self.wall:  # lockstep: simulated time waits for the new process; wall: up when it is
                self.live.wait({f.id}, True, READY_TIMEOUT_S, f"fault restart agent {f.id}")
                self._up(f.id, t, "restart_agent", **mark)
            return 0.0
        if kind == "stall_supervisor":
            log.warning("supervisor: fault: stalling %.1f s (wall) at t %.2f s", f.seconds, t)
            self.note({"t": t, "action": "stall_supervisor", "seconds": f.seconds, **mark})
            time.sleep(f.seconds)  # nothing is measured, delivered or integrated meanwhile
            return f.seconds
        log.warning("supervisor: fault: killing the supervisor (SIGKILL) at t %.2f s", t)
        self.rec.event("fault", t=t, action="kill_supervisor")
        self.rec.close()  # the log up to here survives
        events.emit(events.SupervisorKill(t=t))
        os.kill(os.getpid(), signal.SIGKILL)
        return 0.0  # not reached
