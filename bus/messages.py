"""Control-plane messages between the supervisor and agents (msgpack, versioned, checked).

    Measurement  supervisor -> agent i, at each of i's sampling instants:
                 [version, "m", step, t_ref, x, n_deliveries, stop]
                 t_ref: the reference time of the instant (lockstep: the agent's beacon)
                 n_deliveries: how many plan deliveries were published to i since the
                 previous measurement, so the agent knows what is due before it solves
                 (lockstep: deliveries are released by simulated time).
    Control      agent i -> supervisor: [version, "c", step, u, source, solve_ms, cost, codec_error,
                 offset_estimate, slack, codec, rejected]
                 codec_error: the largest position error of the plan just sent, as decoded;
                 offset_estimate: i's estimate of its clock offset (local - reference);
                 slack: the largest slack of the soft state constraints in the plan followed;
                 codec: the spec of the codec the plan was sent with (escalated by the error guard);
                 rejected: how many messages i has refused so far, by kind (bus/rejections.py),
                 so that agents' refusals reach the run's summary
    Beacon       supervisor -> every agent, wall clock only, every 0.1 s of reference time:
                 [version, "b", seq, t_ref, epoch, rtf]: t_ref the reference time at sending; reference
                 time is rtf (wall seconds since epoch), which agents' emulated clocks run on
                 (bus/clock.py)
    FaultRequest any client (the live view) -> supervisor: [version, "f", seq, action, id, to, seconds]
                 a fault to inject now through the supervisor's fault machinery (REQUEST_ACTIONS)

Decoding raises only MessageError, naming the field at fault. A receiver that knows
the model passes its dimensions (``nx`` of a measurement, ``nu`` of a control), and
a vector of another length is refused, as are non-finite numbers and wrong types.
Every message travels in the run's envelope (bus/envelope.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgpack

VERSION = 3  # 2: the measurement no longer carries the agent's clock; beacons. 3: the control's slack, codec, rejected


# The source of a control an agent sends unasked: its safe stop when the supervisor fell silent.
SUPERVISOR_LOST = "supervisor_lost"


MAX_VECTOR = 64  # states or inputs of one vehicle
MAX_DELIVERIES = 10_000  # announced by one measurement: an agent waits for each
MAX_SOURCE_CHARS = 32
MAX_REJECTED_KINDS = 16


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
    slack: float = 0.0
    codec: str = ""
    rejected: tuple[tuple[str, int], ...] = ()  # (kind, count) of the messages the agent refused so far


def _floats(field: str, v, size: int | None) -> tuple[float, ...]:
    if not isinstance(v, list) or not 1 <= len(v) <= MAX_VECTOR:
        raise MessageError(f"{field}: expected 1..{MAX_VECTOR} numbers")
    if size is not None and len(v) != size:
        raise MessageError(f"{field}: expected {size} numbers (the model's), got {len(v)}")
    out = []
    for x in v:
        if not isinstance(x, float | int) or isinstance(x, bool) or not math.isfinite(x):
            raise MessageError(f"{field}: expected finite numbers, got {x!r}")
        out.append(float(x))
    return tuple(out)


def _finite(field: str, v, nan_ok: bool = False) -> float:
    if not isinstance(v, float) or not (math.isfinite(v) or (nan_ok and math.isnan(v))):
        raise MessageError(f"{field}: expected a finite number, got {v!r}")
    return v


def _count(field: str, v, hi: int) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= hi:
        raise MessageError(f"{field}: expected an integer in [0, {hi}], got {v!r}")
    return v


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
                          float(c.cost), float(c.codec_error), float(c.offset_estimate), float(c.slack), c.codec,
                          dict(c.rejected)])


def _body(data: bytes, kind: str, size: int, counter: str = "step") -> list:
    try:
        body = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as exc:
        raise MessageError(f"message: not msgpack ({type(exc).__name__})") from None
    if not isinstance(body, list) or len(body) != size:
        raise MessageError(f"message: expected an array of {size} fields")
    if body[0] != VERSION:
        raise MessageError(f"version: {str(body[0])[:16]} not supported (supported: {VERSION})")
    if body[1] != kind:
        raise MessageError(f"kind: expected {kind!r}, got {str(body[1])[:16]!r}")
    _count(counter, body[2], 2**63 - 1)
    return body


def decode_measurement(data: bytes, nx: int | None = None) -> Measurement:
    """A measurement; with ``nx``, x must have the model's nx states."""
    _, _, step, t_ref, x, n, stop = _body(data, "m", 7)
    if not isinstance(stop, bool):
        raise MessageError(f"stop: expected true or false, got {type(stop).__name__}")
    return Measurement(step=step, t_ref=_finite("t_ref", t_ref), x=_floats("x", x, nx),
                       n_deliveries=_count("n_deliveries", n, MAX_DELIVERIES), stop=stop)


def decode_beacon(data: bytes) -> Beacon:
    _, _, seq, t_ref, epoch, rtf = _body(data, "b", 6, counter="seq")
    b = Beacon(seq=seq, t_ref=_finite("t_ref", t_ref), epoch=_finite("epoch", epoch), rtf=_finite("rtf", rtf))
    if not b.rtf > 0:
        raise MessageError(f"rtf: expected a positive number, got {rtf!r}")
    return b


def decode_control(data: bytes, nu: int | None = None) -> Control:
    """A control; with ``nu``, u must have the model's nu inputs."""
    _, _, step, u, source, solve_ms, cost, codec_error, offset_estimate, slack, codec, rejected = _body(data, "c", 12)
    if not isinstance(source, str) or len(source) > MAX_SOURCE_CHARS:
        raise MessageError(f"source: expected a string of at most {MAX_SOURCE_CHARS} characters")
    if not isinstance(codec, str) or len(codec) > MAX_SOURCE_CHARS:
        raise MessageError(f"codec: expected a string of at most {MAX_SOURCE_CHARS} characters")
    if not isinstance(rejected, dict) or len(rejected) > MAX_REJECTED_KINDS or not all(
            isinstance(k, str) and len(k) <= MAX_SOURCE_CHARS for k in rejected):
        raise MessageError(f"rejected: expected a map of at most {MAX_REJECTED_KINDS} kinds to counts")
    slack = _finite("slack", slack)
    if slack < 0:
        raise MessageError(f"slack: expected a number >= 0, got {slack}")
    return Control(step=step, u=_floats("u", u, nu), source=source, solve_ms=_finite("solve_ms", solve_ms),
                   cost=_finite("cost", cost, nan_ok=True), codec_error=_finite("codec_error", codec_error),
                   offset_estimate=_finite("offset_estimate", offset_estimate), slack=slack, codec=codec,
                   rejected=tuple((k, _count(f"rejected.{k}", n, 2**63 - 1)) for k, n in sorted(rejected.items())))
