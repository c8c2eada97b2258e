"""`dnmpc bench agent`: how lean an agent process is.

Runs `dnmpc up` for a few simulated seconds and reads what each agent
reported (bus/events.py, kept with its process in summary.json): the time
from its OS process start to its first solve (imports or the fork, Zenoh
session, solver build, ready handshake), the CPU it spent until then (what
agents starting at once queue for on the cores, whatever the load) and its
peak resident memory (VmHWM). Rows: the triangle (three agents) once per
codec, the shipped nnlm (numpy) and cheb without torch in the agent, nn
with it; then the target's case, the 20-agent echelon of `bench fleet`
starting at once with the shipped codec.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.fleet import echelon
from supervisor.scenario.files import read_document

SHIPPED = "nnlm:8"  # the scenarios' codec (docs/decisions.md D54)
CODECS = (SHIPPED, "cheb:8", "nn:8")
DURATION_S = 3.0
AT_ONCE = 20  # issue 12: 20 agents starting at once reach their first solve within 2 s


def _stats(v: list[float]) -> dict:
    return {"max": max(v), "mean": float(np.mean(v))}


def run_doc(doc: dict, label: str) -> dict:
    """One `dnmpc up` of the scenario document; its agents' start-up and memory."""
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "bench.json"
        scenario.write_text(json.dumps(doc))
        r = subprocess.run([sys.executable, "-m", "supervisor.cli", "up", str(scenario), "--duration",
                            str(DURATION_S), "--out", str(Path(tmp) / "run")], capture_output=True, text=True,
                           timeout=600)
        if r.returncode != 0:
            raise RuntimeError(f"bench agent: the run {label} failed: {r.stderr[-500:]}")
        agents = [p for p in json.loads((Path(tmp) / "run" / "summary.json").read_text())["processes"]
                  if p["role"] == "agent"]
    return {"scenario": doc["name"], "codec": doc["codec"], "agents": len(agents),
            **{k: _stats([p[k] for p in agents]) for k in ("first_solve_s", "first_solve_cpu_s", "peak_rss_mb")}}


def run() -> dict:
    triangle = read_document("scenarios/triangle.toml")
    if triangle["codec"] != SHIPPED:  # else the rows would not measure the shipped codec
        raise RuntimeError(f'bench agent: scenarios/triangle.toml no longer says codec = "{SHIPPED}"')
    rows = []
    for codec in CODECS:
        print(f"bench agent: triangle with {codec}", file=sys.stderr)
        rows.append(run_doc({**triangle, "codec": codec}, f"triangle {codec}"))
    print(f"bench agent: {AT_ONCE} agents at once with {SHIPPED}", file=sys.stderr)
    rows.append(run_doc(echelon(AT_ONCE, SHIPPED), f"echelon{AT_ONCE}"))
    return {"duration_s": DURATION_S, "cores": len(os.sched_getaffinity(0)), "runs": rows,
            "targets": {"first_solve_s": 2.0, "peak_rss_mb": 120.0}}


def table(result: dict) -> str:
    return "\n".join(
        f"{r['scenario']:10} {r['codec']:7} {r['agents']:2} agents: first solve max {r['first_solve_s']['max']:.2f} s "
        f"(mean {r['first_solve_s']['mean']:.2f}), CPU to it max {r['first_solve_cpu_s']['max']:.2f} s, "
        f"peak RSS max {r['peak_rss_mb']['max']:.0f} MB (mean {r['peak_rss_mb']['mean']:.0f})"
        for r in result["runs"])
