"""The authenticated envelope around every message of a run (decisions D3).

Frame layout (integers big-endian)::

    b"DE" | version u8 | flags u8 | seq u64 | message | [tag 16 B]

``tag`` (flag ``TAGGED``) is keyed BLAKE2b-128 under the run key over the
key expression the frame is published on, then header, seq and message. The
key expression under the tag binds a frame to its sender's key: a control
taken from ``control/1`` does not verify on ``control/2``, and a receiver
checks that the ids inside a message are the ones its key expression names.

``seq`` is the sender's counter: it starts at the wall clock in microseconds
and increases by at least one per frame (``max(last + 1, now)``), so it keeps
increasing when a process is restarted. A receiver refuses a frame whose seq
is not above the last it accepted on that key expression (a replay), and one
whose seq, read as a time, is more than ``REPLAY_WINDOW_S`` from its own wall
clock (a replay to a receiver that has not heard the sender yet).

A receiver without a key (an ``--insecure`` run, or a monitor) reads both
tagged and untagged frames and cannot check tags; one with a key requires them.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from enum import StrEnum

MAGIC = b"DE"
VERSION = 1
FLAG_TAGGED = 0x01
TAG_BYTES = 16  # BLAKE2b-128: forging needs 2^128 tries; half the bytes of HMAC-SHA256, faster to compute
KEY_BYTES = 32  # a fresh run key: 256 random bits
# Read as one word (magic, version, flags) and the seq: one compare tells a tagged frame of this version.
_HEADER = struct.Struct(">IQ")
_TAGGED, _UNTAGGED = (int.from_bytes(MAGIC + bytes([VERSION, flags])) for flags in (FLAG_TAGGED, 0))
_HEADER_BYTES = _HEADER.size
# Senders' and receivers' wall clocks may differ by NTP's error across hosts, and a receiver may open a
# frame seconds after its arrival (a lockstep stall while an agent restarts, 1-4 s; a stall fault): 60 s
# is far above both, and a replay to a fresh receiver must come from the last minute.
REPLAY_WINDOW_S = 60.0


class Refusal(StrEnum):
    """Why a frame was refused: the summary counts these by name."""

    malformed = "malformed"  # not an envelope, or its message does not decode
    forged = "forged"  # no tag where one is required, or a tag that does not verify
    replayed = "replayed"  # seq not above the last one accepted on that key expression
    stale = "stale"  # seq outside the window around the receiver's wall clock
    invalid = "invalid"  # authentic, but its content is not valid for this run (ids, sizes)


class EnvelopeError(ValueError):
    """A refused frame; ``reason`` says which check failed."""

    def __init__(self, reason: Refusal, message: str):
        super().__init__(message)
        self.reason = reason


# Bound once: the envelope costs a few microseconds, and global and attribute lookups are a third of them.
_pack, _unpack, _blake2b, _now, _same = _HEADER.pack, _HEADER.unpack_from, hashlib.blake2b, time.time, \
    hmac.compare_digest  # the clock in microseconds as int(_now() * 1e6): cheaper than time_ns() // 1000


def prekeyed(key: bytes, key_expr: str):
    """BLAKE2b keyed with the run key that has absorbed the key expression and a NUL: copied per frame,
    which skips building a keyed hash (measured 1.13 -> 0.80 us a tag). hashlib's BLAKE2b keeps up to two
    blocks unhashed, so the key's block is compressed at every frame all the same (decisions D92)."""
    return _blake2b(key_expr.encode() + b"\0", key=key, digest_size=TAG_BYTES)


def check_key(key: bytes) -> bytes:
    """A run key as read from a key file or the environment: at least 16 bytes."""
    if len(key) < 16:
        raise ValueError(f"run key: {len(key)} bytes; a run key has at least 16 (dnmpc up writes {KEY_BYTES})")
    return key[:64]  # BLAKE2b takes keys of up to 64 bytes


class Sealer:
    """Wraps a process's outgoing messages; one per process, used by the thread that publishes (no lock:
    it would cost a tenth of the envelope)."""

    def __init__(self, key: bytes | None):
        self.key = None if key is None else check_key(key)
        self._seq = 0
        self._keyed: dict[str, object] = {}  # per key expression this process publishes on (a few); None unkeyed

    def seal(self, key_expr: str, message: bytes) -> bytes:
        seq = int(_now() * 1e6)
        if seq <= self._seq:
            seq = self._seq + 1
        self._seq = seq
        try:  # a subscript, not .get(): no method call, and every key expression but the first is there
            keyed = self._keyed[key_expr]
        except KeyError:
            keyed = self._keyed[key_expr] = None if self.key is None else prekeyed(self.key, key_expr)
        if keyed is None:
            return _pack(_UNTAGGED, seq) + message
        frame = _pack(_TAGGED, seq) + message  # one update of it: fewer calls than a join
        h = keyed.copy()
        h.update(frame)
        return frame + h.digest()


class Opener:
    """Checks incoming frames and remembers the last seq accepted per key expression. Frames of one key
    expression are opened by one thread (its subscriber's worker), so the check and the update of its
    last seq need no lock."""

    def __init__(self, key: bytes | None, window_s: float = REPLAY_WINDOW_S):
        self.key = None if key is None else check_key(key)
        self.window_s = float(window_s)
        # per key expression a frame was accepted on: [its pre-keyed hash (None unkeyed), the last seq]; one
        # lookup serves the tag and the replay check, and strangers' key expressions are never entered
        self._heard: dict[str, list] = {}

    def open(self, key_expr: str, data: bytes) -> bytes:
        """The message inside ``data`` received on ``key_expr``; EnvelopeError if refused."""
        try:
            head, seq = _unpack(data)
        except struct.error:
            raise EnvelopeError(Refusal.malformed, f"envelope: truncated ({len(data)} bytes)") from None
        heard = self._heard.get(key_expr)
        keyed = None
        if head == _TAGGED:
            end = len(data) - TAG_BYTES
            if end < _HEADER_BYTES:
                raise EnvelopeError(Refusal.malformed, "envelope: truncated tag")
            if self.key:
                keyed = prekeyed(self.key, key_expr) if heard is None else heard[0]
                h = keyed.copy()
                h.update(data[:end])
                if not _same(data[end:], h.digest()):
                    raise EnvelopeError(Refusal.forged, "envelope: tag does not verify under the run key")
        elif head != _UNTAGGED:
            raise EnvelopeError(Refusal.malformed, f"envelope: bad header {bytes(data[:4])!r}")
        elif self.key:
            raise EnvelopeError(Refusal.forged, "envelope: untagged frame where the run key is required")
        else:
            end = len(data)
        # in seconds as floats: no int() of the clock, and the rounding is under a microsecond until 2255
        if abs(seq * 1e-6 - _now()) > self.window_s:
            raise EnvelopeError(Refusal.stale, f"envelope: stamp {seq / 1e6:.3f} s is outside the "
                                               f"{self.window_s:.0f} s window of this receiver's clock")
        if heard is None:
            self._heard[key_expr] = [keyed, seq]  # authentic (if keyed): a key expression of the run
        elif seq > heard[1]:
            heard[1] = seq
        else:
            raise EnvelopeError(Refusal.replayed, f"envelope: seq {seq} already seen on {key_expr[:80]}")
        return data[_HEADER_BYTES:end]
