"""The in-process lockstep run against `dnmpc up --clock lockstep`: same scenario and seed, same plant
trajectories. This is what lets `dnmpc bench transitions` run its Monte Carlo in process. The real run
is the one tests/attacker.py attacks (tests/crossing.py): nothing it sends is applied."""

from __future__ import annotations

import json

import numpy as np

from supervisor.runtime.recorder import read_events
from tests.crossing import DURATION_S


def test_in_process_run_reproduces_dnmpc_up_lockstep(crossing):
    assert crossing.exit_code == 0, crossing.output[-3000:]
    real, here = crossing.attacked, crossing.clean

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
