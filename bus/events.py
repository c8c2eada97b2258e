"""The control channel between a process and whoever started it (`dnmpc up`): typed events, one JSON
object per line on the process's stdout; its logs go to stderr and are never parsed (decisions D18).

A line of stdout that is not an event is shown as output, never acted on.
"""

from __future__ import annotations

import sys
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError


class _Event(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FirstSolve(_Event):
    """An agent's first control: seconds from its OS process start, the CPU seconds it spent until
    then (load-independent: what N agents starting at once queue for), and its peak memory then."""
    event: Literal["first_solve"] = "first_solve"
    id: int
    age_s: float
    cpu_s: float
    rss_mb: float


class SafeStop(_Event):
    """An agent heard nothing from the supervisor for its timeout and stopped its vehicle."""
    event: Literal["safe_stop"] = "safe_stop"
    id: int
    t: float  # reference time of its last measurement
    supervisor_gone: bool  # its liveliness token is gone too: the agent exits


class Done(_Event):
    """A process at the run's end: an agent stopped on the supervisor's stop message, or the supervisor
    (id 0) with its summary written; its CPU seconds over the run by phase (bus/phases.py)."""
    event: Literal["done"] = "done"
    id: int
    counts: dict[str, int]
    rss_mb: float
    cpu_s: dict[str, float] = {}


class Progress(_Event):
    event: Literal["progress"] = "progress"
    t: float
    total: float
    rtf: float
    min_separation: float | None  # None before any distance was measured
    lost: int
    packets: int


class FaultRequest(_Event):
    """A scheduled agent fault that the launcher carries out (it owns the pids)."""
    event: Literal["fault"] = "fault"
    action: Literal["kill", "restart"]
    id: int
    t: float


class SupervisorKill(_Event):
    """The supervisor kills itself now, as its schedule says."""
    event: Literal["supervisor_kill"] = "supervisor_kill"
    t: float


class Summary(_Event):
    """summary.json is written (atomically)."""
    event: Literal["summary"] = "summary"
    path: str
    complete: bool


Event = Annotated[FirstSolve | SafeStop | Done | Progress | FaultRequest | SupervisorKill | Summary,
                  Field(discriminator="event")]
_ADAPTER = TypeAdapter(Event)


def emit(event: _Event) -> None:
    """One event on stdout, flushed at once: the launcher acts on it."""
    sys.stdout.write(event.model_dump_json() + "\n")
    sys.stdout.flush()


def parse(line: str) -> _Event | None:
    """The event of one stdout line, or None when the line is not one."""
    if not line.startswith("{"):
        return None
    try:
        return _ADAPTER.validate_json(line)
    except ValidationError:
        return None
