"""Packet schema v2: round trips, shipped vectors, and corruption always raising PacketError."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bus.codecs import codec_by_id, codec_from_spec
from bus.envelope import EnvelopeError, Opener, Sealer
from bus.packet import (
    FLAG_TAGGED,
    MAGIC,
    Goals,
    Packet,
    PacketError,
    Plan,
    Relay,
    decode_packet,
    encode_packet,
)
from tests.helpers import TORCH, corrupt

VECTORS = Path(__file__).parent.parent / "vectors" / "packets"
KEY, KEY_EXPR = bytes(range(32)), "dnmpc/run/plan/2"


def make_packet(spec="nnlm:8", np_=40, n=6, relay=True, goals=True) -> Packet:
    # nnlm:8 where the codec is not under test: nn:8 would load torch and train at collection (GOOD)
    t = 10.0 + 0.1 * np.arange(np_)
    x = np.column_stack([np.sin(0.1 * t * (k + 1)) * (k + 1) for k in range(n)])
    codec = codec_from_spec(spec)
    plan = Plan(stamp=float(t[0]), T=0.1, np=np_, n=n, codec_id=codec.codec_id,
                codec_param=codec.param, payload=codec.encode(t, x))
    return Packet(
        agent_id=2, seq=41, plan=plan,
        relay=Relay(origin=1, hops=2, plan=plan, origin_offset=-0.25) if relay else None,
        goals=Goals(waypoints=((0.0, 0.0), (50.0, 0.0)), formation=((0.0, 0.0), (-10.0, 5.0)))
        if goals else None,
        offset=0.125,
    )


@pytest.mark.parametrize("spec", ["raw64", "raw32", "f16", "cheb:7", pytest.param("nn:8", marks=TORCH), "nnlm:8"])
def test_round_trip(spec):
    pkt = make_packet(spec)
    assert decode_packet(encode_packet(pkt)) == pkt


def test_minimal_packet_round_trip():
    pkt = make_packet("cheb:3", np_=5, n=1, relay=False, goals=False)
    assert decode_packet(encode_packet(pkt)) == pkt


def test_model_dimension_is_checked():
    """A receiver that knows its model's n refuses plans (own or relayed) of another size."""
    pkt = make_packet("raw64", n=3)
    with pytest.raises(PacketError, match="plan.n: 3 states where the model has 6"):
        decode_packet(encode_packet(pkt), n=6)
    assert decode_packet(encode_packet(pkt), n=3) == pkt


def test_tagged_packet_goes_without_its_crc():
    """Sealed under the run key, a packet drops its CRC; it decodes only where a tag was verified."""
    pkt = make_packet()
    tagged, plain = encode_packet(pkt, tagged=True), encode_packet(pkt)
    assert len(tagged) == len(plain) - 4 and tagged[3] == FLAG_TAGGED and plain[3] == 0
    assert decode_packet(tagged, tagged=True) == pkt
    assert decode_packet(plain, tagged=True) == pkt  # a CRC is still checked where there is one
    with pytest.raises(PacketError, match="crc32: missing"):
        decode_packet(tagged)  # an insecure run, or a file: nothing covers it


def test_signed_frames_of_the_first_encoders_are_refused():
    """Flag 0x01 marked a packet's own HMAC, which no encoder writes since the envelope (D3)."""
    frame = bytearray(encode_packet(make_packet())[:-4])
    frame[3] = 0x01
    with pytest.raises(PacketError, match="flags: unknown bits 0x01"):
        decode_packet(bytes(frame) + struct.pack(">I", zlib.crc32(bytes(frame))), tagged=True)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_corrupted_tagged_packets_never_reach_the_decoder(data):
    """Without a CRC the tag is a tagged packet's only integrity check: any corruption of the sealed
    frame is refused by the envelope."""
    sealed = Sealer(KEY).seal(KEY_EXPR, encode_packet(make_packet(), tagged=True))
    with pytest.raises(EnvelopeError):
        Opener(KEY).open(KEY_EXPR, corrupt(data, sealed))


def test_version_is_checked():
    frame = bytearray(encode_packet(make_packet())[:-4])
    frame[2] = 3
    with pytest.raises(PacketError, match="version: 3 not supported"):
        decode_packet(bytes(frame) + struct.pack(">I", zlib.crc32(bytes(frame))))


@pytest.mark.parametrize("path", sorted(VECTORS.glob("*.bin")), ids=lambda p: p.stem)
def test_shipped_vectors_decode(path):
    """Each vector decodes to what its JSON describes, its plan to the listed states."""
    d = json.loads(path.with_suffix(".json").read_text())
    pkt = decode_packet(path.read_bytes())  # v1 vectors: offsets 0
    assert pkt.agent_id == d["agent_id"] and pkt.seq == d["seq"]
    assert pkt.plan.stamp == d["plan"]["stamp"] and pkt.plan.T == d["plan"]["T"]
    assert (pkt.plan.np, pkt.plan.n) == (d["plan"]["np"], d["plan"]["n"])
    assert pkt.plan.payload.hex() == d["plan"]["payload_hex"]
    codec = codec_by_id(pkt.plan.codec_id, pkt.plan.codec_param)
    traj = codec.decode(pkt.plan.payload, pkt.plan.sample_times(), pkt.plan.n)
    np.testing.assert_allclose(traj(pkt.plan.sample_times()), d["states"], atol=1e-6)
    assert pkt.offset == d.get("offset", 0.0)  # a v1 frame has no offset: 0
    assert path.read_bytes()[2] == (2 if "offset" in d else 1)  # the version the vector was written in
    if d.get("relay"):
        assert (pkt.relay.origin, pkt.relay.hops) == (d["relay"]["origin"], d["relay"]["hops"])
        assert pkt.relay.origin_offset == d["relay"].get("origin_offset", 0.0)
    if d.get("goals"):
        assert [list(r) for r in pkt.goals.waypoints] == d["goals"]["waypoints"]
    assert path.read_bytes()[3] == 0  # files keep their CRC


GOOD = encode_packet(make_packet())
GOOD_VECTOR = (VECTORS / "v2_nn_relay_offsets.bin").read_bytes()
GOOD_TAGGED = encode_packet(make_packet(), tagged=True)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_random_corruption_raises_packet_error(data):
    frame = corrupt(data, data.draw(st.sampled_from([GOOD, GOOD_VECTOR, GOOD_TAGGED])))
    with pytest.raises(PacketError):
        decode_packet(frame)  # a tagged frame outside a verified envelope: refused however it was changed


def reframe(body_obj, version: int = 2) -> bytes:
    """A frame with a valid header and CRC around an arbitrary msgpack body."""
    frame = MAGIC + bytes([version, 0]) + msgpack.packb(body_obj)
    return frame + struct.pack(">I", zlib.crc32(frame))


def any_msgpack():
    leaves = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
              | st.text(max_size=8) | st.binary(max_size=64))
    return st.recursive(leaves, lambda kids: st.lists(kids, max_size=8), max_leaves=30)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(body=any_msgpack())
def test_structurally_bad_bodies_raise_packet_error(body):
    """Bodies that pass the CRC but are not packets: still only PacketError."""
    with pytest.raises(PacketError):
        decode_packet(reframe(body))


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_field_mutations_raise_packet_error(data):
    """Valid structure with one field replaced by a wrong value: sizes, ranges, finiteness."""
    body = msgpack.unpackb(GOOD[4:-4])
    path = data.draw(st.sampled_from(
        [(0,), (1,), (2, 0), (2, 1), (2, 2), (2, 3), (2, 4), (2, 5), (2, 6), (3, 1), (3, 2, 6), (3, 3), (4, 0), (5,)]))
    bad = data.draw(st.sampled_from([None, "x", -1, 2**40, float("nan"), float("inf"), 0, b"\x00" * 3, []]))
    target = body
    for p in path[:-1]:
        target = target[p]
    if target[path[-1]] == bad:  # no mutation: skip
        return
    target[path[-1]] = bad
    try:
        decode_packet(reframe(body))
    except PacketError:
        return
    # A mutation may still be a valid packet (e.g. seq 0); then it must round-trip.
    pkt = decode_packet(reframe(body))
    assert decode_packet(encode_packet(pkt)) == pkt


def test_non_finite_payload_rejected():
    pkt = make_packet("raw64", np_=3, n=1, relay=False, goals=False)
    nan_payload = struct.pack("<3d", 0.0, float("nan"), 1.0)
    bad = Packet(agent_id=1, seq=0, plan=Plan(**{**pkt.plan.__dict__, "payload": nan_payload}))
    with pytest.raises(PacketError, match="non-finite"):
        decode_packet(encode_packet(bad))


def test_wrong_payload_size_names_field():
    pkt = make_packet("raw64", np_=3, n=1, relay=False, goals=False)
    bad = Packet(agent_id=1, seq=0, plan=Plan(**{**pkt.plan.__dict__, "np": 4}))
    with pytest.raises(PacketError, match=r"plan\.payload: raw64: payload has 24 bytes, expected 32"):
        decode_packet(encode_packet(bad))
