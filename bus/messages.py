"""Control-plane messages between the supervisor and agents (msgpack, versioned, checked).

    Measurement  supervisor -> agent i, at each of i's sampling instants:
                 [version, "m", step, t_ref, x, n_deliveries, stop]
                 t_ref: the reference time of the instant (lockstep: the agent's beacon)
                 n_deliveries: how many plan deliveries were published to i since the
                 previous measurement, so the agent knows what is due before it solves
                 (lockstep: deliveries are released by simulated time).
    Control      agent i -> supervisor: [version, "c", step, u, source, solve_ms, cost, codec_error,
                 offset_estimate]
                 codec_error: the largest position error of the plan just sent, as decoded;
                 offset_estimate: i's estimate of its clock offset (local - reference)
    Beacon       supervisor -> every agent, wall clock only, every 0.1 s of reference time:
                 [version, "b", seq, t_ref, epoch, rtf]: t_ref the reference time at sending; reference
                 time is rtf (wall seconds since epoch), which agents' emulated clocks run on
                 (bus/clock.py)
    FaultRequest any client (the live view) -> supervisor: [version, "f", seq, action, id, to, seconds]
                 a fault to inject now through the supervisor's fault machinery (REQUEST_ACTIONS)

Decoding raises only MessageError, naming the field at fault.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgpack

VERSION = 2  # 2: the measurement no longer carries the agent's clock; beacons


# The source of a control an agent sends unasked: its safe stop when the supervisor fell silent.
SUPERVISOR_LOST = "supervisor_lost"


class MessageError(ValueError):
    pass


@dataclass(frozen=True)
class Measurement:
    step: int
    t_ref: float
    x: tuple[float, ...]
    n_deliveries: int
    stop: bool = False


@dataclass(frozen=True)
class Beacon:
    seq: int
    t_ref: float
    epoch: float  # wall clock (Unix time) at reference time 0
    rtf: float  # reference seconds per wall second


@dataclass(frozen=True)
class Control:
    step: int
    u: tuple[float, ...]
    source: str
    solve_ms: float
    cost: float
    codec_error: float = 0.0
    offset_estimate: float = 0.0


def _floats(field: str, v, allow_nan: bool = False) -> tuple[float, ...]:
    if not isinstance(v, list) or not 1 <= len(v) <= 64:
        raise MessageError(f"{field}: expected 1..64 numbers")
    out = []
    for x in v:
        if not isinstance(x, float | int) or isinstance(x, bool) or (not allow_nan and not math.isfinite(x)):
            raise MessageError(f"{field}: expected finite numbers, got {x!r}")
        out.append(float(x))
    return tuple(out)


def encode_measurement(m: Measurement) -> bytes:
    return msgpack.packb([VERSION, "m", m.step, float(m.t_ref), [float(v) for v in m.x], m.n_deliveries, m.stop])


def encode_beacon(b: Beacon) -> bytes:
    return msgpack.packb([VERSION, "b", b.seq, float(b.t_ref), float(b.epoch), float(b.rtf)])


# What a live request may ask: kill or restart agent id, cut the link id -> to, partition (agent id
# apart from every other) for ``seconds`` of simulated time, stall the supervisor ``seconds`` wall seconds.
REQUEST_ACTIONS = ("kill_agent", "restart_agent", "cut_link", "partition", "stall_supervisor")


@dataclass(frozen=True)
class FaultRequest:
    seq: int
    action: str
    id: int = -1
    to: int = -1
    seconds: float = 0.0


def encode_fault_request(r: FaultRequest) -> bytes:
    return msgpack.packb([VERSION, "f", r.seq, r.action, r.id, r.to, float(r.seconds)])


def decode_fault_request(data: bytes) -> FaultRequest:
    _, _, seq, action, i, to, seconds = _body(data, "f", 7, counter="seq")
    if action not in REQUEST_ACTIONS:
        raise MessageError(f"action: {action!r} not in {REQUEST_ACTIONS}")
    for name, v in (("id", i), ("to", to)):
        if not isinstance(v, int) or isinstance(v, bool):
            raise MessageError(f"{name}: expected an integer, got {v!r}")
    if not isinstance(seconds, float) or not math.isfinite(seconds) or seconds < 0:
        raise MessageError(f"seconds: expected a finite number >= 0, got {seconds!r}")
    return FaultRequest(seq=seq, action=action, id=i, to=to, seconds=seconds)


def encode_control(c: Control) -> bytes:
    return msgpack.packb([VERSION, "c", c.step, [float(v) for v in c.u], c.source, float(c.solve_ms),
                          float(c.cost), float(c.codec_error), float(c.offset_estimate)])


def _body(data: bytes, kind: str, size: int, counter: str = "step") -> list:
    try:
        body = msgpack.unpackb(data, raw=False)
    except Exception as exc:
        raise MessageError(f"message: not msgpack ({type(exc).__name__})") from None
    if not isinstance(body, list) or len(body) != size:
        raise MessageError(f"message: expected an array of {size} fields")
    if body[0] != VERSION:
        raise MessageError(f"version: {body[0]!r} not supported (supported: {VERSION})")
    if body[1] != kind:
        raise MessageError(f"kind: expected {kind!r}, got {body[1]!r}")
    if not isinstance(body[2], int) or isinstance(body[2], bool) or body[2] < 0:
        raise MessageError(f"{counter}: expected a non-negative integer, got {body[2]!r}")
    return body


def decode_measurement(data: bytes) -> Measurement:
    _, _, step, t_ref, x, n, stop = _body(data, "m", 7)
    if not isinstance(t_ref, float) or not math.isfinite(t_ref):
        raise MessageError(f"t_ref: expected a finite number, got {t_ref!r}")
    if not isinstance(n, int) or n < 0:
        raise MessageError(f"n_deliveries: expected a non-negative integer, got {n!r}")
    return Measurement(step=step, t_ref=t_ref, x=_floats("x", x), n_deliveries=n, stop=bool(stop))


def decode_beacon(data: bytes) -> Beacon:
    _, _, seq, t_ref, epoch, rtf = _body(data, "b", 6, counter="seq")
    for name, v in (("t_ref", t_ref), ("epoch", epoch), ("rtf", rtf)):
        if not isinstance(v, float) or not math.isfinite(v):
            raise MessageError(f"{name}: expected a finite number, got {v!r}")
    if not rtf > 0:
        raise MessageError(f"rtf: expected a positive number, got {rtf!r}")
    return Beacon(seq=seq, t_ref=t_ref, epoch=epoch, rtf=rtf)


def decode_control(data: bytes) -> Control:
    _, _, step, u, source, solve_ms, cost, codec_error, offset_estimate = _body(data, "c", 9)
    if not isinstance(source, str) or len(source) > 32:
        raise MessageError(f"source: expected a short string, got {source!r}")
    if not isinstance(solve_ms, float) or not math.isfinite(solve_ms):
        raise MessageError("solve_ms: expected a finite number")
    if not isinstance(cost, float):
        raise MessageError("cost: expected a number")
    if not isinstance(codec_error, float) or not math.isfinite(codec_error):
        raise MessageError("codec_error: expected a finite number")
    if not isinstance(offset_estimate, float) or not math.isfinite(offset_estimate):
        raise MessageError("offset_estimate: expected a finite number")
    return Control(step=step, u=_floats("u", u), source=source, solve_ms=solve_ms, cost=cost, codec_error=codec_error,
                   offset_estimate=offset_estimate)
