"""Issue 11's outside attacker against a real lockstep run: a process with only zenoh and msgpack
connects to the run's endpoint and forges, replays and floods (tests/attacker.py). Nothing it sends is
applied: every process exits 0, the summary counts the refusals, and the plants fly exactly as in a
clean run of the same seed (run in this process: tests/supervisor/test_inprocess.py shows it is `dnmpc up`'s).
The run is the session's antipodal crossing of four agents (tests/crossing.py)."""

from __future__ import annotations

import ast
import json
import sys

from supervisor.runtime.recorder import read_events
from tests.crossing import ATTACKER, DURATION_S


def test_the_attacker_imports_only_zenoh_and_msgpack():
    tree = ast.parse(ATTACKER.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0}
    assert names - set(sys.stdlib_module_names) == {"zenoh", "msgpack"}


def test_outside_attacker_is_refused_and_changes_nothing(crossing):
    assert crossing.exit_code == 0, crossing.output[-3000:]
    assert crossing.attacker_exit_code == 0, crossing.attacker_stderr[-3000:]
    report = crossing.report
    sent = report["sent"]
    assert report["overheard"] > 0 and all(sent[k] > 0 for k in ("control", "plan", "measure", "deliver",
                                                                  "clock", "replay", "alive", "garbage"))

    summary = json.loads((crossing.attacked / "summary.json").read_text())
    assert summary["authenticated"] is True
    assert all(p["exit_code"] == 0 for p in summary["processes"]), summary["processes"]
    # the summary counts what arrived: at the supervisor by kind and sender, at the agents by kind
    rejected = summary["rejected"]
    by_kind = rejected["supervisor"]["by_kind"]
    assert {"control", "plan", "alive"} <= set(by_kind), by_kind
    assert {"9", "1", "2", "3"} <= set(by_kind["control"]) and "x" in by_kind["plan"], by_kind
    assert {"forged", "replayed", "invalid"} <= set(rejected["supervisor"]["by_reason"]), rejected
    agents = ("1", "2", "3", "4")
    for i in agents:  # every agent refused forged or replayed measurements and deliveries
        assert rejected["agents"][i].get("measure", 0) > 0 and rejected["agents"][i].get("deliver", 0) > 0, rejected
    assert rejected["agents"]["2"].get("clock", 0) + rejected["agents"]["1"].get("clock", 0) > 0, rejected
    assert rejected["total"] >= sum(rejected["agents"][i]["measure"] for i in agents)

    # nothing was applied: the plants, the controls and the packets' fates are those of the clean run
    a, c = read_events(crossing.attacked / "events.jsonl"), read_events(crossing.clean / "events.jsonl")
    states = lambda ev: [e["x"] for e in ev if e["ev"] == "state"]  # noqa: E731
    # sorted: the four agents' answers to an instant reach the supervisor in any order
    controls = lambda ev: sorted((e["t"], e["id"], e["u"], e["source"]) for e in ev if e["ev"] == "control")  # noqa: E731
    fates = lambda ev: sorted((e["t"], e["src"], e["dst"], e["fate"], e["delay"]) for e in ev if e["ev"] == "packet")  # noqa: E731
    assert len(states(c)) == 10 * DURATION_S + 1 and states(a) == states(c)  # T = 0.1 s, and the start
    assert controls(a) == controls(c) and fates(a) == fates(c)
    clean_summary = json.loads((crossing.clean / "summary.json").read_text())
    assert summary["packets"] == clean_summary["packets"] and summary["solves"] == clean_summary["solves"]
    assert clean_summary["rejected"]["total"] == 0
