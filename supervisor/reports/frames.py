"""pandas DataFrames of a run, from its event table (supervisor/reports/event_table.py).

    states    t (s), id, x, y (m), theta (rad), xdot, ydot (m/s), thetadot (rad/s): one row per
              recorded instant and agent; states by position in the AUV's layout (D4), NaN past
              a model's own state size (a unicycle has x, y, theta)
    packets   t (s), src, dst, fate, delay (s), bytes, plans, np, n: one row per plan per directed link
    controls  t (s), id, u0, u1, ... (the input applied), source, solve_ms (ms), cost, late,
              codec_error (m)
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

STATE_COLUMNS = ("x", "y", "theta", "xdot", "ydot", "thetadot")
PACKET_COLUMNS = ("t", "src", "dst", "fate", "delay", "bytes", "plans", "np", "n")
CONTROL_COLUMNS = ("t", "id", "source", "solve_ms", "cost", "late", "codec_error")


def _of(table: pa.Table, kind: str) -> pa.Table:
    return table.filter(pc.equal(table["ev"], kind))


# Nullable integers and booleans stay integers and booleans (a plain conversion makes them floats).
_NULLABLE = {pa.int64(): pd.Int64Dtype(), pa.bool_(): pd.BooleanDtype()}


def events(table: pa.Table) -> pd.DataFrame:
    """Every event, one row each, with every column of the table."""
    return table.to_pandas(types_mapper=_NULLABLE.get)


def states(table: pa.Table) -> pd.DataFrame:
    rows = []
    s = _of(table, "state")
    for t, ids, xs in zip(s["t"].to_pylist(), s["ids"].to_pylist(), s["x"].to_pylist(), strict=True):
        for i, x in zip(ids, xs, strict=True):
            rows.append([t, i, *x[: len(STATE_COLUMNS)], *[np.nan] * (len(STATE_COLUMNS) - len(x))])
    return pd.DataFrame(rows, columns=["t", "id", *STATE_COLUMNS]).astype({"id": "int64"})


def packets(table: pa.Table) -> pd.DataFrame:
    return _of(table, "packet").select(list(PACKET_COLUMNS)).to_pandas()


def controls(table: pa.Table) -> pd.DataFrame:
    c = _of(table, "control")
    df = c.select(list(CONTROL_COLUMNS)).to_pandas()
    u = c["u"].to_pylist()
    width = max((len(v) for v in u), default=0)
    for k in range(width):
        df.insert(2 + k, f"u{k}", [v[k] if k < len(v) else np.nan for v in u])
    return df
