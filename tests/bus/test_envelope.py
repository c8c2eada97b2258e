"""The run's envelope: tags bind frames to the key and the key expression, replays and stale frames
are refused, and any corruption raises EnvelopeError."""

from __future__ import annotations

import hashlib
import os
import random
import shutil
import struct
import subprocess
import sysconfig
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bus.envelope import REPLAY_WINDOW_S, TAG_BYTES, EnvelopeError, Opener, Prekeyed, Refusal, Sealer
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


def reference_tag(key: bytes, key_expr: str, covered: bytes) -> bytes:
    """D3's tag as hashlib computes it: the oracle for the compiled BLAKE2b."""
    return hashlib.blake2b(key_expr.encode() + b"\0" + covered, key=key, digest_size=TAG_BYTES).digest()


def test_the_tag_is_keyed_blake2b_over_the_key_expression_and_the_frame():
    """D3's tag, computed in one call of hashlib's keyed BLAKE2b-128: the sealer's pre-keyed states (the key
    expression absorbed once) give the same bytes, on each key expression and at every frame."""
    sealer = Sealer(KEY)
    for key_expr, message in ((KEY_EXPR, b"x" * 300), ("dnmpc/run/plan/2", b""), (KEY_EXPR, b"y" * 129)):
        frame = sealer.seal(key_expr, message)
        covered = frame[:-TAG_BYTES]
        assert covered[:4] == b"DE\x01\x01" and covered[12:] == message
        assert frame[-TAG_BYTES:] == reference_tag(KEY, key_expr, covered)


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


# Key expressions whose prefix (the key expression and its NUL) ends before, at and after a block's end.
KEY_EXPRS = (KEY_EXPR, "k" * 126, "k" * 127, "k" * 128, "dnmpc/run/plan/" + "é" * 150)


def test_the_compiled_tag_is_hashlibs_at_every_length_and_key_size():
    """Frames of every length 0..400 (each block boundary of the frame, and of prefix plus frame, passes) under
    keys of every size 16..64 and key expressions ending on either side of a block's end."""
    rng = random.Random(11)
    for key_expr in KEY_EXPRS:
        for n in range(401):
            key = rng.randbytes(16 + n % 49)
            frame = rng.randbytes(n)
            assert Prekeyed(key, key_expr).tag(frame) == reference_tag(key, key_expr, frame), (key_expr, n)


def old_seal(key: bytes, key_expr: str, seq: int, message: bytes) -> bytes:
    """A frame as the Python envelope before D99 sealed it: struct header, hashlib's keyed BLAKE2b."""
    frame = struct.pack(">2sBBQ", b"DE", 1, 1, seq) + message
    return frame + reference_tag(key, key_expr, frame)


def test_frames_cross_between_the_python_envelope_and_the_compiled_one():
    rng = random.Random(12)
    opener = Opener(KEY)
    for n in range(0, 400, 7):
        key_expr, message = KEY_EXPRS[n % len(KEY_EXPRS)], rng.randbytes(n)
        # the old sealer's frame opens with the compiled opener
        assert opener.open(key_expr, old_seal(KEY, key_expr, time.time_ns() // 1000 + n, message)) == message
        # the compiled sealer's frame is the old one's: same header, same tag over it
        frame = Sealer(KEY).seal(key_expr, message)
        (seq,) = struct.unpack_from(">Q", frame, 4)
        assert frame == old_seal(KEY, key_expr, seq, message)
        assert abs(seq / 1e6 - time.time()) < 1.0  # a stamp of the wall clock in microseconds


def test_seq_is_the_clock_in_microseconds_and_rises_by_one_at_least():
    sealer = Sealer(KEY)
    seqs = [struct.unpack_from(">Q", sealer.seal(KEY_EXPR, b""), 4)[0] for _ in range(1000)]
    assert all(b > a for a, b in zip(seqs, seqs[1:], strict=False))
    sealer._seq = seqs[-1] + 10**9  # a clock that stepped back by 1000 s: seq goes on from the last
    assert struct.unpack_from(">Q", sealer.seal(KEY_EXPR, b""), 4)[0] == seqs[-1] + 10**9 + 1


def refusal_text(opener: Opener, key_expr: str, frame: bytes) -> tuple[Refusal, str]:
    with pytest.raises(EnvelopeError) as exc:
        opener.open(key_expr, frame)
    return exc.value.reason, str(exc.value)


def test_each_refusal_has_its_kind_and_one_line():
    stamp = time.time_ns() // 1000
    frame = old_seal(KEY, KEY_EXPR, stamp, b"m")
    opener = Opener(KEY)
    assert refusal_text(opener, KEY_EXPR, frame[:11]) == (Refusal.malformed, "envelope: truncated (11 bytes)")
    assert refusal_text(opener, KEY_EXPR, frame[:27]) == (Refusal.malformed, "envelope: truncated tag")
    assert refusal_text(opener, KEY_EXPR, b"XY\x01\x01" + frame[4:]) == (
        Refusal.malformed, "envelope: bad header b'XY\\x01\\x01'")
    assert refusal_text(opener, KEY_EXPR, frame[:-1] + bytes([frame[-1] ^ 1])) == (
        Refusal.forged, "envelope: tag does not verify under the run key")
    assert refusal_text(opener, KEY_EXPR, Sealer(None).seal(KEY_EXPR, b"m")) == (
        Refusal.forged, "envelope: untagged frame where the run key is required")
    old = old_seal(KEY, KEY_EXPR, 1_500_000_000_123_456, b"m")
    assert refusal_text(opener, KEY_EXPR, old) == (
        Refusal.stale, "envelope: stamp 1500000000.123 s is outside the 60 s window of this receiver's clock")
    long_expr = "dnmpc/" + "x" * 100
    assert opener.open(long_expr, old_seal(KEY, long_expr, stamp, b"m")) == b"m"
    assert refusal_text(opener, long_expr, old_seal(KEY, long_expr, stamp, b"m")) == (
        Refusal.replayed, f"envelope: seq {stamp} already seen on {long_expr[:80]}")


def test_every_truncation_and_bit_flip_of_a_frame_is_refused():
    """All 352 truncations and 2,816 single-bit flips of a frame of the bench's size (a 324-byte packet): each
    raises EnvelopeError, none is accepted, none crashes (the compiled opener reads the network's bytes)."""
    good = old_seal(KEY, KEY_EXPR, time.time_ns() // 1000, bytes(range(256)) + bytes(68))
    assert len(good) == 12 + 324 + TAG_BYTES
    opener = Opener(KEY)
    for n in range(len(good)):
        with pytest.raises(EnvelopeError):
            opener.open(KEY_EXPR, good[:n])
    for bit in range(8 * len(good)):
        frame = bytearray(good)
        frame[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(EnvelopeError):
            opener.open(KEY_EXPR, bytes(frame))
    assert opener.open(KEY_EXPR, good) == good[12:-TAG_BYTES]  # nothing above moved its state


@settings(max_examples=1000, deadline=None)
@given(head=st.sampled_from([b"", b"DE", b"DE\x01\x01", b"DE\x01\x00"]), body=st.binary(max_size=600),
       keyed=st.booleans())
def test_random_bytes_open_to_a_refusal_or_their_own_message(head, body, keyed):
    """Random bytes, most behind a valid header so that the opener reads on: a keyed opener refuses every one
    (a tag cannot be guessed); an unkeyed one refuses or returns exactly the bytes between header and tag."""
    data = head + body
    opener = Opener(KEY if keyed else None, window_s=1e12)  # the stamp window passes random seqs on
    try:
        message = opener.open(KEY_EXPR, data)
    except EnvelopeError as exc:
        assert exc.reason in (Refusal.malformed, Refusal.forged, Refusal.stale)
        return
    assert not keyed
    assert message == (data[12:-TAG_BYTES] if data[:4] == b"DE\x01\x01" else data[12:])


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc (the install built the module with another compiler)")
def test_the_compiled_envelope_has_no_warning():
    """setup.py shows warnings without failing an install; here any warning fails: the code parses frames
    from the network."""
    source = Path(__file__).resolve().parents[2] / "bus" / "_envelope.c"
    cc = subprocess.run(["gcc", "-fsyntax-only", "-O2", "-Wall", "-Wextra", "-Werror",
                         f"-I{sysconfig.get_paths()['include']}", str(source)], capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr
