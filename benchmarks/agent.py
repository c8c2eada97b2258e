"""`dnmpc bench agent`: how lean an agent process is.

Runs the triangle for a few simulated seconds with `dnmpc up` (three agent
processes) once per codec and reads each agent's log: the time from its OS
process start to its first solve (imports, Zenoh session, solver build,
ready handshake) and its peak resident memory. The shipped codec (nnlm, numpy) and cheb
do not import torch in the agent, nn does: the three in the same run. Each
agent reports both on its control channel (bus/events.py); `dnmpc up`
keeps them with the agent's process in summary.json.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

SHIPPED = "nnlm:8"  # the scenarios' codec (docs/decisions.md D54)
CODECS = (SHIPPED, "cheb:8", "nn:8")
DURATION_S = 3.0


def run_codec(codec: str) -> dict:
    text = Path("scenarios/triangle.toml").read_text()
    if f'codec = "{SHIPPED}"' not in text:  # else every run would silently measure the same codec
        raise RuntimeError(f'bench agent: scenarios/triangle.toml no longer says codec = "{SHIPPED}"')
    text = text.replace(f'codec = "{SHIPPED}"', f'codec = "{codec}"')
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "bench.toml"
        scenario.write_text(text)
        r = subprocess.run([sys.executable, "-m", "supervisor.cli", "up", str(scenario), "--duration",
                            str(DURATION_S), "--out", str(Path(tmp) / "run")], capture_output=True, text=True,
                           timeout=600)
        if r.returncode != 0:
            raise RuntimeError(f"bench agent: the run with {codec} failed: {r.stderr[-500:]}")
        agents = [p for p in json.loads((Path(tmp) / "run" / "summary.json").read_text())["processes"]
                  if p["role"] == "agent"]
    first = [p["first_solve_s"] for p in agents]
    peak = [p["peak_rss_mb"] for p in agents]
    return {"codec": codec, "agents": len(first), "first_solve_s": {"max": max(first), "mean": float(np.mean(first))},
            "peak_rss_mb": {"max": max(peak), "mean": float(np.mean(peak))}}


def run() -> dict:
    rows = []
    for codec in CODECS:
        print(f"bench agent: triangle with {codec}", file=sys.stderr)
        rows.append(run_codec(codec))
    return {"scenario": "triangle", "duration_s": DURATION_S, "runs": rows,
            "targets": {"first_solve_s": 2.0, "peak_rss_mb": 120.0}}


def table(result: dict) -> str:
    return "\n".join(
        f"{r['codec']:7} first solve max {r['first_solve_s']['max']:.2f} s (mean {r['first_solve_s']['mean']:.2f}), "
        f"peak RSS max {r['peak_rss_mb']['max']:.0f} MB (mean {r['peak_rss_mb']['mean']:.0f})"
        for r in result["runs"])
