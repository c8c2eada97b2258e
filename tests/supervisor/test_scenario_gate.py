"""The scenario gate: each broken variant of triangle.toml stops `dnmpc up` at load with one line naming
the file and the field, a non-zero exit, and no process started."""

from __future__ import annotations

import subprocess
import tomllib
from pathlib import Path

import pytest

from supervisor import cli
from tests.helpers import scenario_variant

TRIANGLE = "scenarios/triangle.toml"
# (what, passage of triangle.toml, its replacement, the field the line must name), kept as data
CASES = [(c["what"], p["old"], c["new"], c["field"])
         for p in tomllib.loads((Path(__file__).parent / "scenario_gate_cases.toml").read_text())["passage"]
         for c in p["cases"]]


@pytest.fixture
def popen_calls(monkeypatch):
    """Every process the command starts (recorded, then started as asked)."""
    calls = []
    real = subprocess.Popen

    def recording(*args, **kwargs):
        calls.append(args[0] if args else kwargs.get("args"))
        return real(*args, **kwargs)

    monkeypatch.setattr(subprocess, "Popen", recording)
    return calls


def test_there_are_at_least_thirty_cases():
    assert len(CASES) >= 30 and len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("what, old, new, field", CASES, ids=[c[0] for c in CASES])
def test_broken_scenario_stops_at_load(what, old, new, field, tmp_path, capsys, popen_calls):
    path = scenario_variant(tmp_path, TRIANGLE, old, new)
    out = tmp_path / "run"
    code = cli.main(["up", str(path), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0
    assert len(err) == 1, err
    assert str(path) in err[0] and field in err[0], err[0]
    assert len(err[0]) < 300  # no long arrays echoed
    assert popen_calls == [] and not out.exists()


def test_the_shipped_scenarios_pass_the_gate():
    from supervisor.scenario.files import load_any
    from supervisor.scenario.schema import FleetScenario

    fleets = [p for p in sorted(Path("scenarios").glob("*.toml")) if isinstance(load_any(p), FleetScenario)]
    assert len(fleets) >= 2


@pytest.mark.parametrize("args, match", [
    (["--duration", "inf"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--clock", "wall", "--rtf", "inf"], "--rtf"),
    (["--rtf", "nan"], "--rtf"),
])
def test_cli_numbers_must_be_finite(args, match, tmp_path, capsys, popen_calls):
    code = cli.main(["up", TRIANGLE, "--out", str(tmp_path / "run"), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and match in err[0], err
    assert popen_calls == []


def test_unwritable_out_is_found_before_any_process(tmp_path, capsys, popen_calls):
    blocker = tmp_path / "file"
    blocker.write_text("")
    for out in (blocker / "run", blocker):  # under a file; a file itself
        code = cli.main(["up", TRIANGLE, "--out", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code != 0 and len(err) == 1 and "--out" in err[0] and str(out) in err[0], err
    assert popen_calls == []


def test_report_of_a_log_line_without_ev_is_one_line(tmp_path, capsys):
    (tmp_path / "events.jsonl").write_text('{"ev": "stop", "t": 1.0}\n{"t": 2.0}\n')
    assert cli.main(["report", str(tmp_path)]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "events.jsonl:2: not an event" in err[0], err


def test_a_constant_delay_needs_no_high():
    """Only uniform delays read high as a bound (constant: low alone), so high = 0 is no fault there."""
    from supervisor.scenario.files import read_document, validate

    doc = read_document(TRIANGLE)
    doc["network"]["delay"] = {"dist": "constant", "low": 0.5}
    assert validate(doc, "x").network.delay.low == 0.5
