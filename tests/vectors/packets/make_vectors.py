"""Write the packet test vectors: each <name>.json describes a packet, <name>.bin is its frame.

Writes only the vectors whose .bin is missing, with the current encoder: old
vectors are never rewritten, so later decoders prove they still read them.
    python tests/vectors/packets/make_vectors.py
"""

from __future__ import annotations

import json
from pathlib import Path

from bus.packet import Goals, Packet, Plan, Relay, encode_packet

HERE = Path(__file__).parent


def plan_from(d: dict) -> Plan:
    return Plan(stamp=d["stamp"], T=d["T"], np=d["np"], n=d["n"], codec_id=d["codec_id"],
                codec_param=d["codec_param"], payload=bytes.fromhex(d["payload_hex"]))


def packet_from(d: dict) -> Packet:
    relay = None
    if d.get("relay"):
        r = d["relay"]
        relay = Relay(origin=r["origin"], hops=r["hops"], plan=plan_from(r["plan"]),
                      origin_offset=r.get("origin_offset", 0.0))
    goals = None
    if d.get("goals"):
        goals = Goals(waypoints=tuple(map(tuple, d["goals"]["waypoints"])),
                      formation=tuple(map(tuple, d["goals"]["formation"])))
    return Packet(agent_id=d["agent_id"], seq=d["seq"], plan=plan_from(d["plan"]), relay=relay, goals=goals,
                  offset=d.get("offset", 0.0))


def main() -> None:
    for spec in sorted(HERE.glob("*.json")):
        if spec.with_suffix(".bin").exists():
            continue
        frame = encode_packet(packet_from(json.loads(spec.read_text())))  # with its CRC: a file has no envelope
        spec.with_suffix(".bin").write_bytes(frame)
        print(spec.stem, len(frame), "bytes")


if __name__ == "__main__":
    main()
