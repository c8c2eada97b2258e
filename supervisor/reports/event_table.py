"""events.parquet: the run's event log (events.jsonl) as one typed table, one row per event.

The JSON lines stay the crash-safe record written as the run goes; this table
is rebuilt from them at the end of a run (`dnmpc up`, `dnmpc supervisor`) and
by `dnmpc report`, so a crashed run gets one too. Columns (null where an event
kind has no such field):

    ev        string          event kind: start, state, packet, control, fault, stop, ...
    t         float64  s      simulated (reference) time of the event
    id        int64           agent id (control, fault)
    ids       list<int64>     agent ids (start; state: the order of the rows of x)
    pid       int64           process id (start: the supervisor's)
    x         list<list<float64>>  state: the true state of agent ids[k] in row k (the model's units:
                                   m, rad, m/s, rad/s)
    src, dst  int64           packet: sending and receiving agent of one directed link
    fate      string          packet: delivered, lost_threshold, lost_random, lost_link
    delay     float64  s      packet: the delay drawn for the link
    bytes     int64    B      packet: encoded size
    plans     int64           packet: plans it carries (2 for a relayed leader plan)
    np, n     int64           packet: plan horizon points and state size
    u         list<float64>   control: the input applied
    source    string          control: optimal, or the fallback that produced it (D12)
    solve_ms  float64  ms     control: the agent's solve time
    cost      float64         control: the OCP's cost V (null: no cost, e.g. a safe stop)
    late      bool            control: arrived after the agent's next sampling instant
    codec_error float64 m     control: largest position error of the plan just sent, as decoded
    action    string          fault: kill_agent, restart_agent, agent_lost, stall_supervisor, ...
    seconds   float64  s      fault: a supervisor stall's wall seconds
    requested bool            fault: asked live (the view's buttons), not scheduled
    extra     string          JSON of any other field (event kinds and fields added later), or null

pandas, polars and duckdb read it as it is.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from supervisor.runtime.recorder import read_events

SCHEMA = pa.schema([
    ("ev", pa.string()), ("t", pa.float64()), ("id", pa.int64()), ("ids", pa.list_(pa.int64())),
    ("pid", pa.int64()), ("x", pa.list_(pa.list_(pa.float64()))),
    ("src", pa.int64()), ("dst", pa.int64()), ("fate", pa.string()), ("delay", pa.float64()),
    ("bytes", pa.int64()), ("plans", pa.int64()), ("np", pa.int64()), ("n", pa.int64()),
    ("u", pa.list_(pa.float64())), ("source", pa.string()), ("solve_ms", pa.float64()), ("cost", pa.float64()),
    ("late", pa.bool_()), ("codec_error", pa.float64()), ("action", pa.string()), ("seconds", pa.float64()),
    ("requested", pa.bool_()), ("extra", pa.string()),
])
FILE = "events.parquet"
_TYPED = set(SCHEMA.names) - {"extra"}


def _row(e: dict) -> dict:
    row = {k: e[k] for k in _TYPED if k in e and k != "x"}
    if e["ev"] == "state":  # {"1": [...], ...} -> ids and rows in the same order
        ids = sorted(e["x"], key=int)
        row["ids"], row["x"] = [int(i) for i in ids], [e["x"][i] for i in ids]
    rest = {k: v for k, v in e.items() if k not in _TYPED and not (k == "x" and e["ev"] == "state")}
    row["extra"] = json.dumps(rest) if rest else None
    return row


def event_table(events: list[dict]) -> pa.Table:
    """The events as a table of SCHEMA; a field of the wrong type names its event."""
    rows = [_row(e) for e in events]
    try:
        return pa.Table.from_pylist(rows, schema=SCHEMA)
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise ValueError(f"event log: an event does not fit the table's schema ({exc})") from None


def write_event_table(run_dir: Path) -> Path:
    """events.parquet of a run directory, from its events.jsonl (complete lines only)."""
    run_dir = Path(run_dir)
    path = run_dir / FILE
    pq.write_table(event_table(read_events(run_dir / "events.jsonl")), path)
    return path


def fresh_event_table(run_dir: Path) -> Path:
    """events.parquet of a run directory, built only when missing or older than the JSON lines: after
    `dnmpc up`, the supervisor's table unless it died first (building it again cost 0.6 s of CPU
    for 30 s of the V)."""
    run_dir = Path(run_dir)
    path, log = run_dir / FILE, run_dir / "events.jsonl"
    if not path.exists() or (log.exists() and log.stat().st_mtime > path.stat().st_mtime):
        write_event_table(run_dir)
    return path


def read_event_table(run_dir: Path) -> pa.Table:
    """The run's event table; built first when missing or older than the JSON lines."""
    return pq.read_table(fresh_event_table(run_dir), schema=SCHEMA)
