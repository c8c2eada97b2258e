"""events.parquet: one typed row per complete line of events.jsonl, read back by pyarrow and pandas."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pandas as pd
import pyarrow.parquet as pq
import pytest

from supervisor.reports import frames
from supervisor.reports.event_table import SCHEMA, event_table, read_event_table, write_event_table

EVENTS = [
    {"ev": "start", "ids": [1, 2], "pid": 42},
    {"ev": "state", "t": 0.0, "x": {"2": [3.0, 4.0, 0.5], "1": [0.0, 0.0, 0.1, 1.0, 2.0, 0.0]}},
    {"ev": "packet", "t": 0.0, "src": 1, "dst": 2, "fate": "lost_threshold", "delay": 1.9, "bytes": 328,
     "plans": 1, "np": 21, "n": 6},
    {"ev": "control", "t": 0.01, "id": 2, "u": [0.1, -0.2], "source": "fallback_shift", "solve_ms": 3.5,
     "cost": None, "late": True},
    {"ev": "fault", "t": 1.0, "action": "stall_supervisor", "seconds": 2.0},
    {"ev": "slack", "t": 1.5, "id": 1, "max": 0.25},  # a kind this table does not know: kept in extra
]


def write_log(path, events, tail: str = "") -> None:
    path.write_text("".join(json.dumps(e) + "\n" for e in events) + tail)


def test_one_row_per_complete_line_of_a_crashed_log(tmp_path):
    write_log(tmp_path / "events.jsonl", EVENTS, tail='{"ev": "packet", "t": 2.0, "src"')  # cut mid-line
    table = pq.read_table(write_event_table(tmp_path))
    assert table.num_rows == len(EVENTS) and table.schema.equals(SCHEMA)
    df = pd.read_parquet(tmp_path / "events.parquet")
    assert list(df["ev"]) == [e["ev"] for e in EVENTS]
    assert df.loc[2, "delay"] == 1.9 and df.loc[2, "fate"] == "lost_threshold"
    assert pd.isna(df.loc[3, "cost"]) and df.loc[3, "source"] == "fallback_shift"
    assert json.loads(df.loc[5, "extra"]) == {"max": 0.25} and pd.isna(df.loc[2, "extra"])


def test_frames_keep_units_order_and_nullable_types(tmp_path):
    table = event_table(EVENTS)
    st = frames.states(table)
    assert list(st["id"]) == [1, 2]  # sorted by id, whatever the log's order
    assert st.loc[0, "thetadot"] == 0.0 and st.loc[1, "theta"] == 0.5 and pd.isna(st.loc[1, "xdot"])
    c = frames.controls(table)
    assert list(c.columns[:4]) == ["t", "id", "u0", "u1"] and c.loc[0, "u1"] == -0.2
    ev = frames.events(table)
    assert str(ev["id"].dtype) == "Int64" and ev.loc[3, "id"] == 2 and pd.isna(ev.loc[0, "id"])
    assert str(ev["late"].dtype) == "boolean" and bool(ev.loc[3, "late"]) and pd.isna(ev.loc[0, "late"])


def test_a_field_of_the_wrong_type_is_one_clear_error():
    with pytest.raises(ValueError, match="schema"):
        event_table([{"ev": "packet", "t": 0.0, "src": "one"}])


def test_the_table_is_rebuilt_when_the_log_is_newer(tmp_path):
    write_log(tmp_path / "events.jsonl", EVENTS[:2])
    assert read_event_table(tmp_path).num_rows == 2
    write_log(tmp_path / "events.jsonl", EVENTS)
    later = (tmp_path / "events.parquet").stat().st_mtime + 5
    os.utime(tmp_path / "events.jsonl", (later, later))
    assert read_event_table(tmp_path).num_rows == len(EVENTS)


def test_dnmpc_report_rebuilds_the_table_of_a_crashed_run(triangle_run, tmp_path):
    crashed = tmp_path / "crashed"
    shutil.copytree(triangle_run.dir, crashed)
    for name in ("events.parquet", "summary.json"):  # a supervisor killed mid-run leaves neither
        (crashed / name).unlink()
    text = (crashed / "events.jsonl").read_text()
    cut = text[: len(text) // 2]
    (crashed / "events.jsonl").write_text(cut)  # ends inside a line
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "report", str(crashed)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    complete = cut.count("\n")
    assert pq.read_table(crashed / "events.parquet").num_rows == complete
    page = (crashed / "index.html").read_text()  # a page even without a summary, which says it is incomplete
    assert "<h1>Run triangle</h1>" in page and 'data-figure="trajectory"' in page
    assert "<td>complete</td><td>no</td>" in page
