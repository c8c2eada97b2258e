"""Control-plane messages (round trips, bad fields named) and the agents' clocks (closed forms)."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bus.clock import LocalClock, OffsetEstimator
from bus.messages import (
    VERSION,
    Beacon,
    Control,
    Measurement,
    MessageError,
    decode_beacon,
    decode_control,
    decode_measurement,
    encode_beacon,
    encode_control,
    encode_measurement,
)
from tests.helpers import corrupt


def test_round_trips():
    m = Measurement(step=7, t_ref=0.07, x=(1.0, -2.0, 3.5), n_deliveries=2, stop=False)
    assert decode_measurement(encode_measurement(m)) == m
    c = Control(step=7, u=(0.1, 0.2), source="optimal", solve_ms=1.5, cost=3.0, codec_error=1e-3, offset_estimate=0.73,
                rejected=(("deliver", 3), ("measure", 1)))
    assert decode_control(encode_control(c), nu=2) == c
    b = Beacon(seq=3, t_ref=0.3, epoch=1.8e9, rtf=2.0)
    assert decode_beacon(encode_beacon(b)) == b


@pytest.mark.parametrize("body, match", [
    ([VERSION, "b", 1, 0.1, 1.0], "array of 6 fields"),
    ([VERSION, "b", -1, 0.1, 1.0, 1.0], "seq: expected an integer in \\[0, "),
    ([VERSION, "b", 1, "x", 1.0, 1.0], "t_ref"),
    ([VERSION, "b", 1, 0.1, math.inf, 1.0], "epoch"),
    ([VERSION, "b", 1, 0.1, 1.0, 0.0], "rtf: expected a positive number"),
    ([VERSION, "m", 1, 0.1, 1.0, 1.0], "kind: expected 'b'"),
    ([1, "b", 1, 0.1, 1.0, 1.0], "version: 1 not supported"),
])
def test_bad_beacon_names_the_field(body, match):
    with pytest.raises(MessageError, match=match):
        decode_beacon(msgpack.packb(body))


@given(st.floats(-5, 5), st.floats(-1e-3, 1e-3), st.floats(0, 1e4))
def test_local_clock_reference_inverts_reading(offset, drift, t):
    c = LocalClock(offset, drift)
    assert c.at(t) == pytest.approx((1 + drift) * t + offset, abs=1e-9)
    assert c.reference(c.at(t)) == pytest.approx(t, abs=1e-8)


def test_offset_estimate_is_the_least_delayed_beacon():
    est = OffsetEstimator(window=3)
    assert est.estimate is None
    clock = LocalClock(offset=0.73)
    for t, transit in [(0.0, 0.004), (0.1, 0.0007), (0.2, 0.002), (0.3, 0.003)]:
        est.add(clock.at(t + transit), t)  # read on arrival, transit after sending
    assert est.estimate == pytest.approx(0.73 + 0.0007)  # the window holds 0.1, 0.2, 0.3
    est.add(clock.at(0.4 + 0.005), 0.4)
    assert est.estimate == pytest.approx(0.73 + 0.002)  # 0.1 has left the window


M = Measurement(step=7, t_ref=0.07, x=(1.0, -2.0, 3.5, 0.0, 0.1, 0.2), n_deliveries=2)
C = Control(step=7, u=(0.1, 0.2), source="optimal", solve_ms=1.5, cost=float("nan"), rejected=(("deliver", 1),))
B = Beacon(seq=3, t_ref=0.3, epoch=1.8e9, rtf=2.0)
DECODERS = {  # each message kind with its decoder as a receiver who knows the model calls it
    "measurement": (encode_measurement(M), lambda d: decode_measurement(d, nx=6)),
    "control": (encode_control(C), lambda d: decode_control(d, nu=2)),
    "beacon": (encode_beacon(B), decode_beacon),
}


def test_model_dimensions_are_checked():
    """The issue's crashes: a measurement of 3 states, a control of 3 inputs or of 1."""
    with pytest.raises(MessageError, match="x: expected 6 numbers"):
        decode_measurement(encode_measurement(Measurement(step=1, t_ref=0.0, x=(1.0, 2.0, 3.0), n_deliveries=0)), 6)
    for u in [(1.0, 1.0, 1.0), (1.0,)]:
        with pytest.raises(MessageError, match=f"u: expected 2 numbers .*got {len(u)}"):
            decode_control(encode_control(Control(step=1, u=u, source="optimal", solve_ms=1.0, cost=1.0)), nu=2)


@pytest.mark.parametrize("body, match", [
    ([VERSION, "m", 1, 0.1, [math.nan] * 6, 0, False], "x: expected finite"),
    ([VERSION, "m", 1, 0.1, [0.0] * 6, 10**6, False], "n_deliveries"),
    ([VERSION, "m", 1, 0.1, [0.0] * 6, 0, 1], "stop: expected true or false"),
    ([VERSION, "m", 1, math.inf, [0.0] * 6, 0, False], "t_ref"),
    ([VERSION, "c", 1, [0.0, 0.0], "optimal", 1.0, math.inf, 0.0, 0.0, 0.0, "", {}], "cost"),
    ([VERSION, "c", 1, [0.0, 0.0], "x" * 40, 1.0, 1.0, 0.0, 0.0, 0.0, "", {}], "source"),
    ([VERSION, "c", 1, [0.0, 0.0], "optimal", 1.0, 1.0, 0.0, 0.0, 0.0, "", {"k": -1}], r"rejected\.k"),
    ([VERSION, "c", 1, [0.0, 0.0], "optimal", 1.0, 1.0, 0.0, 0.0, 0.0, "", []], "rejected: expected a map"),
])
def test_bad_fields_are_named(body, match):
    decode = DECODERS["measurement" if body[1] == "m" else "control"][1]
    with pytest.raises(MessageError, match=match):
        decode(msgpack.packb(body))


def any_msgpack():
    leaves = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
              | st.text(max_size=8) | st.binary(max_size=64))
    return st.recursive(leaves, lambda kids: st.lists(kids, max_size=10)
                        | st.dictionaries(st.text(max_size=4), kids, max_size=3), max_leaves=30)


@pytest.mark.long
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(sorted(DECODERS)), body=any_msgpack())
def test_any_msgpack_body_raises_message_error(kind, body):
    """Bodies that are msgpack but not this message: only MessageError, whatever they hold."""
    with pytest.raises(MessageError):
        DECODERS[kind][1](msgpack.packb(body))


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(sorted(DECODERS)), data=st.data())
def test_corrupted_frames_raise_message_error_or_decode_valid(kind, data):
    """Flipped, truncated, extended or spliced frames: MessageError, or a message that is valid
    (finite, of the model's sizes) and round-trips."""
    good, decode = DECODERS[kind]
    frame = corrupt(data, good)
    try:
        msg = decode(frame)
    except MessageError:
        return
    encode = {"measurement": encode_measurement, "control": encode_control, "beacon": encode_beacon}[kind]
    again = decode(encode(msg))
    assert again == msg or (kind == "control" and math.isnan(msg.cost) and again.u == msg.u)


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(sorted(DECODERS)), data=st.data())
def test_field_mutations_raise_message_error_or_round_trip(kind, data):
    """One field replaced by a wrong value (types, ranges, sizes, non-finite numbers)."""
    good, decode = DECODERS[kind]
    body = msgpack.unpackb(good)
    i = data.draw(st.integers(0, len(body) - 1))
    body[i] = data.draw(st.sampled_from([None, "x", -1, 2**64 - 1, math.nan, math.inf, 0, 1.5, True, b"\0", [],
                                         [1.0], [1.0] * 3, [0.0] * 65, {"a": 1}]))
    try:
        msg = decode(msgpack.packb(body))
    except MessageError:
        return
    for v in msg.__dict__.values():  # what passed is finite and of the model's sizes
        if isinstance(v, float) and not (kind == "control" and v is msg.cost):
            assert math.isfinite(v)
    if kind == "measurement":
        assert len(msg.x) == 6
    if kind == "control":
        assert len(msg.u) == 2
