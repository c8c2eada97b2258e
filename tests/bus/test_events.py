"""The control channel's events: what one end writes the other reads; nothing else is an event."""

from __future__ import annotations

import io
import sys

import pytest

from bus import events

EXAMPLES = [
    events.FirstSolve(id=1, age_s=0.85, cpu_s=0.12, rss_mb=106.0),
    events.SafeStop(id=3, t=2.0, supervisor_gone=True),
    events.Done(id=1, counts={"received": 194}, rss_mb=120.5),
    events.Progress(t=12.5, total=60.0, rtf=4.25, min_separation=None, lost=3, packets=300),
    events.FaultRequest(action="kill", id=3, t=3.0),
    events.SupervisorKill(t=2.0),
    events.Summary(path="runs/x/summary.json", complete=True),
]


@pytest.mark.parametrize("event", EXAMPLES, ids=lambda e: e.event)
def test_an_emitted_event_parses_back_equal(event, monkeypatch):
    out = io.StringIO()
    monkeypatch.setattr(sys, "stdout", out)
    events.emit(event)
    line = out.getvalue()
    assert line.endswith("\n") and line.count("\n") == 1  # one line per event
    assert events.parse(line) == event


@pytest.mark.parametrize("line", [
    "agent 1 ready (pid 12)\n",  # a log line: never an event
    '{"event": "fault", "action": "explode", "id": 3, "t": 1.0}\n',  # an unknown action
    '{"event": "fault", "action": "kill", "id": 3}\n',  # a missing field
    '{"event": "supervisor_kill", "t": 2.0, "extra": 0}\n',  # an unknown field
    '{"event": "nothing"}\n',
    "{not json\n",
])
def test_anything_else_is_not_an_event(line):
    assert events.parse(line) is None
