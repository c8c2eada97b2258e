"""summary.json's types: what its writers cannot get wrong."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from supervisor.reports.summary_schema import PartialSummary, Summary, read_summary

PARTIAL = {"scenario": "triangle", "seed": 1, "clock": "lockstep", "sim_time_s": 2.0,
           "faults": [{"t": 2.0, "action": "kill_supervisor"}],
           "processes": [{"role": "supervisor", "id": 0, "pid": 10, "exit_code": -9}]}


def test_a_partial_summary_round_trips_and_is_never_complete(tmp_path):
    path = tmp_path / "summary.json"
    PartialSummary(**PARTIAL).write(path)
    assert list(tmp_path.iterdir()) == [path]  # written by rename: no temp file left
    again = read_summary(path)
    assert isinstance(again, PartialSummary) and again.complete is False
    assert json.loads(path.read_text()) == {**PARTIAL, "complete": False}


def test_a_complete_summary_must_have_every_contract_field(tmp_path):
    with pytest.raises(ValidationError, match="n_agents"):
        Summary(**PARTIAL)
    path = tmp_path / "summary.json"
    path.write_text(json.dumps({**PARTIAL, "complete": True}))
    with pytest.raises(ValidationError, match="min_separation"):
        read_summary(path)


def test_processes_keep_only_what_is_known():
    s = PartialSummary(**{**PARTIAL, "processes": [{"role": "agent", "id": 1, "pid": 11, "exit_code": 0,
                                                      "first_solve_s": 0.9}]})
    assert s.model_dump()["processes"] == [{"role": "agent", "id": 1, "pid": 11, "exit_code": 0,
                                            "first_solve_s": 0.9}]
    with pytest.raises(ValidationError, match="colour"):
        PartialSummary(**{**PARTIAL, "processes": [{"role": "agent", "id": 1, "pid": 11, "colour": "red"}]})
