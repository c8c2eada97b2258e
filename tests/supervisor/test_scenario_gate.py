"""The scenario gate: each broken variant of triangle.toml stops `dnmpc up` at load with one line naming
the file and the field, a non-zero exit, and no process started."""

from __future__ import annotations

import subprocess

import pytest

from supervisor import cli
from tests.helpers import scenario_variant

TRIANGLE = "scenarios/triangle.toml"
X0_2 = "x0 = [-14.489, -3.882, 0.7853981634, 1.414213562, 1.414213562, 0.0]"
EDGES = "undirected = [[1, 2], [1, 3], [2, 3]]"
NET = "v_max = 3.0 "
FAULT = '\n[[faults]]\nt = {t}\naction = "kill_agent"\nid = {id}\n'
END = "constraint_margin = 1e-4"

# (what, passage of triangle.toml, its replacement, the field the line must name)
CASES = [
    ("Nc above Np", "Nc = 8", "Nc = 30", "defaults.Nc"),
    ("edge to an unknown agent", EDGES, "undirected = [[1, 2], [1, 3], [2, 9]]", "graph.undirected.2"),
    ("self loop", EDGES, "undirected = [[1, 2], [1, 3], [2, 2]]", "graph.undirected.2"),
    ("edge of three ids", EDGES, "undirected = [[1, 2, 3]]", "graph.undirected.0"),
    ("x0 too short", X0_2, "x0 = [-14.489, -3.882, 0.78]", "agents.1.x0"),
    ("x0 with NaN", X0_2, "x0 = [nan, -3.882, 0.7853981634, 1.414213562, 1.414213562, 0.0]", "agents.1.x0.0"),
    ("x0 with a string", X0_2, 'x0 = ["a", -3.882, 0.7853981634, 1.414213562, 1.414213562, 0.0]', "agents.1.x0.0"),
    ("r_min infinite", "r_min = 5.0", "r_min = inf", "r_min"),
    ("duration infinite", "duration = 60.0", "duration = inf", "duration"),
    ("Np huge", "Np = 20", "Np = 100000", "defaults.Np"),
    ("one agent's Np huge", "id = 3\n", "id = 3\nNp = 5000\n", "agents.2.Np"),
    ("delay high below low", "low = 0.1, high = 0.6", "low = 0.6, high = 0.1", "network.delay.high"),
    ("pareto shape zero", 'dist = "uniform", low = 0.1, high = 0.6', 'dist = "pareto", low = 0.1, high = 0.0',
     "network.delay.high"),
    ("delay distribution unknown", 'dist = "uniform"', 'dist = "cauchy"', "network.delay.dist"),
    ("partition names an unknown agent", NET,
     "partitions = [{ start = 1.0, end = 2.0, groups = [[1, 2], [7]] }]\n" + NET, "network.partitions.0.groups.1"),
    ("partition ends before it starts", NET,
     "partitions = [{ start = 3.0, end = 2.0, groups = [[1, 2], [3]] }]\n" + NET, "network.partitions.0.end"),
    ("agent in two partition groups", NET,
     "partitions = [{ start = 1.0, end = 2.0, groups = [[1, 2], [2, 3]] }]\n" + NET, "network.partitions.0.groups.1"),
    ("link not an edge", NET, "links = [{ from = 2, to = 9, loss = 0.1 }]\n" + NET, "network.links.0"),
    ("link down interval reversed", NET, "links = [{ from = 2, to = 3, down = [[5.0, 1.0]] }]\n" + NET,
     "network.links.0.down.0"),
    ("loss above 1", NET, "loss = 1.5\n" + NET, "network.loss"),
    ("negative threshold", NET, "threshold = -1.0\n" + NET, "network.threshold"),
    ("unknown model", 'model = "auv"', 'model = "blimp"', "defaults.model"),
    ("unknown model parameter", 'model = "auv"', 'model = "auv"\nparams = { mass = 3.0 }', "defaults.params"),
    ("unknown plant parameter", 'model = "auv"', 'model = "auv"\nplant = { drag = 3.0 }', "defaults.plant"),
    ("codec nn:0", 'codec = "nnlm:8"', 'codec = "nn:0"', "codec"),
    ("codec cheb:-1", 'codec = "nnlm:8"', 'codec = "cheb:-1"', "codec"),
    ("codec zip", 'codec = "nnlm:8"', 'codec = "zip"', "codec"),
    ("codec degree above the horizon", 'codec = "nnlm:8"', 'codec = "cheb:30"', "codec"),
    ("T not a multiple of the plant step", "T = 0.1", "T = 0.105", "defaults.T"),
    ("Q of the wrong length", "Q = [0.1, 0.1, 1.0, 0.1, 0.1, 1.0]", "Q = [0.1, 0.1]", "defaults.Q"),
    ("R of the wrong length", "R = [0.01, 0.01]", "R = [0.01]", "defaults.R"),
    ("measurement noise of the wrong length", "R = [0.01, 0.01]", "R = [0.01, 0.01]\nmeasurement_noise = [0.1]",
     "defaults.measurement_noise"),
    ("1-D way-points", "waypoints = [[0.0, 0.0], [60.0, 60.0], [120.0, 0.0], [180.0, 60.0]]",
     "waypoints = [[0.0], [60.0], [120.0]]", "reference.waypoints.0"),
    ("negative speed", "speed = 2.0", "speed = -2.0", "reference.speed"),
    ("duplicate agent ids", "id = 3\n", "id = 2\n", "agents"),
    ("two leaders", "id = 2\n", 'id = 2\nrole = "leader"\n', "agents"),
    ("slot of three numbers", "slot = [0.0, 0.0]", "slot = [0.0, 0.0, 0.0]", "agents.0.slot"),
    ("clock drift too large", "drift = 2e-4", "drift = 0.5", "agents.1.clock.drift"),
    ("filter constant above 1", "filter_constant = 0.95", "filter_constant = 1.5", "defaults.filter_constant"),
    ("a misspelt field", "seed = 1\n", "seed = 1\nsead = 2\n", "sead"),
    ("fault on an unknown agent", END, END + FAULT.format(t=1.0, id=9), "faults.0.id"),
    ("fault after the end", END, END + FAULT.format(t=100.0, id=2), "faults.0.t"),
    ("not TOML", "name = \"triangle\"", "name = ", "not valid TOML"),
]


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
    from pathlib import Path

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
