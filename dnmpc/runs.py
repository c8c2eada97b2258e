"""dnmpc.run, dnmpc.load_run, dnmpc.sweep and the Run they return."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path

import pandas as pd
import pyarrow as pa

from dnmpc.scenario import Scenario
from supervisor.experiments import sweep as sw
from supervisor.launch.launcher import up
from supervisor.reports import frames
from supervisor.reports.event_table import read_event_table

CLOCKS = ("lockstep", "wall")


class Run:
    """A run directory: its summary and its event log as DataFrames (columns in
    supervisor/reports/frames.py and event_table.py)."""

    def __init__(self, folder: str | Path):
        self.dir = Path(folder)
        if not (self.dir / "events.jsonl").exists():
            raise FileNotFoundError(f"{self.dir}: not a run directory (no events.jsonl)")

    def __repr__(self) -> str:
        return f"Run({str(self.dir)!r})"

    @cached_property
    def summary(self) -> dict:
        path = self.dir / "summary.json"
        return json.loads(path.read_text()) if path.exists() else {}

    @property
    def processes(self) -> list[dict]:
        """Every process of the run: role, id, pid, exit_code."""
        return self.summary.get("processes", [])

    @cached_property
    def table(self) -> pa.Table:
        return read_event_table(self.dir)

    def events(self) -> pd.DataFrame:
        return frames.events(self.table)

    def states(self) -> pd.DataFrame:
        return frames.states(self.table)

    def packets(self) -> pd.DataFrame:
        return frames.packets(self.table)

    def controls(self) -> pd.DataFrame:
        return frames.controls(self.table)


def load_run(folder: str | Path) -> Run:
    return Run(folder)


def _scenario(scenario: str | Path | Scenario, overrides: dict) -> Scenario:
    sc = scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)
    return sc.with_(**overrides) if overrides else sc


def run(scenario: str | Path | Scenario, *, seed: int | None = None, duration: float | None = None,
        clock: str = "lockstep", out: str | Path | None = None, rtf: float = 1.0, progress: bool = True,
        **overrides) -> Run:
    """`dnmpc up` from Python: the supervisor and one OS process per agent, blocking until the run
    ends; ``overrides`` are dotted scenario keys (``**{"network.delay.high": 2.0}``). ``progress``:
    the processes' output on stderr as `dnmpc up` shows it; False: into ``out``/log.txt only."""
    if clock not in CLOCKS:
        raise ValueError(f"clock: {clock!r} not in {CLOCKS}")
    sc = _scenario(scenario, overrides)
    seed = sc.spec.seed if seed is None else seed
    folder = Path(out) if out is not None else Path("runs") / f"{sc.name}-{seed}"
    with tempfile.TemporaryDirectory(prefix="dnmpc-") as tmp:
        # an unchanged file runs as itself (the run keeps its copy); a changed one from a JSON file
        path = sc.source if isinstance(scenario, str | Path) and not overrides else str(
            sc.write(Path(tmp) / "scenario.json"))
        folder.mkdir(parents=True, exist_ok=True)
        code = up(path, [a.id for a in sc.spec.agents], sc.name, seed, duration, folder, clock, rtf,
                  sc.spec.supervisor_timeout, log=None if progress else folder / "log.txt")
    if code:
        raise RuntimeError(f"run {sc.name} seed {seed} failed (exit code {code}); see {folder}")
    return Run(folder)


def sweep(scenario: str | Path | Scenario, params: dict[str, Sequence], *, seeds: int | Sequence[int] = 3,
          duration: float | None = None, out: str | Path | None = None, jobs: int | None = None,
          scheduler: str | None = None, figures: bool = True) -> pd.DataFrame:
    """`dnmpc sweep` from Python: every grid cell (params' values x seeds) a lockstep run, here or as
    tasks of the Dask scheduler at ``scheduler`` (like `--scheduler`), with its figures or without (like
    `--no-figures`); the table."""
    sc = _scenario(scenario, {})
    folder = Path(out) if out is not None else Path("runs") / f"sweep-{sc.name}"
    folder.mkdir(parents=True, exist_ok=True)
    source = sc.source if isinstance(scenario, str | Path) else str(sc.write(folder / "scenario.json"))
    grid = [sw.Param(k, tuple(v)) for k, v in params.items()]
    seed_list = list(range(1, seeds + 1)) if isinstance(seeds, int) else list(seeds)
    rows = sw.sweep(source, grid, seed_list, folder, jobs or os.cpu_count() or 1, duration, scheduler=scheduler,
                   figures=figures)
    return pd.DataFrame(rows)
