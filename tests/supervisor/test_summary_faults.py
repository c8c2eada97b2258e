"""summary.faults: the scenario's network faults and those requested live, each with the packets it cost."""

from __future__ import annotations

import dnmpc
from supervisor.reports.summary import faults


def lost(t, src, dst):
    return {"ev": "packet", "t": t, "src": src, "dst": dst, "fate": "lost_link"}


def test_scheduled_and_requested_network_faults_count_their_lost_packets():
    sc = dnmpc.Scenario.load("scenarios/triangle.toml").with_(
        **{"network.partitions": [{"start": 1.0, "end": 2.0, "groups": [[1], [2, 3]]}]}).spec
    events = [lost(1.5, 1, 2), lost(1.5, 2, 1), lost(3.2, 1, 3), lost(3.4, 3, 1), lost(4.0, 1, 3),
              {"ev": "packet", "t": 3.3, "src": 1, "dst": 3, "fate": "delivered"}]
    requested = {"t": 3.0, "action": "link_down", "end": 4.0, "from": 1, "to": 3, "requested": True}
    kill = {"t": 0.5, "action": "kill_agent", "id": 2}
    out = faults(events, sc, [kill, requested])
    assert [f["action"] for f in out] == ["kill_agent", "partition", "link_down"]  # by time
    assert out[1]["lost_link"] == 2  # both packets inside [1, 2)
    assert out[2]["lost_link"] == 1 and out[2]["requested"]  # 1 -> 3 within [3, 4): not 3 -> 1, not at 4.0
    assert "lost_link" not in out[0]
