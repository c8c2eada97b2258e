"""The authenticated envelope around every message of a run (decisions D3, D99).

Frame layout (integers big-endian)::

    b"DE" | version u8 | flags u8 | seq u64 | message | [tag 16 B]

``tag`` (flag ``TAGGED``) is keyed BLAKE2b-128 under the run key over the
key expression the frame is published on, a NUL, then header, seq and message.
The key expression under the tag binds a frame to its sender's key: a control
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

Sealing and opening are one compiled call each (bus/_envelope.c): the framing, the
tag with its key expression's state after the key's block kept, the checks in the
order above. This module holds what is Python's: the refusal kinds, their
exception, the run key's check and the stamp window.
"""

from __future__ import annotations

from enum import StrEnum

from bus import _envelope
from bus._envelope import TAG_BYTES, Prekeyed

__all__ = ["KEY_BYTES", "REPLAY_WINDOW_S", "TAG_BYTES", "EnvelopeError", "Opener", "Prekeyed", "Refusal", "Sealer",
           "check_key"]

KEY_BYTES = 32  # a fresh run key: 256 random bits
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


_envelope.refuse_with(EnvelopeError, Refusal)


def check_key(key: bytes) -> bytes:
    """A run key as read from a key file or the environment: at least 16 bytes."""
    if len(key) < 16:
        raise ValueError(f"run key: {len(key)} bytes; a run key has at least 16 (dnmpc up writes {KEY_BYTES})")
    return key[:64]  # BLAKE2b takes keys of up to 64 bytes


class Sealer(_envelope.Sealer):
    """Wraps a process's outgoing messages: ``seal(key_expr, message) -> bytes``, the frame. One per
    process; seq is read and advanced inside the one C call, with nothing between that lets another
    thread run, so threads that share a sealer never send the same seq."""

    __slots__ = ()

    def __init__(self, key: bytes | None):
        super().__init__(None if key is None else check_key(key))


class Opener(_envelope.Opener):
    """Checks incoming frames, ``open(key_expr, data) -> bytes`` (the message, or EnvelopeError), and
    remembers the last seq accepted per key expression; strangers' key expressions are never entered."""

    __slots__ = ()

    def __init__(self, key: bytes | None, window_s: float = REPLAY_WINDOW_S):
        super().__init__(None if key is None else check_key(key), window_s)
