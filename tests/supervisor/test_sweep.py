"""`dnmpc sweep`: the grid, field paths, a real (short) two-cell sweep, resuming and collecting."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from supervisor.experiments.sweep import Param, SweepError, cells, parse_param, set_field, sweep
from tests.helpers import SWEEP

ROOT = Path(__file__).resolve().parents[2]


def test_parse_param_reads_toml_values_and_bare_words():
    p = parse_param("network.delay.high=0.5, 2,1e1")
    assert p == Param("network.delay.high", (0.5, 2, 10.0))
    assert parse_param("codec=nn:8,cheb:8").values == ("nn:8", "cheb:8")
    assert parse_param('x=true,"nn:8"').values == (True, "nn:8")
    assert parse_param('agents.1.slot=[-5.0, -2.0],[-7, -3]').values == ([-5.0, -2.0], [-7, -3])
    assert parse_param('network.delay={ dist = "uniform", low = 0.1, high = 2.0 },"a,b"').values == (
        {"dist": "uniform", "low": 0.1, "high": 2.0}, "a,b")


def test_cells_are_the_product_in_a_fixed_order():
    grid = cells([Param("a", (1, 2)), Param("b", ("x", "y", "z"))], [7, 8])
    assert len(grid) == 12 and [c.index for c in grid] == list(range(12))
    assert grid[0].values == {"a": 1, "b": "x"} and grid[0].seed == 7
    assert grid[1].seed == 8 and grid[2].values == {"a": 1, "b": "y"}
    assert grid[-1].values == {"a": 2, "b": "z"} and grid[-1].seed == 8
    assert len({(tuple(c.values.items()), c.seed) for c in grid}) == 12


def test_set_field_walks_tables_and_lists_and_copies():
    doc = {"network": {"delay": {"high": 0.6}}, "agents": [{"id": 1}, {"id": 2, "Np": 20}]}
    out = set_field(doc, "network.delay.high", 3.0)
    assert out["network"]["delay"]["high"] == 3.0 and doc["network"]["delay"]["high"] == 0.6
    assert set_field(doc, "agents.1.Np", 30)["agents"][1]["Np"] == 30
    assert set_field(doc, "network.loss", 0.1)["network"]["loss"] == 0.1  # a field left to its default
    with pytest.raises(SweepError, match="agents.5"):
        set_field(doc, "agents.5.Np", 1)
    with pytest.raises(SweepError, match="is a value"):
        set_field(doc, "network.delay.high.x", 1)


def test_wilson_interval_closed_form():
    from supervisor.experiments.sweep_figures import wilson  # matplotlib and scipy.stats: not at collection

    lo, hi = wilson(0, 3)
    assert lo == 0.0 and hi == pytest.approx(3.8415 / (3 + 3.8415), abs=1e-4)  # z^2 / (n + z^2) at k = 0
    lo, hi = wilson(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)  # the textbook 95 % interval of 5 / 10


def test_unknown_field_is_one_line_naming_it(tmp_path):
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "sweep", "scenarios/triangle.toml",
                        "--param", "network.delai.high=1,2", "--out", str(tmp_path / "s")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "network.delai" in lines[0], r.stderr


@pytest.mark.integration
def test_short_sweep_resumes_and_collects(triangle_sweep, monkeypatch):
    monkeypatch.chdir(ROOT)
    out, table = triangle_sweep  # run by the API: the same grid here resumes it
    triangle, param, seeds, duration = SWEEP
    params = [parse_param(param)]
    stamps = {f: f.stat().st_mtime_ns for f in out.glob("cell-*/run/summary.json")}
    rows = sweep(triangle, params, seeds, out, jobs=2, duration=duration)
    assert len(stamps) == 2 and stamps == {f: f.stat().st_mtime_ns for f in out.glob("cell-*/run/summary.json")}
    assert pd.DataFrame(rows).equals(table)  # resuming keeps finished cells: nothing ran again
    assert [r["status"] for r in rows] == ["ok", "ok"]
    by = {r["network.delay.high"]: r for r in rows}
    for value, r in by.items():
        summary = json.loads((out / f"cell-{r['cell']:04d}" / "run" / "summary.json").read_text())
        assert r["min_separation"] == summary["min_separation"] and r["packets.sent"] == summary["packets"]["sent"]
        ran = json.loads((out / f"cell-{r['cell']:04d}" / "scenario.json").read_text())
        assert ran["network"]["delay"]["high"] == value
        assert not (out / f"cell-{r['cell']:04d}" / "run" / "index.html").exists()  # figures=False reached the cell
    assert by[0.6]["packets.lost_threshold"] == 0 and by[0.6]["delay_s.max"] <= 0.6
    # U(0.1, 4): a packet is lost when its delay exceeds 1.67, with probability (4 - 1.67) / 3.9 = 0.60
    lost = by[4.0]["packets.lost_threshold"] / (by[4.0]["packets.lost_threshold"] + by[4.0]["packets.delivered"])
    assert 0.45 < lost < 0.75
    assert by[4.0]["min_separation"] >= 5.0
    with open(out / "table.csv") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(csv_rows) == 2 and {float(t["network.delay.high"]) for t in csv_rows} == {0.6, 4.0}
    assert pq.read_table(out / "table.parquet").num_rows == 2
    assert (out / "sweep.svg").stat().st_size > 10_000 and 'data-figure="sweep"' in (out / "index.html").read_text()
    # a different grid in the same directory is refused
    with pytest.raises(SweepError, match="different sweep"):
        sweep(triangle, [parse_param("network.delay.high=1")], seeds, out, jobs=1, duration=duration)
