"""`dnmpc bench view`: what the live view costs a run.

Lockstep runs of the triangle, alternately without and with `--view` and a
websocket client pulling the view's updates as a page does, in one benchmark
run (so both see the same load on a shared machine); each run's time is its
supervisor's wall time in summary.json (the ready handshake included: the
launcher's output is shown, never parsed, decisions D20). Pairs alternate their order (without
then with, with then without) so that a drift of the machine's load
cancels; the result is the median over pairs of the ratio of loop times
with and without the view.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from bus.session import free_endpoint

SCENARIO = "scenarios/triangle.toml"
DURATION_S = 10.0


def _port() -> int:
    return int(free_endpoint().rsplit(":", 1)[1])


def _page(port: int, stop: threading.Event, counts: list[int]) -> None:
    """A page's side of the websocket: take every update until the run ends."""
    while not stop.is_set():
        try:
            with connect(f"ws://127.0.0.1:{port}/ws", open_timeout=1) as ws:
                while not stop.is_set():
                    ws.recv(timeout=5)
                    counts[0] += 1
        except (OSError, TimeoutError, ConnectionClosed):
            time.sleep(0.2)


def run_once(view: bool, out: Path) -> dict:
    port, stop, counts = _port(), threading.Event(), [0]
    cmd = [sys.executable, "-m", "supervisor.cli", "up", SCENARIO, "--clock", "lockstep", "--seed", "1",
           "--duration", str(DURATION_S), "--out", str(out)] + (["--view", str(port)] if view else [])
    page = threading.Thread(target=_page, args=(port, stop, counts), daemon=True)
    if view:
        page.start()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    stop.set()
    if r.returncode != 0:
        raise RuntimeError(f"bench view: the run {'with' if view else 'without'} the view failed: {r.stderr[-500:]}")
    s = json.loads((out / "summary.json").read_text())
    return {"view": view, "rtf": s["sim_time_s"] / s["wall_time_s"], "loop_s": s["wall_time_s"], "updates": counts[0]}


def run(pairs: int = 5) -> dict:
    runs, ratios = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(pairs):
            order = (False, True) if k % 2 == 0 else (True, False)
            pair = {view: run_once(view, Path(tmp) / f"{k}-{int(view)}") for view in order}
            runs += pair.values()
            ratios.append(pair[True]["loop_s"] / pair[False]["loop_s"])
    ratio = float(np.median(ratios))
    return {"scenario": SCENARIO, "clock": "lockstep", "duration_s": DURATION_S, "pairs": pairs, "runs": runs,
            "loop_s_without": float(np.median([r["loop_s"] for r in runs if not r["view"]])),
            "loop_s_with": float(np.median([r["loop_s"] for r in runs if r["view"]])), "pair_ratios": ratios,
            "slowdown_ratio": ratio, "target_ratio_max": 1.10, "holds": ratio <= 1.10,
            "note": "runs alternated in one benchmark run on a machine shared with other work"}


def table(r: dict) -> str:
    return (f"loop {r['loop_s_without']:.2f} s without the view, {r['loop_s_with']:.2f} s with it (medians); "
            f"median ratio of pairs x{r['slowdown_ratio']:.3f} (target <= 1.10: {'holds' if r['holds'] else 'FAILS'})")
