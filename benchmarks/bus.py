"""`dnmpc bench bus`: round trip of operating-point packets between two OS processes, and the cost
of the run's authentication.

The parent opens a listening Zenoh session on loopback and starts an echo
process (a real `python -m benchmarks.bus` subprocess) that opens every
envelope and decodes its packet (as an agent would) and sends it back in an
envelope of its own. Each round trip is timed from before encoding to after
decoding the echo. Both processes hold a fresh run key (a 0600 key file).

The authentication overhead is measured in this one process as a ratio:
encode + decode of the same packet with and without the envelope (tag and
replay checks), each as its path needs it (an insecure run's packet with its
CRC, a keyed run's without: the tag covers it), in alternating blocks, so that a shared machine's load
affects both alike; the ratios of neighbouring blocks (p10-p90) show how far
the load moved them. A third variant in the same blocks, the keyed path's
packet work and its two bare tags with no framing around them, is the floor
the authenticated path cannot go under with this MAC (decisions D92; since D99 the envelope's own
compiled BLAKE2b, one call a tag).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.trajectories import auv_plans
from bus.codecs import codec_from_spec
from bus.envelope import TAG_BYTES, EnvelopeError, Opener, Prekeyed, Sealer
from bus.keys import RunKeys
from bus.packet import Packet, Plan, decode_packet, encode_packet
from bus.run_key import read_key_file, write_key_file
from bus.session import connector, free_endpoint, listener, open_session, publisher
from bus.transport import Inbox, ZenohTransport

ROUND_TRIPS = 2000
WARMUP = 200
READY_TIMEOUT_S = 20.0
REPLY_TIMEOUT_S = 5.0
CODEC = "nn:8"
AUTH_BLOCKS = 40  # alternating blocks of each variant
AUTH_BLOCK = 500  # encode + decode pairs per block


def operating_point_payload() -> tuple[Plan, bytes]:
    times, states = auv_plans(1, 40)[0]  # one real NMPC plan, n = 6, 40 samples
    codec = codec_from_spec(CODEC)
    payload = codec.encode(times, states)
    plan = Plan(stamp=float(times[0]), T=0.1, np=40, n=6, codec_id=codec.codec_id,
                codec_param=codec.param, payload=payload)
    return plan, payload


def echo(endpoint: str, run: str, key_file: str) -> int:
    """The echo process: open and decode each ping, send its packet back as the pong."""
    keys = RunKeys(run)
    key = read_key_file(key_file)
    sealer, opener = Sealer(key), Opener(key)
    with open_session(connector(endpoint)) as session:
        inbox = Inbox(ZenohTransport(session), keys.plan(1))
        pong = publisher(session, keys.deliver(0))
        token = session.liveliness().declare_token(keys.alive("bench", 1))
        while True:
            item = inbox.get(timeout=READY_TIMEOUT_S)
            if item is None:
                break
            try:
                packet = opener.open(item[0], item[1])
            except EnvelopeError as exc:  # a benchmark has no use for a bad ping: it ends
                print(f"bench bus echo: ping refused: {exc}", file=sys.stderr)
                return 1
            if packet == b"stop":
                break
            decode_packet(packet, tagged=True)
            pong.put(sealer.seal(keys.deliver(0), packet))
        token.undeclare()
    return 0


def auth_overhead(plan: Plan, key: bytes) -> dict:
    """Per-packet encode + decode in microseconds, without and with the envelope, and their ratio."""
    key_expr = RunKeys("bench").plan(1)
    sealer, opener = Sealer(key), Opener(key)

    def plain(k: int) -> None:
        decode_packet(encode_packet(Packet(agent_id=1, seq=k, plan=plan)))

    def sealed(k: int) -> None:  # as in a keyed run: the packet without its CRC, which the tag covers
        frame = sealer.seal(key_expr, encode_packet(Packet(agent_id=1, seq=k, plan=plan), tagged=True))
        decode_packet(opener.open(key_expr, frame), tagged=True)

    # The floor under `sealed`: its packet work and its two tags (the sender's, the receiver's) over a frame
    # of its size, with none of the envelope's framing (seq, clock, header, slices, compare, replay check).
    keyed = Prekeyed(key, key_expr)
    covered = sealer.seal(key_expr, encode_packet(Packet(agent_id=1, seq=0, plan=plan), tagged=True))[:-TAG_BYTES]

    def floor(k: int) -> None:
        decode_packet(encode_packet(Packet(agent_id=1, seq=k, plan=plan), tagged=True), tagged=True)
        keyed.tag(covered)
        keyed.tag(covered)

    times: dict[str, list[float]] = {"plain": [], "sealed": [], "floor": []}
    variants = (("plain", plain), ("sealed", sealed), ("floor", floor))
    for b in range(AUTH_BLOCKS):
        for name, f in variants if b % 2 else variants[::-1]:
            t0 = time.perf_counter()
            for k in range(AUTH_BLOCK):
                f(k)
            times[name].append((time.perf_counter() - t0) / AUTH_BLOCK * 1e6)
    plain_us, sealed_us, floor_us = (float(np.median(times[name])) for name in ("plain", "sealed", "floor"))
    # each block against its neighbour of the other variant: the spread says how much the load moved
    pairs = np.array(times["sealed"]) / np.array(times["plain"])
    return {"plain_us": plain_us, "authenticated_us": sealed_us, "ratio": sealed_us / plain_us,
            "floor_us": floor_us, "floor_ratio": floor_us / plain_us,
            "pair_ratio": {"p10": float(np.percentile(pairs, 10)), "p50": float(np.median(pairs)),
                           "p90": float(np.percentile(pairs, 90))},
            "envelope_bytes": len(sealer.seal(key_expr, b"")), "blocks": AUTH_BLOCKS, "per_block": AUTH_BLOCK}


def run(round_trips: int = ROUND_TRIPS) -> dict:
    endpoint = free_endpoint()
    keys = RunKeys(f"bench-{os.getpid()}")
    plan, _ = operating_point_payload()
    with tempfile.TemporaryDirectory() as tmp:
        key_file = write_key_file(Path(tmp) / "run.key")
        key = read_key_file(key_file)
        result = _round_trips(endpoint, keys, plan, key, key_file, round_trips)
    result["auth"] = auth_overhead(plan, key)
    return result


def _round_trips(endpoint: str, keys: RunKeys, plan: Plan, key: bytes, key_file: Path, round_trips: int) -> dict:
    sealer, opener = Sealer(key), Opener(key)
    with open_session(listener(endpoint)) as session:
        pongs = Inbox(ZenohTransport(session), keys.deliver(0))
        ping = publisher(session, keys.plan(1))
        ready = session.liveliness().declare_subscriber(keys.alive("bench", 1), history=True)
        child = subprocess.Popen(
            [sys.executable, "-m", "benchmarks.bus", "--echo", endpoint, "--run", keys.run, "--key-file",
             str(key_file)],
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
                ping.put(sealer.seal(keys.plan(1), encode_packet(Packet(agent_id=1, seq=k, plan=plan), tagged=True)))
                item = pongs.get(timeout=REPLY_TIMEOUT_S)
                if item is None:
                    raise RuntimeError(f"bench bus: no echo for packet {k} within {REPLY_TIMEOUT_S} s")
                got = decode_packet(opener.open(item[0], item[1]), tagged=True)
                t1 = time.perf_counter()
                if got.seq != k:
                    raise RuntimeError(f"bench bus: echo of packet {got.seq} where {k} was expected")
                if k >= WARMUP:
                    rtts.append(t1 - t0)
            elapsed = time.perf_counter() - start
            ping.put(sealer.seal(keys.plan(1), b"stop"))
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
        "packet_bytes": len(sealer.seal(keys.plan(1), encode_packet(Packet(agent_id=1, seq=0, plan=plan),
                                                                   tagged=True))),
        "round_trips": round_trips,
        "codec": CODEC,
    }


def table(result: dict) -> str:
    rtt, auth = result["rtt_us"], result["auth"]
    return (f"rtt p50 {rtt['p50']:.0f} us, p99 {rtt['p99']:.0f} us, "
            f"{result['msgs_per_s']:.0f} msgs/s, {result['packet_bytes']} B per packet; "
            f"encode + decode {auth['plain_us']:.1f} us, authenticated {auth['authenticated_us']:.1f} us "
            f"(x{auth['ratio']:.3f}; block pairs x{auth['pair_ratio']['p10']:.3f}-x{auth['pair_ratio']['p90']:.3f}); "
            f"its packet work and bare tags alone {auth['floor_us']:.1f} us (x{auth['floor_ratio']:.3f})")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--echo", required=True)
    parser.add_argument("--run", required=True)
    parser.add_argument("--key-file", required=True)
    args = parser.parse_args()
    sys.exit(echo(args.echo, args.run, args.key_file))
