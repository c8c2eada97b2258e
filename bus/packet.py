"""Packet schema v2: the wire contract between agents (Table 5.1 of METHOD.md).

Frame layout (all integers big-endian)::

    b"DN" | version u8 | flags u8 | msgpack body | [CRC32 u32]

The CRC covers everything before it and detects transport corruption.
Authentication is not the packet's: every message of a run, packets
included, travels in the run's authenticated envelope (bus/envelope.py,
decisions D3). A packet sealed under the run key has no CRC (flag
``TAGGED``): the envelope's tag covers it, and a receiver accepts such a
frame only from an envelope whose tag it verified (``tagged=True``); an
insecure run's packets and files keep their CRC.

The body is a msgpack array (positions, not names, keep packets small)::

    v2: [agent_id, seq, plan, relay, goals, offset]
    plan   = [stamp, T, np, n, codec_id, codec_param, payload]
    relay  = nil | [origin, hops, plan, origin_offset]   # leader plan relayed over hops
    goals  = nil | [waypoints, formation]                # lists of float rows
    offset = the sender's estimate of its clock offset (local - reference), s

Stamps are the sender's local clock; a receiver converts them with the
offset the packet carries (the origin's, for a relayed plan). v1 bodies
([agent_id, seq, plan, relay, goals], relay without origin_offset) still
decode, with offsets 0.

``decode_packet`` raises only :class:`PacketError` for bad input, whatever the
input is; it checks version, integrity, structure, sizes, finiteness, that
the codec payload has the size its codec expects and, given the receiver's
model dimension ``n``, that every plan has that many states.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

import msgpack
import numpy as np

from bus.codecs import CodecError, codec_by_id

MAGIC = b"DN"
SCHEMA_VERSION = 2
SUPPORTED_VERSIONS = frozenset({1, 2})
# 0x01 marked the first encoders' own HMAC, never written since the envelope (D3): such a frame is refused.
FLAG_TAGGED = 0x02  # no CRC: the frame travels in a tagged envelope, whose tag covers it
_HEADER = struct.Struct(">2sBB")
_CRC = struct.Struct(">I")

# Sanity limits: a packet outside them is malformed, not merely large.
MAX_HORIZON = 10_000
MAX_STATE_DIM = 64
MAX_AGENT_ID = 2**31 - 1
MAX_HOPS = 64
MAX_GOAL_ROWS = 1024
MAX_FRAME_BYTES = 1 << 20


class PacketError(ValueError):
    """A received frame is not a valid packet; the message names the field at fault."""


@dataclass(frozen=True)
class Plan:
    """A compressed planned state trajectory: np samples of n states.

    Sample k is at sender local time ``stamp + k * T`` [5.21].
    """

    stamp: float
    T: float
    np: int
    n: int
    codec_id: int
    codec_param: int
    payload: bytes

    def sample_times(self) -> np.ndarray:
        return self.stamp + self.T * np.arange(self.np)


@dataclass(frozen=True)
class Relay:
    """The leader's plan as relayed by an intermediate agent (two-hop delays add up)."""

    origin: int
    hops: int
    plan: Plan
    origin_offset: float = 0.0  # the origin's clock offset estimate (local - reference), s


@dataclass(frozen=True)
class Goals:
    """Cooperation goals a leader may broadcast: way-points and formation geometry."""

    waypoints: tuple[tuple[float, ...], ...] = ()
    formation: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True)
class Packet:
    """Table 5.1: identity, sequence number, own plan, optional relay and goals."""

    agent_id: int
    seq: int
    plan: Plan
    relay: Relay | None = None
    goals: Goals | None = None
    offset: float = 0.0  # the sender's clock offset estimate (local - reference), s


_PLAIN_HEADER, _TAGGED_HEADER = _HEADER.pack(MAGIC, SCHEMA_VERSION, 0), _HEADER.pack(MAGIC, SCHEMA_VERSION, FLAG_TAGGED)


def _plan_body(p: Plan) -> list:
    return [float(p.stamp), float(p.T), p.np, p.n, p.codec_id, p.codec_param, bytes(p.payload)]


def encode_packet(pkt: Packet, *, tagged: bool = False) -> bytes:
    """Serialise ``pkt`` (the envelope of bus/envelope.py authenticates it); ``tagged``: it will be sealed
    under the run key, so it goes without its CRC."""
    relay = None
    if pkt.relay is not None:
        relay = [pkt.relay.origin, pkt.relay.hops, _plan_body(pkt.relay.plan), float(pkt.relay.origin_offset)]
    goals = None
    if pkt.goals is not None:
        goals = [
            [[float(v) for v in row] for row in pkt.goals.waypoints],
            [[float(v) for v in row] for row in pkt.goals.formation],
        ]
    body = msgpack.packb([pkt.agent_id, pkt.seq, _plan_body(pkt.plan), relay, goals, float(pkt.offset)])
    if tagged:
        return _TAGGED_HEADER + body
    frame = _PLAIN_HEADER + body
    return frame + _CRC.pack(zlib.crc32(frame))


def decode_packet(data: bytes, *, n: int | None = None, tagged: bool = False) -> Packet:
    """Parse and validate a frame; with ``n``, every plan in it must have n states. ``tagged``: ``data``
    comes out of an envelope whose tag verified under the run key, so it may lack its CRC."""
    try:
        pkt = _decode(bytes(data), tagged)
    except PacketError:
        raise
    except Exception as exc:  # anything else about bad input is still a bad packet
        raise PacketError(f"malformed packet: {type(exc).__name__}: {exc}") from exc
    for field, plan in (("plan", pkt.plan), ("relay.plan", pkt.relay.plan if pkt.relay else None)):
        if n is not None and plan is not None and plan.n != n:
            raise PacketError(f"{field}.n: {plan.n} states where the model has {n}")
    return pkt


def _decode(data: bytes, tagged: bool) -> Packet:
    if len(data) > MAX_FRAME_BYTES:
        raise PacketError(f"frame: {len(data)} bytes exceeds {MAX_FRAME_BYTES}")
    if len(data) < _HEADER.size + _CRC.size:
        raise PacketError(f"frame: truncated ({len(data)} bytes)")
    magic, version, flags = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError(f"frame: bad magic {magic!r}")
    if version not in SUPPORTED_VERSIONS:
        raise PacketError(f"version: {version} not supported (supported: {sorted(SUPPORTED_VERSIONS)})")
    if flags & ~FLAG_TAGGED:
        raise PacketError(f"flags: unknown bits 0x{flags:02x}")
    end = len(data)
    if not flags:
        end -= _CRC.size
        if zlib.crc32(data[:end]) != _CRC.unpack_from(data, end)[0]:
            raise PacketError("crc32: integrity check failed")
    elif not tagged:  # nothing checked its integrity: refused as a frame without its CRC would be
        raise PacketError("crc32: missing, and the frame is not from an envelope tagged under the run key")
    body = msgpack.unpackb(data[_HEADER.size : end], raw=False, strict_map_key=True)
    fields = 5 if version == 1 else 6
    if not isinstance(body, list) or len(body) != fields:
        raise PacketError(f"body: expected an array of {fields} fields (version {version})")
    agent_id, seq, plan, relay, goals = body[:5]
    return Packet(
        agent_id=_int("agent_id", agent_id, 0, MAX_AGENT_ID),
        seq=_int("seq", seq, 0, 2**63 - 1),
        plan=_plan("plan", plan),
        relay=None if relay is None else _relay(relay, version),
        goals=None if goals is None else _goals(goals),
        offset=0.0 if version == 1 else _float("offset", body[5]),
    )


def _int(field: str, v, lo: int, hi: int) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
        raise PacketError(f"{field}: expected an integer in [{lo}, {hi}], got {v!r}")
    return v


def _float(field: str, v) -> float:
    if not isinstance(v, float | int) or isinstance(v, bool):
        raise PacketError(f"{field}: expected a number, got {type(v).__name__}")
    if not math.isfinite(v):
        raise PacketError(f"{field}: not finite ({v!r})")
    return float(v)


def _plan(field: str, v) -> Plan:
    if not isinstance(v, list) or len(v) != 7:
        raise PacketError(f"{field}: expected an array of 7 fields")
    stamp, T, n_samples, n, codec_id, codec_param, payload = v
    T = _float(f"{field}.T", T)
    if T <= 0:
        raise PacketError(f"{field}.T: sampling time must be positive, got {T}")
    plan = Plan(
        stamp=_float(f"{field}.stamp", stamp),
        T=T,
        np=_int(f"{field}.np", n_samples, 1, MAX_HORIZON),
        n=_int(f"{field}.n", n, 1, MAX_STATE_DIM),
        codec_id=_int(f"{field}.codec_id", codec_id, 0, 255),
        codec_param=_int(f"{field}.codec_param", codec_param, 0, 65535),
        payload=payload,
    )
    if not isinstance(payload, bytes):
        raise PacketError(f"{field}.payload: expected bytes, got {type(payload).__name__}")
    try:
        codec = codec_by_id(plan.codec_id, plan.codec_param)
        codec.check_payload(payload, plan.np, plan.n)
    except CodecError as exc:
        raise PacketError(f"{field}.payload: {exc}") from exc
    return plan


def _relay(v, version: int) -> Relay:
    fields = 3 if version == 1 else 4
    if not isinstance(v, list) or len(v) != fields:
        raise PacketError(f"relay: expected an array of {fields} fields")
    return Relay(
        origin=_int("relay.origin", v[0], 0, MAX_AGENT_ID),
        hops=_int("relay.hops", v[1], 1, MAX_HOPS),
        plan=_plan("relay.plan", v[2]),
        origin_offset=0.0 if version == 1 else _float("relay.origin_offset", v[3]),
    )


def _rows(field: str, v) -> tuple[tuple[float, ...], ...]:
    if not isinstance(v, list) or len(v) > MAX_GOAL_ROWS:
        raise PacketError(f"{field}: expected an array of at most {MAX_GOAL_ROWS} rows")
    rows = []
    for i, row in enumerate(v):
        if not isinstance(row, list) or not 1 <= len(row) <= MAX_STATE_DIM:
            raise PacketError(f"{field}[{i}]: expected a row of 1..{MAX_STATE_DIM} numbers")
        rows.append(tuple(_float(f"{field}[{i}]", x) for x in row))
    return tuple(rows)


def _goals(v) -> Goals:
    if not isinstance(v, list) or len(v) != 2:
        raise PacketError("goals: expected an array of 2 fields")
    return Goals(waypoints=_rows("goals.waypoints", v[0]), formation=_rows("goals.formation", v[1]))
