"""Live fault requests reach a real supervisor over loopback Zenoh: network faults are applied to its
emulator and recorded as requested; requests for what does not exist or cannot happen are refused."""

from __future__ import annotations

import time

import numpy as np

from bus.keys import RunKeys
from bus.messages import FaultRequest, encode_fault_request
from bus.session import connector, listener, open_session, publisher
from supervisor.runtime.loop import Supervisor
from supervisor.runtime.network.link_model import Fate
from supervisor.scenario.fleet_config import supervisor_config
from supervisor.scenario.schema import load_fleet

READY_TIMEOUT_S = 20.0


def test_requests_cut_links_and_partition_and_bad_ones_are_refused(endpoint, tmp_path):
    sc = load_fleet("scenarios/triangle.toml")
    cfg = supervisor_config(sc, endpoint, "req", tmp_path, 1, 3.0)
    with open_session(listener(endpoint)) as own, open_session(connector(endpoint)) as client:
        sup = Supervisor(cfg, own)
        pub = publisher(client, RunKeys("req").fault_requests())
        probe = encode_fault_request(FaultRequest(seq=0, action="kill_agent", id=99))  # refused: no agent 99
        deadline = time.monotonic() + READY_TIMEOUT_S
        while sup.requests.get(timeout=0.05) is None:  # subscriptions propagate asynchronously
            assert time.monotonic() < deadline, "the supervisor never heard a request"
            pub.put(probe)
        sup.requests.drain()
        for r in [FaultRequest(1, "cut_link", id=1, to=2, seconds=2.0), FaultRequest(2, "partition", id=3, seconds=1.0),
                  FaultRequest(3, "restart_agent", id=2), FaultRequest(4, "kill_agent", id=9),
                  FaultRequest(5, "cut_link", id=1, to=1, seconds=1.0)]:
            pub.put(encode_fault_request(r))
        pub.put(b"\x93junk")
        deadline = time.monotonic() + READY_TIMEOUT_S
        while len(sup.faults.log) < 2:
            assert time.monotonic() < deadline, sup.faults.log
            sup._requested(1.0)
            time.sleep(0.05)
        time.sleep(0.3)
        sup._requested(1.0)  # whatever else arrived: all refused
        sup.requests.close()
        sup.inbox.close()
        sup.rec.close()
    assert sup.faults.log == [
        {"t": 1.0, "action": "link_down", "end": 3.0, "from": 1, "to": 2, "requested": True},
        {"t": 1.0, "action": "partition", "end": 2.0, "groups": [[3], [1, 2]], "requested": True}]
    assert sup.faults.down == set()  # the restart of a running agent and the kill of a missing one refused
    rng = np.random.default_rng(0)
    assert sup.net.links[(1, 2)].sample(rng, 2.5)[0] is Fate.lost_link  # cut from 1 to 3 s
    assert sup.net.links[(2, 1)].sample(rng, 2.5)[0] is not Fate.lost_link  # one direction only
    for link in [(3, 1), (1, 3), (2, 3), (3, 2)]:
        assert sup.net.links[link].sample(rng, 1.5)[0] is Fate.lost_link, link
        assert sup.net.links[link].sample(rng, 2.0)[0] is not Fate.lost_link, link  # [start, end)
    assert cfg.links[(1, 2)].down == ()  # the configuration stays as the scenario said
