"""An outside attacker of a run: it imports only zenoh and msgpack (and the standard library), connects
to the run's endpoint without the run's key and, until the run falls silent, sends what issue 11's
tester sent: forged controls (full thrust), measurements (wrong sizes, stop = true), plans and
deliveries, controls of unknown agents and of the wrong size, messages on malformed keys, liveliness
tokens with bad ids and on a real agent's id, garbage and oversized frames, and replays of every frame
it overhears, on its own key and on another agent's. It stops at SIGTERM (tests/crossing.py sends it
once the run has ended) or when the run falls silent, prints what it sent, as JSON, and exits 0.

    python tests/attacker.py ENDPOINT
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import struct
import sys
import time
import zlib
from collections import Counter

import msgpack
import zenoh

QUIET_S = 3.0  # the run is over when nothing genuine has been heard for this long
MAX_S = 240.0
PERIOD_S = 0.02


def envelope(body: bytes) -> bytes:
    """What the run's envelope looks like (b"DE", version, flags, seq, message, tag), with a made-up tag."""
    return b"DE" + bytes([1, 1]) + struct.pack(">Q", time.time_ns() // 1000 + 1) + body + os.urandom(16)


def packet(agent_id: int, n: int = 6, np_: int = 21) -> bytes:
    """A well-formed raw64 plan packet frame (b"DN" v2, CRC32) of the made-up leader's plan."""
    payload = struct.pack(f"<{n * np_}d", *([1.0] * (n * np_)))
    plan = [time.time(), 0.1, np_, n, 1, 0, payload]
    frame = b"DN" + bytes([2, 0]) + msgpack.packb([agent_id, 1, plan, None, None, 0.0])
    return frame + struct.pack(">I", zlib.crc32(frame))


def control(u: list[float], step: int = 0) -> bytes:
    return msgpack.packb([3, "c", step, u, "optimal", 1.0, 0.0, 0.0, 0.0, 0.0, "", {}])


def measurement(x: list[float], stop: bool = False) -> bytes:
    return msgpack.packb([3, "m", 1, 0.1, x, 0, stop])


def client_config(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/exit_on_failure", "false")  # the run may not listen yet: wait for it
    conf.insert_json5("connect/timeout_ms", "60000")
    return conf


def forge(put) -> None:
    """One round of forged frames, each ``put(kind, key, data)``."""
    full = [50.0, 50.0]
    put("control", "control/1", envelope(control(full)))  # full thrust, a made-up tag
    put("control", "control/1", control(full))  # no envelope at all
    put("control", "control/9", envelope(control(full)))  # an agent the scenario does not have
    put("control", "control/1", envelope(control([1.0, 1.0, 1.0])))  # three inputs
    put("control", "control/2", envelope(control([1.0])))  # one input
    put("plan", "plan/x", envelope(packet(1)))  # a key without an agent id
    put("plan", "plan/1", envelope(packet(1)))  # a fresh "leader" plan
    put("measure", "measure/2", envelope(measurement([0.0] * 6)))
    put("measure", "measure/3", envelope(measurement([0.0] * 6, stop=True)))  # "stop"
    put("measure", "measure/2", measurement([0.0] * 3))  # three states, no envelope
    put("deliver", "deliver/2", envelope(packet(1)))  # a fresh leader plan, delivered
    put("deliver", "deliver/3", envelope(packet(1, n=3)))  # a plan of three states
    put("clock", "clock", envelope(msgpack.packb([3, "b", 1, 0.0, 0.0, 100.0])))
    put("garbage", "control/3", os.urandom(64))


def main(endpoint: str) -> int:
    conf = client_config(endpoint)
    sent: Counter[str] = Counter()
    overheard: list[tuple[str, bytes]] = []
    mine: set[bytes] = set()  # digests of what we sent: our own puts come back to our subscriber
    heard = {"last": 0.0, "run": None}
    stop: list[int] = []  # the signal that asked it to stop
    signal.signal(signal.SIGTERM, lambda signum, _: stop.append(signum))

    def on_sample(sample) -> None:
        key, data = str(sample.key_expr), sample.payload.to_bytes()
        if hashlib.blake2b(data, digest_size=8).digest() in mine:
            return
        overheard.append((key, data))
        heard["last"] = time.monotonic()
        heard["run"] = heard["run"] or key.split("/")[1]

    with zenoh.open(conf) as s:
        def put(kind: str, key: str, data: bytes) -> None:
            mine.add(hashlib.blake2b(data, digest_size=8).digest())
            s.put(f"dnmpc/{heard['run']}/{key}", data)
            sent[kind] += 1

        sub = s.declare_subscriber("dnmpc/**", on_sample)
        start = time.monotonic()
        while heard["run"] is None and not stop and time.monotonic() - start < MAX_S:
            time.sleep(0.01)
        if heard["run"] is None:
            print(json.dumps({"error": "no run heard"}))
            return 0
        run = heard["run"]
        tokens = [s.liveliness().declare_token(f"dnmpc/{run}/alive/agent/{bad}") for bad in ("x", "9", "-1x")]
        impostor = s.liveliness().declare_token(f"dnmpc/{run}/alive/agent/2")  # a real agent's id, while it runs
        sent["alive"] += 4
        replayed = 0
        k = 0
        while not stop and time.monotonic() - heard["last"] < QUIET_S and time.monotonic() - start < MAX_S:
            forge(put)
            if k == 10:
                put("garbage", "plan/2", os.urandom(5 << 20))  # 5 MB
                impostor.undeclare()  # its end must not look like agent 2's death
            while replayed < len(overheard):  # every genuine frame again, and controls on another's key
                key, data = overheard[replayed]
                replayed += 1
                tail = key.split("/", 2)[2]
                put("replay", tail, data)
                if tail.startswith("control/"):
                    put("replay", "control/3" if tail != "control/3" else "control/1", data)
            k += 1
            time.sleep(PERIOD_S)
        for t in tokens:
            t.undeclare()
        sub.undeclare()
    print(json.dumps({"run": run, "overheard": len(overheard), "sent": dict(sent)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
