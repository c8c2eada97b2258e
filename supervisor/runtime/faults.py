"""Process faults (decisions D18): the scenario's schedule by simulated time, which agents are down,
and the record of every fault for the summary (a restarted agent's rejoin time at its first control)."""

from __future__ import annotations

from supervisor.runtime.recorder import Recorder


def schedule(faults: tuple) -> list[tuple[float, str, object]]:
    """(t, kind, fault) by time: a kill_agent is a kill and, with restart_at, a restart."""
    kills = [f for f in faults if f.action == "kill_agent"]
    return sorted([(f.t, "kill", f) for f in kills]
                  + [(f.restart_at, "restart", f) for f in kills if f.restart_at is not None]
                  + [(f.t, f.action, f) for f in faults if f.action != "kill_agent"], key=lambda e: e[0])


class Faults:
    def __init__(self, faults: tuple, rec: Recorder):
        self.rec = rec
        self.pending = schedule(faults)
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
        record = {"t": t, "action": action, "id": i, "rejoin_s": None, **mark}  # rejoin_s: at its first control
        self.rejoining[i] = record
        self.log.append(record)
        self.rec.event("fault", t=t, action=action, id=i, **mark)

    def answered(self, i: int, t: float) -> None:
        """Agent i's control at t: a restarted agent's first one is its rejoining."""
        record = self.rejoining.pop(i, None)
        if record is not None:
            record["rejoin_s"] = t - record["t"]
