"""Control-plane messages (round trips, bad fields named) and the agents' clocks (closed forms)."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import given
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


def test_round_trips():
    m = Measurement(step=7, t_ref=0.07, x=(1.0, -2.0, 3.5), n_deliveries=2, stop=False)
    assert decode_measurement(encode_measurement(m)) == m
    c = Control(step=7, u=(0.1, 0.2), source="optimal", solve_ms=1.5, cost=3.0, codec_error=1e-3, offset_estimate=0.73)
    assert decode_control(encode_control(c)) == c
    b = Beacon(seq=3, t_ref=0.3, epoch=1.8e9, rtf=2.0)
    assert decode_beacon(encode_beacon(b)) == b


@pytest.mark.parametrize("body, match", [
    ([VERSION, "b", 1, 0.1, 1.0], "array of 6 fields"),
    ([VERSION, "b", -1, 0.1, 1.0, 1.0], "seq: expected a non-negative integer"),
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
