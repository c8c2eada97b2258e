"""The Python API (`import dnmpc`) on real runs: the same processes and summary as `dnmpc up`."""

from __future__ import annotations

import json

import pandas as pd
import pytest

import dnmpc
from supervisor.experiments.sweep import SweepError
from supervisor.runtime.recorder import read_events
from supervisor.scenario.schema import ScenarioError

# Fields that measure the machine, not the run: they differ between two runs of one seed.
TIMING_FIELDS = ("wall_time_s", "solve_ms", "processes")


def test_scenario_with_sets_dotted_keys_and_validates():
    base = dnmpc.Scenario.load("scenarios/triangle.toml")
    sc = base.with_(**{"network.delay.high": 2.0, "agents.1.Np": 30})
    assert sc.spec.network.delay.high == 2.0 and sc.spec.agents[1].Np == 30 and sc.spec.agents[0].Np is None
    assert base.spec.network.delay.high == 0.6  # the original is unchanged
    with pytest.raises(ScenarioError, match=r"agents\.1\.Np"):
        base.with_(**{"agents.1.Np": 1})  # Np >= 2
    with pytest.raises(SweepError, match="agents.7"):
        base.with_(**{"agents.7.Np": 30})
    with pytest.raises(ScenarioError, match="single-system"):
        dnmpc.Scenario.load("scenarios/oscillator.toml")


def test_run_gives_non_empty_frames_and_four_processes(triangle_run):
    r = triangle_run
    procs = r.processes
    assert sorted((p["role"], p["id"]) for p in procs) == [("agent", 1), ("agent", 2), ("agent", 3), ("supervisor", 0)]
    assert len({p["pid"] for p in procs}) == 4 and all(p["exit_code"] == 0 for p in procs)
    log = read_events(r.dir / "events.jsonl")
    assert len(r.events()) == len(log)  # one row per event of the JSON log
    kinds = pd.Series([e["ev"] for e in log]).value_counts()
    assert r.events()["ev"].value_counts().sort_index().equals(kinds.sort_index().rename("count"))
    st, pk, ct = r.states(), r.packets(), r.controls()
    assert len(st) == 3 * kinds["state"] and set(st["id"]) == {1, 2, 3}
    assert len(pk) == kinds["packet"] and r.summary["packets"]["sent"] * 2 == len(pk)  # two neighbours each
    assert len(ct) == kinds["control"] == r.summary["solves"]
    assert st["t"].max() == pytest.approx(3.0) and r.summary["sim_time_s"] == pytest.approx(3.0)
    output = (r.dir / "log.txt").read_text()  # progress=False: the processes' output is kept, not shown
    assert "[supervisor] supervisor: 3 agents ready" in output and "[agent 2]" in output
    again = dnmpc.load_run(r.dir)
    assert again.summary == r.summary and again.packets().equals(pk)


def test_same_summary_as_dnmpc_up_with_the_same_seed(triangle_run, triangle_sweep):
    # the sweep's cell 0 is `dnmpc up` (the CLI, in its own process) on the same scenario and seed
    out, table = triangle_sweep
    assert table.loc[0, "status"] == "ok" and table.loc[0, "network.delay.high"] == 0.6  # the shipped value
    cli = json.loads((out / "cell-0000" / "run" / "summary.json").read_text())
    api = triangle_run.summary
    assert set(cli) == set(api)
    for key in set(api) - set(TIMING_FIELDS):
        assert cli[key] == api[key], key
    assert table.loc[0, "min_separation"] == api["min_separation"]


def test_run_rejects_a_bad_clock_before_starting_anything():
    with pytest.raises(ValueError, match="clock"):
        dnmpc.run("scenarios/triangle.toml", clock="fast")
