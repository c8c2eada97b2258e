"""The run's envelope: tags bind frames to the key and the key expression, replays and stale frames
are refused, and any corruption raises EnvelopeError."""

from __future__ import annotations

import hashlib
import os
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bus.envelope import REPLAY_WINDOW_S, TAG_BYTES, EnvelopeError, Opener, Refusal, Sealer
from tests.helpers import corrupt

KEY = os.urandom(32)
KEY_EXPR = "dnmpc/run/control/1"


def test_round_trip_and_order():
    sealer, opener = Sealer(KEY), Opener(KEY)
    frames = [sealer.seal(KEY_EXPR, f"message {k}".encode()) for k in range(5)]
    assert [opener.open(KEY_EXPR, f) for f in frames] == [f"message {k}".encode() for k in range(5)]


def refusal(opener: Opener, key_expr: str, frame: bytes) -> Refusal:
    with pytest.raises(EnvelopeError) as exc:
        opener.open(key_expr, frame)
    return exc.value.reason


def test_another_key_or_key_expression_does_not_verify():
    frame = Sealer(KEY).seal(KEY_EXPR, b"full thrust")
    assert refusal(Opener(os.urandom(32)), KEY_EXPR, frame) is Refusal.forged
    assert refusal(Opener(KEY), "dnmpc/run/control/2", frame) is Refusal.forged  # agent 1 cannot speak as 2
    assert refusal(Opener(KEY), KEY_EXPR, Sealer(None).seal(KEY_EXPR, b"full thrust")) is Refusal.forged


def test_replays_are_refused_per_key_expression():
    sealer, opener = Sealer(KEY), Opener(KEY)
    first, second = sealer.seal(KEY_EXPR, b"a"), sealer.seal(KEY_EXPR, b"b")
    other = sealer.seal("dnmpc/run/control/2", b"c")
    assert opener.open(KEY_EXPR, second) == b"b"
    assert refusal(opener, KEY_EXPR, second) is Refusal.replayed
    assert refusal(opener, KEY_EXPR, first) is Refusal.replayed  # older than the newest accepted
    assert opener.open("dnmpc/run/control/2", other) == b"c"  # sequences are per key expression


def test_a_restarted_sender_is_heard_and_a_fresh_receiver_refuses_old_frames():
    opener = Opener(KEY)
    assert opener.open(KEY_EXPR, Sealer(KEY).seal(KEY_EXPR, b"before")) == b"before"
    assert opener.open(KEY_EXPR, Sealer(KEY).seal(KEY_EXPR, b"after a restart")) == b"after a restart"
    # A frame stamped outside the window, as a replay of an old run would be: tag valid, stamp old.
    old = Sealer(KEY)
    old._seq = (time.time_ns() // 1000) + int(2 * REPLAY_WINDOW_S * 1e6)  # from the future, as far
    assert refusal(Opener(KEY), KEY_EXPR, old.seal(KEY_EXPR, b"x")) is Refusal.stale
    fast = Opener(KEY, window_s=0.05)
    frame = Sealer(KEY).seal(KEY_EXPR, b"y")
    time.sleep(0.1)
    assert refusal(fast, KEY_EXPR, frame) is Refusal.stale


def test_a_refused_frame_moves_nothing():
    """Neither a forgery nor an authentic but stale frame raises the replay bar or enters the receiver's
    state: the genuine frame sealed before them is still accepted, and after it the key expression's
    cached hash refuses forgeries as the first check did."""
    genuine = Sealer(KEY).seal(KEY_EXPR, b"genuine")
    opener = Opener(KEY)
    assert refusal(opener, KEY_EXPR, Sealer(os.urandom(32)).seal(KEY_EXPR, b"forged, later")) is Refusal.forged
    future = Sealer(KEY)
    future._seq = (time.time_ns() // 1000) + int(2 * REPLAY_WINDOW_S * 1e6)
    assert refusal(opener, KEY_EXPR, future.seal(KEY_EXPR, b"stale")) is Refusal.stale
    assert opener.open(KEY_EXPR, genuine) == b"genuine"
    assert refusal(opener, KEY_EXPR, Sealer(os.urandom(32)).seal(KEY_EXPR, b"forged again")) is Refusal.forged
    assert refusal(opener, "dnmpc/run/control/2", Sealer(KEY).seal(KEY_EXPR, b"moved")) is Refusal.forged
    assert refusal(opener, KEY_EXPR, genuine) is Refusal.replayed


def test_an_unkeyed_receiver_reads_both_but_checks_order():
    opener = Opener(None)
    assert opener.open(KEY_EXPR, Sealer(KEY).seal(KEY_EXPR, b"tagged")) == b"tagged"
    frame = Sealer(None).seal(KEY_EXPR, b"plain")
    assert opener.open(KEY_EXPR, frame) == b"plain"
    assert refusal(opener, KEY_EXPR, frame) is Refusal.replayed


def test_layout_sizes():
    frame = Sealer(KEY).seal(KEY_EXPR, b"")
    assert len(frame) == 12 + TAG_BYTES and len(Sealer(None).seal(KEY_EXPR, b"")) == 12


def test_short_keys_are_refused():
    with pytest.raises(ValueError, match="run key: 8 bytes"):
        Sealer(b"12345678")


GOOD = Sealer(KEY).seal(KEY_EXPR, b"a control of some forty bytes, more or less")


@settings(max_examples=400, deadline=None)
@given(data=st.data())
def test_any_corruption_is_refused(data):
    """Every bit flip, truncation, extension or splice is refused with a reason, never another error."""
    random = data.draw(st.booleans())
    frame = data.draw(st.binary(max_size=64)) if random else corrupt(data, GOOD)
    with pytest.raises(EnvelopeError):
        Opener(KEY).open(KEY_EXPR, bytes(frame))


def test_header_fields_are_under_the_tag():
    frame = bytearray(GOOD)
    (seq,) = struct.unpack_from(">Q", frame, 4)
    struct.pack_into(">Q", frame, 4, seq + 1)  # a later seq to pass the replay check: the tag breaks
    assert refusal(Opener(KEY), KEY_EXPR, bytes(frame)) is Refusal.forged


def test_the_tag_is_keyed_blake2b_over_the_key_expression_and_the_frame():
    """D3's tag, computed in one call of hashlib's keyed BLAKE2b-128: the sealer's copies of its pre-keyed hash
    (the key expression absorbed once) give the same bytes, on each key expression and at every frame."""
    sealer = Sealer(KEY)
    for key_expr, message in ((KEY_EXPR, b"x" * 300), ("dnmpc/run/plan/2", b""), (KEY_EXPR, b"y" * 129)):
        frame = sealer.seal(key_expr, message)
        covered = frame[:-TAG_BYTES]
        assert covered[:4] == b"DE\x01\x01" and covered[12:] == message
        tag = hashlib.blake2b(key_expr.encode() + b"\0" + covered, key=KEY, digest_size=16).digest()
        assert frame[-TAG_BYTES:] == tag


def test_key_files(tmp_path):
    from bus.run_key import read_key_file, write_key_file

    path = write_key_file(tmp_path / "run.key")
    assert path.stat().st_mode & 0o777 == 0o600
    key = read_key_file(path)
    assert len(key) == 32 and read_key_file(write_key_file(tmp_path / "other.key")) != key  # fresh per run
    (tmp_path / "bad.key").write_text("not hex\n")
    with pytest.raises(ValueError, match="bad.key: expected hex digits"):
        read_key_file(tmp_path / "bad.key")
    with pytest.raises(ValueError, match="missing.key: cannot read it"):
        read_key_file(tmp_path / "missing.key")
    (tmp_path / "short.key").write_text("00ff\n")
    with pytest.raises(ValueError, match="short.key: run key: 2 bytes"):
        read_key_file(tmp_path / "short.key")
