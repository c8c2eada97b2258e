"""The in-process lockstep run against `dnmpc up --clock lockstep`: same scenario and seed, same plant
trajectories. This is what lets `dnmpc bench transitions` run its Monte Carlo in process."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from benchmarks.transitions import run_trial, scenario
from supervisor.runtime.recorder import read_events

DURATION_S = 8.0  # into the crossing: the agents' conflict (keep right) begins at about 6.5 s


@pytest.mark.integration  # its reference is a real `dnmpc up`
def test_in_process_run_reproduces_dnmpc_up_lockstep(tmp_path):
    doc = {**scenario("antipodal", 4, seed=3), "duration": DURATION_S}
    path = tmp_path / "antipodal4.json"
    path.write_text(json.dumps(doc))
    real = tmp_path / "up"
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "up", str(path), "--out", str(real), "--no-figures"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    here = tmp_path / "inprocess"
    here.mkdir()
    run_trial(doc, here)

    def states(folder):
        return [(e["t"], e["x"]) for e in read_events(folder / "events.jsonl") if e["ev"] == "state"]

    def controls(folder):
        return [(e["t"], e["id"], e["source"], e["u"]) for e in read_events(folder / "events.jsonl")
                if e["ev"] == "control"]

    a, b = states(real), states(here)
    assert len(a) == len(b) == round(DURATION_S / 0.1) + 1
    assert [t for t, _ in a] == [t for t, _ in b]
    diff = max(np.max(np.abs(np.subtract(xa[k], xb[k]))) for (_, xa), (_, xb) in zip(a, b, strict=True) for k in xa)
    assert diff <= 1e-9, f"plant states differ by {diff:.3g}"
    ca, cb = sorted(controls(real)), sorted(controls(here))
    assert [c[:3] for c in ca] == [c[:3] for c in cb]  # every answer, same source
    spread = np.ptp([x[k][0] for _, x in a for k in x])
    assert spread > 10.0  # the vehicles moved: the comparison covers a real manoeuvre
    summary = json.loads((here / "summary.json").read_text())
    assert summary["min_separation"] == json.loads((real / "summary.json").read_text())["min_separation"]
