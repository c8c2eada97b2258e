"""`dnmpc sweep`: a grid over scenario fields times seeds, each cell a separate `dnmpc up` run.

A parameter is a dotted path into the scenario file (``network.delay.high``,
``agents.1.Np`` for the second agent, ``codec``) with comma-separated
values, each read as a TOML value (bare words are strings; arrays such as
``[0.0, 5.0]`` keep their commas). Cells are the
product of every parameter's values and the seeds, in a fixed order, so a
cell index names the same run everywhere: here, in a Kubernetes Indexed Job
(`--emit k8s`, one cell per pod index) and in `--collect`. Each cell's
directory keeps the scenario it ran (JSON), its log and its run directory;
a cell with a summary is finished and skipped when the sweep is resumed.
"""

from __future__ import annotations

import copy
import csv
import itertools
import json
import os
import subprocess
import sys
import threading
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from supervisor.launch.progress import terminal_bar
from supervisor.scenario.files import load_any, load_fleet, read_document, validate

# Summary fields of a table row (dotted paths into summary.json).
COLUMNS = ("min_separation", "r_min", "collisions", "constraint_violations", "formation_error.rms_after_settle",
           "formation_error.final", "packets.sent", "packets.delivered", "packets.lost_threshold",
           "packets.lost_random", "packets.lost_link", "delay_s.p50", "delay_s.max", "solver_failures", "solves",
           "compression.ratio", "small_gain.leader_fraction_holding", "wall_time_s", "sim_time_s")


class SweepError(ValueError):
    pass


@dataclass(frozen=True)
class Param:
    key: str
    values: tuple


@dataclass(frozen=True)
class Cell:
    index: int
    values: dict  # key -> value
    seed: int

    @property
    def name(self) -> str:
        return f"cell-{self.index:04d}"


def _value(token: str):
    token = token.strip()
    try:
        return tomllib.loads(f"v = {token}")["v"]
    except tomllib.TOMLDecodeError:
        return token  # a bare word: a string (e.g. a codec spec nn:8)


def _split(values: str) -> list[str]:
    """Comma-separated values; commas inside brackets or quotes belong to a TOML array or string."""
    out, depth, quote, start = [], 0, "", 0
    for k, ch in enumerate(values):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(values[start:k])
            start = k + 1
    return [*out, values[start:]]


def parse_param(text: str) -> Param:
    """``KEY=V1,V2,...`` -> Param; a malformed one is a one-line error naming it."""
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise SweepError(f"--param {text!r}: expected KEY=V1,V2,... (e.g. network.delay.high=0.5,1,2)")
    vals = tuple(_value(v) for v in _split(values) if v.strip())
    if len(set(map(repr, vals))) != len(vals):
        raise SweepError(f"--param {key}: repeated values {vals}")
    return Param(key.strip(), vals)


def set_field(doc: dict, key: str, value) -> dict:
    """A copy of the scenario document with the dotted ``key`` set to ``value``; list items by index."""
    out = copy.deepcopy(doc)
    node, parts = out, key.split(".")
    for depth, part in enumerate(parts[:-1]):
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise SweepError(f"--param {key}: {where}: no item {part} (the list has {len(node)})")
            node = node[int(part)]
        elif isinstance(node, dict):
            node = node.setdefault(part, {})  # a table the file leaves to its defaults
        else:
            raise SweepError(f"--param {key}: {where} is a value, not a table")
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise SweepError(f"--param {key}: no item {last} (the list has {len(node)})")
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise SweepError(f"--param {key}: {'.'.join(parts[:-1])} is a value, not a table")
    return out


def cells(params: list[Param], seeds: list[int]) -> list[Cell]:
    grid = itertools.product(*(p.values for p in params), seeds)
    return [Cell(k, dict(zip((p.key for p in params), combo[:-1], strict=True)), combo[-1])
            for k, combo in enumerate(grid)]


def cell_scenario(doc: dict, cell: Cell, source: str) -> dict:
    """The cell's scenario document, validated (a value the scenario rejects names its field)."""
    for key, value in cell.values.items():
        doc = set_field(doc, key, value)
    validate(doc, f"{source}: {cell.name} {cell.values}")
    return doc


def scenario_document(path: str) -> dict:
    """The fleet scenario's document, which the cells modify."""
    load_fleet(path)
    return read_document(path)


def write_grid(out: Path, source: str, params: list[Param], seeds: list[int], duration: float | None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    grid = {"scenario": source, "params": [{"key": p.key, "values": list(p.values)} for p in params],
            "seeds": seeds, "duration": duration}
    path = out / "grid.json"
    if path.exists() and json.loads(path.read_text()) != grid:
        raise SweepError(f"{out}: holds a different sweep (grid.json); choose another --out")
    tmp = path.with_name(f".grid.{os.getpid()}.json")  # pods of a cluster sweep write it at once: atomically
    tmp.write_text(json.dumps(grid, indent=1) + "\n")
    os.replace(tmp, path)


def run_cell(doc: dict, cell: Cell, out: Path, duration: float | None, source: str, figures: bool) -> dict:
    """One `dnmpc up` in lockstep for the cell (skipped when its summary exists), with its figures or
    without (`dnmpc report` draws them later); its row."""
    folder = out / cell.name
    run_dir = folder / "run"
    if not (run_dir / "summary.json").exists():
        folder.mkdir(parents=True, exist_ok=True)
        scen = folder / "scenario.json"
        scen.write_text(json.dumps(cell_scenario(doc, cell, source), indent=1) + "\n")
        (folder / "cell.json").write_text(json.dumps({"index": cell.index, "values": cell.values,
                                                      "seed": cell.seed}) + "\n")
        cmd = [sys.executable, "-m", "supervisor.cli", "up", str(scen), "--clock", "lockstep",
               "--seed", str(cell.seed), "--out", str(run_dir)] + (
                   ["--duration", str(duration)] if duration is not None else []) + (
                   [] if figures else ["--no-figures"])
        with open(folder / "log.txt", "w") as log:
            rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT)
        (folder / "exit_code").write_text(f"{rc}\n")
    return row(folder)


def row(folder: Path) -> dict:
    """A table row of a cell directory: its parameters, seed, exit status and summary fields."""
    cell = json.loads((folder / "cell.json").read_text())
    rc_file = folder / "exit_code"
    rc = int(rc_file.read_text()) if rc_file.exists() else None
    summary_path = folder / "run" / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    sc = load_any(folder / "scenario.json")
    out = {"cell": cell["index"], **cell["values"], "seed": cell["seed"], "delta_bar": sc.delta_bar,
           "status": "ok" if rc == 0 and summary else ("failed" if summary or rc is not None else "missing"),
           "exit_code": rc}
    for col in COLUMNS:
        v = summary
        for part in col.split("."):
            v = v.get(part) if isinstance(v, dict) else None
        out[col] = v
    return out


class _Progress:
    def __init__(self, total: int, keys: list[str]):
        self.total, self.keys, self.done, self.lock = total, keys, 0, threading.Lock()
        made = terminal_bar("sweep", total, lambda rp: [rp.MofNCompleteColumn(), rp.TimeRemainingColumn()])
        self.bar, self.task = made or (None, None)

    def advance(self, r: dict) -> None:
        with self.lock:
            self.done += 1
            if self.bar is not None:
                self.bar.update(self.task, completed=self.done)
            else:
                where = ", ".join(f"{k}={r[k]}" for k in self.keys)
                head = f"sweep: {self.done}/{self.total} cell {r['cell']} ({where}, seed {r['seed']}) {r['status']}"
                if r["min_separation"] is None:
                    print(f"{head}: no summary, see the cell's log.txt", file=sys.stderr, flush=True)
                else:
                    print(f"{head}: min separation {r['min_separation']:.2f}, formation error "
                          f"{r['formation_error.rms_after_settle']:.2f}", file=sys.stderr, flush=True)

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def sweep(source: str, params: list[Param], seeds: list[int], out: Path, jobs: int,
          duration: float | None = None, only: int | None = None, scheduler: str | None = None,
          figures: bool = True) -> list[dict]:
    """Run (or resume) the grid, or only cell ``only``, here (``jobs`` at once) or as tasks of the Dask
    scheduler at ``scheduler`` (dask_cells.py), each cell's run with its figures or without; then the
    table and figures of what is there."""
    doc = scenario_document(source)
    grid = cells(params, seeds)
    for c in grid:  # every cell validated before any runs
        cell_scenario(doc, c, source)
    write_grid(out, source, params, seeds, duration)
    todo = grid if only is None else [c for c in grid if c.index == only]
    if only is not None and not todo:
        raise SweepError(f"--cell {only}: the grid has cells 0..{len(grid) - 1}")
    progress = _Progress(len(todo), [p.key for p in params])
    try:
        if scheduler:
            from supervisor.experiments.dask_cells import run_on_cluster

            for r in run_on_cluster(scheduler, doc, todo, out, duration, source, figures):
                progress.advance(r)
        else:
            with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
                for r in pool.map(lambda c: run_cell(doc, c, out, duration, source, figures), todo):
                    progress.advance(r)
    finally:
        progress.stop()
    return collect(out) if only is None else [row(out / todo[0].name)]


def collect(out: Path) -> list[dict]:
    """Merge every cell under ``out`` into table.csv, table.parquet, sweep.svg and the page index.html."""
    grid_path = out / "grid.json"
    if not grid_path.exists():
        raise SweepError(f"{out}: not a sweep directory (no grid.json)")
    grid = json.loads(grid_path.read_text())
    rows = [row(f) for f in sorted(out.glob("cell-*")) if (f / "cell.json").exists()]
    if not rows:
        raise SweepError(f"{out}: no cells yet")
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {}
    for k in keys:
        col = [r.get(k) for r in rows]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in col if v is not None)
        columns[k] = [None if v is None else float(v) if numeric else str(v) for v in col]
    pq.write_table(pa.table(columns), out / "table.parquet")
    from supervisor.experiments.sweep_figures import plot_sweep
    from supervisor.reports.page import sweep_page

    figure = plot_sweep(rows, [p["key"] for p in grid["params"]], out / "sweep.svg")
    (out / "index.html").write_text(sweep_page(grid, rows, [figure]))
    return rows
