"""The run's event log, written as the run goes: one JSON object per line, flushed at the end of
every fine step (one write for the step's events), so a crash keeps every step before it."""

from __future__ import annotations

import json
from pathlib import Path


class Recorder:
    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = path.open("w")

    def event(self, kind: str, **fields) -> None:
        self._f.write(json.dumps({"ev": kind, **fields}) + "\n")

    def flush(self) -> None:
        """The events so far reach the file (the supervisor calls it once per fine step)."""
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def read_events(path: Path) -> list[dict]:
    """Every complete line of an event log (a crash may leave the last one truncated); a line that
    is not an event (an object with its kind under "ev") is one clear error naming the line."""
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        try:
            event = json.loads(line)
        except json.JSONDecodeError:
            break
        if not isinstance(event, dict) or not isinstance(event.get("ev"), str):
            raise ValueError(f"{path}:{n}: not an event (a JSON object with \"ev\")")
        out.append(event)
    return out
