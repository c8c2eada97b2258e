"""The fault schedule of a scenario: a bad entry is one line naming it."""

from __future__ import annotations

import pytest

from supervisor.scenario.files import load_any
from supervisor.scenario.schema import ScenarioError
from tests.helpers import scenario_variant


@pytest.mark.parametrize("fault, match", [
    ('t = 1.0\naction = "kill_agent"', r"faults\.0\.id: kill_agent needs an agent id"),
    ('t = 1.0\naction = "kill_agent"\nid = 9', r"faults\.0\.id: kill_agent needs an agent id \(ids \[1, 2, 3\]\)"),
    ('t = 4.0\naction = "kill_agent"\nid = 2\nrestart_at = 3.0', r"faults\.0\.restart_at: must come after t = 4\.0"),
    ('t = 1.0\naction = "stall_supervisor"\nid = 2', r"faults\.0: stall_supervisor takes no id"),
    ('t = 1.0\naction = "reboot"', r"faults\.0\.action"),
    ('t = -1.0\naction = "kill_supervisor"', r"faults\.0\.t"),
])
def test_bad_fault_names_its_field(tmp_path, fault, match):
    path = scenario_variant(tmp_path, "scenarios/triangle.toml", "[uncertainty]",
                            f"[[faults]]\n{fault}\n\n[uncertainty]")
    with pytest.raises(ScenarioError, match=match):
        load_any(path)


def test_overlapping_kills_of_one_agent_are_refused(tmp_path):
    faults = ('[[faults]]\nt = 1.0\naction = "kill_agent"\nid = 2\nrestart_at = 5.0\n\n'
              '[[faults]]\nt = 3.0\naction = "kill_agent"\nid = 2\n\n')
    path = scenario_variant(tmp_path, "scenarios/triangle.toml", "[uncertainty]", faults + "[uncertainty]")
    with pytest.raises(ScenarioError, match="agent 2 is killed at 3.0 while still down since 1.0"):
        load_any(path)
    ok = faults.replace("t = 3.0", "t = 5.0")  # after its restart: allowed
    assert len(load_any(scenario_variant(tmp_path, "scenarios/triangle.toml", "[uncertainty]", ok + "[uncertainty]",
                                         name="ok.toml")).faults) == 2
