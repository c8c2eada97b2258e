"""Live fault requests reach a real supervisor over loopback Zenoh, sealed under the run's key: network
faults are applied to its emulator and recorded as requested; requests for what does not exist or
cannot happen are refused and counted; unsigned, forged and replayed ones are refused, counted and do
nothing."""

from __future__ import annotations

import os
import time
from contextlib import contextmanager

import numpy as np

from bus.envelope import Sealer
from bus.keys import RunKeys
from bus.messages import FaultRequest, encode_fault_request
from bus.session import connector, listener, open_session, publisher
from bus.transport import ZenohTransport
from supervisor.runtime.loop import Supervisor
from supervisor.runtime.network.link_model import Fate
from supervisor.scenario.files import load_fleet
from supervisor.scenario.fleet_config import supervisor_config

READY_TIMEOUT_S = 20.0
KEY = os.urandom(32)  # the run's
WHERE = RunKeys("req").fault_requests()


@contextmanager
def supervisor_and_client(endpoint, tmp_path):
    """A keyed supervisor of the triangle (no agents: nothing runs) and a client's publisher of fault
    requests, once the supervisor hears it (subscriptions propagate asynchronously)."""
    cfg = supervisor_config(load_fleet("scenarios/triangle.toml"), endpoint, "req", tmp_path, 1, 3.0)
    with open_session(listener(endpoint)) as own, open_session(connector(endpoint)) as client:
        sup = Supervisor(cfg, ZenohTransport(own), KEY)
        pub = publisher(client, WHERE)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while sup.requests.inbox.get(timeout=0.05) is None:
            assert time.monotonic() < deadline, "the supervisor never heard a request"
            pub.put(b"probe")
        time.sleep(0.3)
        sup.requests.inbox.drain()  # the probes
        try:
            yield sup, pub
        finally:
            sup.requests.close()
            sup.exchange.inbox.close()
            sup.rec.close()


def take_until(sup, done) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not done():
        assert time.monotonic() < deadline, (sup.faults.log, sup.boundary.rejected())
        sup._requested(1.0)
        time.sleep(0.05)
    time.sleep(0.3)
    sup._requested(1.0)  # whatever else arrived


def refused(sup) -> dict:
    return sup.boundary.rejected()["supervisor"]["by_kind"].get("fault_request", {})


def test_requests_cut_links_and_partition_and_bad_ones_are_refused(endpoint, tmp_path):
    sealer = Sealer(KEY)
    with supervisor_and_client(endpoint, tmp_path) as (sup, pub):
        for r in [FaultRequest(1, "cut_link", id=1, to=2, seconds=2.0), FaultRequest(2, "partition", id=3, seconds=1.0),
                  FaultRequest(3, "restart_agent", id=2), FaultRequest(4, "kill_agent", id=9),
                  FaultRequest(5, "cut_link", id=1, to=1, seconds=1.0)]:
            pub.put(sealer.seal(WHERE, encode_fault_request(r)))
        pub.put(sealer.seal(WHERE, b"\x93junk"))
        take_until(sup, lambda: len(sup.faults.log) >= 2 and refused(sup).get("client", 0) >= 4)
    assert sup.faults.log == [
        {"t": 1.0, "action": "link_down", "end": 3.0, "from": 1, "to": 2, "requested": True},
        {"t": 1.0, "action": "partition", "end": 2.0, "groups": [[3], [1, 2]], "requested": True}]
    assert sup.faults.down == set()  # the restart of a running agent and the kill of a missing one refused
    assert refused(sup) == {"client": 4}  # those two, the self link and the junk
    assert sup.boundary.rejected()["supervisor"]["by_reason"] == {"invalid": 3, "malformed": 1}
    rng = np.random.default_rng(0)
    assert sup.net.links[(1, 2)].sample(rng, 2.5)[0] is Fate.lost_link  # cut from 1 to 3 s
    assert sup.net.links[(2, 1)].sample(rng, 2.5)[0] is not Fate.lost_link  # one direction only
    for link in [(3, 1), (1, 3), (2, 3), (3, 2)]:
        assert sup.net.links[link].sample(rng, 1.5)[0] is Fate.lost_link, link
        assert sup.net.links[link].sample(rng, 2.0)[0] is not Fate.lost_link, link  # [start, end)
    assert sup.cfg.links[(1, 2)].down == ()  # the configuration stays as the scenario said


def test_unsigned_forged_and_replayed_requests_are_refused_counted_and_do_nothing(endpoint, tmp_path):
    good = Sealer(KEY).seal(WHERE, encode_fault_request(FaultRequest(1, "cut_link", id=1, to=2, seconds=2.0)))
    isolate = encode_fault_request(FaultRequest(2, "partition", id=3, seconds=1.0))
    with supervisor_and_client(endpoint, tmp_path) as (sup, pub):
        pub.put(good)  # sealed under the run key: carried out
        pub.put(Sealer(None).seal(WHERE, isolate))  # an outside client without the key: unsigned
        pub.put(Sealer(os.urandom(32)).seal(WHERE, isolate))  # under another key: forged
        pub.put(good)  # overheard and sent again: a replay
        take_until(sup, lambda: refused(sup).get("client", 0) >= 3)
    assert sup.faults.log == [{"t": 1.0, "action": "link_down", "end": 3.0, "from": 1, "to": 2, "requested": True}]
    assert refused(sup) == {"client": 3}
    assert sup.boundary.rejected()["supervisor"]["by_reason"] == {"forged": 2, "replayed": 1}
    rng = np.random.default_rng(0)
    for link in [(3, 1), (1, 3), (2, 3), (3, 2)]:  # no partition of agent 3
        assert sup.net.links[link].sample(rng, 1.5)[0] is not Fate.lost_link, link
    assert sup.net.links[(1, 2)].down == ((1.0, 3.0),)  # the one authentic cut, once
