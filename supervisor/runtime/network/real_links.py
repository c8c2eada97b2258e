"""The agents' real links in a cluster run (`dnmpc cluster up`): what the supervisor cuts, when, and
what the real network did meanwhile (decisions D26).

Each agent runs in a network namespace of its own; cutting its link brings the
interface in that namespace down, restoring brings it up (supervisor/launch/netns.py).
The caps of ``bandwidth_kbit`` are set by the launcher before the run; they are here to
be reported.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

from supervisor.launch.netns import member_netns, set_link


class Cut(NamedTuple):
    id: int
    start: float
    end: float


def agent_label(i: int) -> str:
    """The cluster member name of agent i (its namespace is named after it)."""
    return f"agent-{i}"


@dataclass(frozen=True)
class RealLinks:
    tag: str  # the cluster's namespace prefix
    cuts: tuple[Cut, ...] = ()
    bandwidth_kbit: dict[int, float] = field(default_factory=dict)

    def set(self, i: int, up: bool) -> None:
        set_link(member_netns(self.tag, agent_label(i)), up)


class CutLog:
    """Every cut of a run: when the supervisor lost the agent (the network noticed: its liveliness went
    with the Zenoh lease), what it sent into the cut unawares, when the agent's session was back after
    the link's return, and the deliveries dropped while it was down."""

    def __init__(self, links: RealLinks | None, stats: dict):
        self.links, self.stats = links, stats  # stats: the emulator's counters (lost_down)
        self.cuts: list[dict] = []
        self.open: dict[int, dict] = {}  # agent -> its cut, until it is back

    def cut(self, c: Cut) -> None:
        self.links.set(c.id, up=False)
        record = {"id": c.id, "start": c.start, "end": c.end, "lost_t": None, "detect_wall_s": None,
                  "lost_in_cut": 0, "back_t": None, "rejoin_wall_s": None, "rejoin_s": None, "lost_down": 0,
                  "_wall": time.monotonic()}
        self.cuts.append(record)
        self.open[c.id] = record

    def noticed(self, i: int, t: float) -> dict | None:
        """Agent i's liveliness went at t: its cut's record if that is why, else None."""
        record = self.open.get(i)
        if record is None or record["lost_t"] is not None:
            return None
        record["lost_t"], record["detect_wall_s"] = t, time.monotonic() - record["_wall"]
        record["_lost_down"] = self.stats["lost_down"]
        return record

    def restore(self, c: Cut) -> bool:
        """Bring the link up; whether the agent was lost meanwhile (and so is to come back)."""
        self.links.set(c.id, up=True)
        record = self.open[c.id]
        if record["lost_t"] is None:  # too short for the lease: TCP carried on once the link was back
            del self.open[c.id]
            return False
        record["_wall"], record["_restored"] = time.monotonic(), True
        return True

    def held(self) -> set[int]:
        """Agents lost to a cut whose link is still down: not back, whatever liveliness says."""
        return {i for i, r in self.open.items() if "_restored" not in r}

    def back(self, i: int, t: float) -> dict | None:
        """Agent i's session is back at t: its cut's record (rejoin_s to fill in), else None."""
        record = self.open.pop(i, None)
        if record is None:
            return None
        record["back_t"], record["rejoin_wall_s"] = t, time.monotonic() - record["_wall"]
        record["lost_down"] = self.stats["lost_down"] - record["_lost_down"]
        return record

    def unreached(self, i: int) -> None:
        """A message to agent i: lost with its link if it is cut and nobody has noticed yet."""
        record = self.open.get(i)
        if record is not None and record["lost_t"] is None:
            record["lost_in_cut"] += 1

    def summary(self) -> dict | None:
        """The summary's network_real (a cluster run's only)."""
        if self.links is None:
            return None
        cuts = [{**{k: v for k, v in r.items() if not k.startswith("_")},
                 "rejoin_s": r["_fault"]["rejoin_s"] if "_fault" in r else None} for r in self.cuts]
        return {"cuts": cuts, "n_cuts": len(cuts), "reconnections": sum(c["back_t"] is not None for c in cuts),
                "lost_in_cut": sum(c["lost_in_cut"] for c in cuts),
                "bandwidth_kbit": {str(i): k for i, k in sorted(self.links.bandwidth_kbit.items())}}
