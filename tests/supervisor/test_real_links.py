"""The scenario's real links ([[network.links]] agent = I): a bad entry is one line naming it, and
`dnmpc up` refuses them (they need `dnmpc cluster up`)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from supervisor.scenario.files import load_any
from supervisor.scenario.fleet_config import supervisor_config
from supervisor.scenario.schema import ScenarioError
from tests.helpers import scenario_variant


def _with_link(tmp_path, link: str):
    return scenario_variant(tmp_path, "scenarios/triangle.toml", "[uncertainty]",
                            f"[[network.links]]\n{link}\n\n[uncertainty]")


@pytest.mark.parametrize("link, match", [
    ("agent = 3\ncut = [[2.0, 1.0]]", r"network\.links\.0: .*cut\.0: expected \[start, end\] with 0 <= start < end"),
    ("agent = 3\ncut = [[1.0, 3.0], [2.0, 4.0]]", r"cut\.1: \[2\.0, 4\.0\] starts before the previous cut ends"),
    ("agent = 3\nloss = 0.5", r"agent 3's real link takes only cut and bandwidth_kbit"),
    ("from = 1\nto = 3\ncut = [[1.0, 2.0]]", r"cut and bandwidth_kbit belong to an agent's real link"),
    ("agent = 3\nbandwidth_kbit = 0", r"network\.links\.0\.bandwidth_kbit"),
    ("agent = 9\ncut = [[1.0, 2.0]]", r"network\.links: agent = 9: no such agent"),
    ("cut = [[1.0, 2.0]]", r"a link needs from and to \(an emulated link\) or agent \(a real one\)"),
])
def test_bad_real_link_names_its_field(tmp_path, link, match):
    with pytest.raises(ScenarioError, match=match):
        load_any(_with_link(tmp_path, link))


def test_real_links_need_the_cluster(tmp_path):
    sc = load_any(_with_link(tmp_path, "agent = 3\ncut = [[1.0, 3.0]]\nbandwidth_kbit = 500"))
    assert sc.real_links[3].cut == [[1.0, 3.0]] and sc.real_links[3].bandwidth_kbit == 500
    with pytest.raises(ScenarioError, match=r"agent = 3: a real link \(cut, bandwidth_kbit\) needs `dnmpc cluster up`"):
        supervisor_config(sc, "tcp/127.0.0.1:7447", "r", tmp_path, 1, 1.0)
    cfg = supervisor_config(sc, "tcp/127.0.0.1:7447", "r", tmp_path, 1, 1.0, netns_tag="dnmpc-1-2")
    assert [tuple(c) for c in cfg.real_links.cuts] == [(3, 1.0, 3.0)] and cfg.real_links.bandwidth_kbit == {3: 500}
    assert set(cfg.links) == {(1, 2), (2, 1), (1, 3), (3, 1), (2, 3), (3, 2)}  # emulated links as before


def test_dnmpc_up_refuses_them_in_one_line(tmp_path):
    path = _with_link(tmp_path, "agent = 3\ncut = [[1.0, 3.0]]")
    p = subprocess.run([sys.executable, "-m", "supervisor.cli", "up", str(path), "--out", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and p.stderr.splitlines() == [
        "dnmpc: error: triangle: network.links: agent = 3: a real link (cut, bandwidth_kbit) needs `dnmpc cluster up` "
        "(network namespaces)"]
