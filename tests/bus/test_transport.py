"""Real Zenoh on loopback: in-process sessions and a two-process exchange."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from bus.keys import RunKeys
from bus.packet import decode_packet, encode_packet
from bus.session import connector, listener, open_session, publisher
from bus.transport import Inbox, ZenohTransport
from tests.bus.test_packet import make_packet

READY_TIMEOUT_S = 20.0


def test_keys_are_built_in_one_place():
    k = RunKeys("run-1")
    assert k.plan(3) == "dnmpc/run-1/plan/3"
    assert k.deliver(0) == "dnmpc/run-1/deliver/0"
    assert k.parse_id(k.measure(12)) == 12
    assert k.alive("agent", 2) == "dnmpc/run-1/alive/agent/2"
    for bad in ["", "a/b", "a*", "x" * 65]:
        with pytest.raises(ValueError, match="run:"):
            RunKeys(bad)
    with pytest.raises(ValueError, match="agent id"):
        k.plan(-1)
    with pytest.raises(ValueError, match="role"):
        k.alive("boss", 0)


def test_inbox_times_out_and_drains(endpoint):
    keys = RunKeys("inbox")
    with open_session(listener(endpoint)) as a, open_session(connector(endpoint)) as b:
        inbox = Inbox(ZenohTransport(b), keys.plans())
        pub = publisher(a, keys.plan(5))
        assert inbox.get(timeout=0.05) is None
        # Subscriptions propagate asynchronously: publish until the first arrives.
        deadline = time.monotonic() + READY_TIMEOUT_S
        while (first := inbox.get(timeout=0.05)) is None:
            assert time.monotonic() < deadline, "subscription never became active"
            pub.put(b"probe")
        inbox.drain()
        for k in range(5):
            pub.put(bytes([k]))
        got = []
        while len(got) < 5:
            item = inbox.get(timeout=5.0)
            assert item is not None
            got.append(item)
        assert first[0] == "dnmpc/inbox/plan/5"
        assert [p for _, p in got] == [bytes([k]) for k in range(5)]
        inbox.close()


@pytest.mark.integration
def test_two_process_exchange(endpoint):
    """A child OS process decodes each packet and echoes it; order and content survive."""
    keys = RunKeys("twoproc")
    with open_session(listener(endpoint)) as session:
        pongs = Inbox(ZenohTransport(session), keys.deliver(0))
        ping = publisher(session, keys.plan(1))
        ready = session.liveliness().declare_subscriber(keys.alive("bench", 1), history=True)
        child = subprocess.Popen([sys.executable, "-m", "benchmarks.bus", "--echo", endpoint, "--run", keys.run])
        try:
            deadline = time.monotonic() + READY_TIMEOUT_S
            while ready.try_recv() is None:
                assert child.poll() is None, "echo process died"
                assert time.monotonic() < deadline, "echo process never declared its token"
                time.sleep(0.01)
            sent = []
            for seq in range(20):
                pkt = make_packet(relay=seq % 2 == 0)
                pkt = type(pkt)(agent_id=pkt.agent_id, seq=seq, plan=pkt.plan, relay=pkt.relay, goals=pkt.goals)
                ping.put(encode_packet(pkt))
                sent.append(pkt)
            got = []
            for _ in sent:
                item = pongs.get(timeout=10.0)
                assert item is not None, "echo did not answer"
                got.append(decode_packet(item[1]))
            assert got == sent
            ping.put(b"stop")
            assert child.wait(timeout=20) == 0
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
