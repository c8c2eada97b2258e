"""Issue 11's outside attacker against a real lockstep run: a process with only zenoh and msgpack
connects to the run's endpoint and forges, replays and floods (tests/attacker.py). Nothing it sends is
applied: every process exits 0, the summary counts the refusals, and the plants fly exactly as in a
clean run of the same seed (run in this process: tests/supervisor/test_inprocess.py shows it is `dnmpc up`'s)."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from benchmarks.transitions import run_trial
from supervisor.runtime.recorder import read_events
from supervisor.scenario.files import read_document

ATTACKER = Path(__file__).parent / "attacker.py"
RUN_TIMEOUT_S = 300
# 8 s: the attacker connects only once the launcher names its endpoint; since the agents start
# without torch (nnlm:8), a 3 s run on a loaded machine ended once before it had sent anything.
DURATION_S = 8
ARGS = ["scenarios/triangle.toml", "--duration", str(DURATION_S), "--seed", "1"]


def up(out: Path) -> list[str]:
    return [sys.executable, "-m", "supervisor.cli", "up", *ARGS, "--out", str(out), "--no-figures"]


def test_the_attacker_imports_only_zenoh_and_msgpack():
    tree = ast.parse(ATTACKER.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0}
    assert names - set(sys.stdlib_module_names) == {"zenoh", "msgpack"}


@pytest.mark.integration
def test_outside_attacker_is_refused_and_changes_nothing(tmp_path):
    clean = tmp_path / "clean"  # the same lockstep run in this process, as `dnmpc up` runs it (test_inprocess)
    clean.mkdir()
    run_trial({**read_document(ARGS[0]), "duration": DURATION_S, "seed": 1}, clean)

    run = subprocess.Popen(up(tmp_path / "attacked"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    endpoint = None
    for line in run.stderr:  # the launcher names its endpoint first
        lines.append(line)
        if m := re.search(r"dnmpc up: run \S+ on (\S+)", line):
            endpoint = m.group(1)
            break
    assert endpoint, "".join(lines)
    pump = threading.Thread(target=lambda: lines.extend(run.stderr), daemon=True)
    pump.start()
    attacker = subprocess.run([sys.executable, str(ATTACKER), endpoint], capture_output=True, text=True,
                              timeout=RUN_TIMEOUT_S)
    assert run.wait(timeout=RUN_TIMEOUT_S) == 0, "".join(lines)[-3000:]
    run.stdout.read()
    pump.join(timeout=10)
    assert attacker.returncode == 0, attacker.stderr[-3000:]
    report = json.loads(attacker.stdout.strip().splitlines()[-1])
    sent = report["sent"]
    assert report["overheard"] > 0 and all(sent[k] > 0 for k in ("control", "plan", "measure", "deliver",
                                                                  "clock", "replay", "alive", "garbage"))

    summary = json.loads((tmp_path / "attacked" / "summary.json").read_text())
    assert summary["authenticated"] is True
    assert all(p["exit_code"] == 0 for p in summary["processes"]), summary["processes"]
    # the summary counts what arrived: at the supervisor by kind and sender, at the agents by kind
    rejected = summary["rejected"]
    by_kind = rejected["supervisor"]["by_kind"]
    assert {"control", "plan", "alive"} <= set(by_kind), by_kind
    assert {"9", "1", "2", "3"} <= set(by_kind["control"]) and "x" in by_kind["plan"], by_kind
    assert {"forged", "replayed", "invalid"} <= set(rejected["supervisor"]["by_reason"]), rejected
    for i in ("1", "2", "3"):  # every agent refused forged or replayed measurements and deliveries
        assert rejected["agents"][i].get("measure", 0) > 0 and rejected["agents"][i].get("deliver", 0) > 0, rejected
    assert rejected["agents"]["2"].get("clock", 0) + rejected["agents"]["1"].get("clock", 0) > 0, rejected
    assert rejected["total"] >= sum(rejected["agents"][i]["measure"] for i in ("1", "2", "3"))

    # nothing was applied: the plants, the controls and the packets' fates are those of the clean run
    a, c = read_events(tmp_path / "attacked" / "events.jsonl"), read_events(tmp_path / "clean" / "events.jsonl")
    states = lambda ev: [e["x"] for e in ev if e["ev"] == "state"]  # noqa: E731
    controls = lambda ev: [(e["t"], e["id"], e["u"], e["source"]) for e in ev if e["ev"] == "control"]  # noqa: E731
    fates = lambda ev: sorted((e["t"], e["src"], e["dst"], e["fate"], e["delay"]) for e in ev if e["ev"] == "packet")  # noqa: E731
    assert len(states(c)) == 10 * DURATION_S + 1 and states(a) == states(c)  # T = 0.1 s, and the start
    assert controls(a) == controls(c) and fates(a) == fates(c)
    clean_summary = json.loads((tmp_path / "clean" / "summary.json").read_text())
    assert summary["packets"] == clean_summary["packets"] and summary["solves"] == clean_summary["solves"]
    assert clean_summary["rejected"]["total"] == 0
