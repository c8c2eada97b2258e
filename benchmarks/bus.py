"""`dnmpc bench bus`: round trip of operating-point packets between two OS processes.

The parent opens a listening Zenoh session on loopback and starts an echo
process (a real `python -m benchmarks.bus` subprocess) that decodes every
packet it receives (as an agent would) and sends the bytes back. Each round
trip is timed from before encoding to after decoding the echo.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from benchmarks.trajectories import auv_plans
from bus.codecs import codec_from_spec
from bus.keys import RunKeys
from bus.packet import Packet, Plan, decode_packet, encode_packet
from bus.session import connector, free_endpoint, listener, open_session, publisher
from bus.transport import Inbox, ZenohTransport

ROUND_TRIPS = 2000
WARMUP = 200
READY_TIMEOUT_S = 20.0
REPLY_TIMEOUT_S = 5.0
CODEC = "nn:8"


def operating_point_payload() -> tuple[Plan, bytes]:
    times, states = auv_plans(1, 40)[0]  # one real NMPC plan, n = 6, 40 samples
    codec = codec_from_spec(CODEC)
    payload = codec.encode(times, states)
    plan = Plan(stamp=float(times[0]), T=0.1, np=40, n=6, codec_id=codec.codec_id,
                codec_param=codec.param, payload=payload)
    return plan, payload


def echo(endpoint: str, run: str) -> int:
    """The echo process: decode each ping, send its bytes back as the pong."""
    keys = RunKeys(run)
    with open_session(connector(endpoint)) as session:
        inbox = Inbox(ZenohTransport(session), keys.plan(1))
        pong = publisher(session, keys.deliver(0))
        token = session.liveliness().declare_token(keys.alive("bench", 1))
        while True:
            item = inbox.get(timeout=READY_TIMEOUT_S)
            if item is None or item[1] == b"stop":
                break
            decode_packet(item[1])
            pong.put(item[1])
        token.undeclare()
    return 0


def run(round_trips: int = ROUND_TRIPS) -> dict:
    endpoint = free_endpoint()
    keys = RunKeys(f"bench-{os.getpid()}")
    plan, _ = operating_point_payload()
    with open_session(listener(endpoint)) as session:
        pongs = Inbox(ZenohTransport(session), keys.deliver(0))
        ping = publisher(session, keys.plan(1))
        ready = session.liveliness().declare_subscriber(keys.alive("bench", 1), history=True)
        child = subprocess.Popen(
            [sys.executable, "-m", "benchmarks.bus", "--echo", endpoint, "--run", keys.run],
        )
        try:
            deadline = time.monotonic() + READY_TIMEOUT_S
            while ready.try_recv() is None:
                if time.monotonic() > deadline or child.poll() is not None:
                    raise RuntimeError("bench bus: echo process did not become ready")
                time.sleep(0.01)
            rtts = []
            start = None
            for k in range(WARMUP + round_trips):
                if k == WARMUP:
                    start = time.perf_counter()
                t0 = time.perf_counter()
                ping.put(encode_packet(Packet(agent_id=1, seq=k, plan=plan)))
                item = pongs.get(timeout=REPLY_TIMEOUT_S)
                if item is None:
                    raise RuntimeError(f"bench bus: no echo for packet {k} within {REPLY_TIMEOUT_S} s")
                got = decode_packet(item[1])
                t1 = time.perf_counter()
                if got.seq != k:
                    raise RuntimeError(f"bench bus: echo of packet {got.seq} where {k} was expected")
                if k >= WARMUP:
                    rtts.append(t1 - t0)
            elapsed = time.perf_counter() - start
            ping.put(b"stop")
            child.wait(timeout=10)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
    rtt_us = 1e6 * np.array(rtts)
    return {
        "rtt_us": {"p50": float(np.percentile(rtt_us, 50)), "p99": float(np.percentile(rtt_us, 99)),
                   "max": float(rtt_us.max())},
        "msgs_per_s": 2 * round_trips / elapsed,
        "packet_bytes": len(encode_packet(Packet(agent_id=1, seq=0, plan=plan))),
        "round_trips": round_trips,
        "codec": CODEC,
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--echo", required=True)
    parser.add_argument("--run", required=True)
    args = parser.parse_args()
    sys.exit(echo(args.echo, args.run))


def table(result: dict) -> str:
    rtt = result["rtt_us"]
    return (f"rtt p50 {rtt['p50']:.0f} us, p99 {rtt['p99']:.0f} us, "
            f"{result['msgs_per_s']:.0f} msgs/s, {result['packet_bytes']} B per packet")
