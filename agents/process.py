"""One agent as an OS process: the pure ``Agent`` (agents/agent.py) driven over Zenoh.

Every measurement (one per own sampling instant, on the agent's own clock):
estimate the clock offset (lockstep: from the measurement, which is the
beacon; wall clock: from the supervisor's beacons, bus/clock.py), take the
deliveries it announces, hand them to the agent, step it, publish the
compressed plan, then the control. Without a measurement for ``silence_s``
the agent falls back to a safe stop (thrust off) and says so (bus/events.py);
if the supervisor's liveliness token is gone too, it exits with
EXIT_SUPERVISOR_LOST, else it waits and resumes when measurements return.
Every message travels in the run's envelope (bus/envelope.py); a refused one
is counted by kind (its controls carry the counts to the supervisor's
summary) and dropped, never fatal.
"""

from __future__ import annotations

import logging
import os
import time

import numpy as np

from agents.agent import Agent, AgentConfig
from bus import events
from bus.clock import OffsetEstimator
from bus.codecs import codec_from_spec
from bus.envelope import EnvelopeError, Opener, Refusal, Sealer
from bus.keys import RunKeys
from bus.messages import (
    SUPERVISOR_LOST,
    Control,
    Measurement,
    MessageError,
    decode_beacon,
    decode_measurement,
    encode_control,
)
from bus.packet import PacketError
from bus.phases import Phases, peak_rss_mb
from bus.session import Tls, connector, open_session
from bus.transport import Inbox, Transport, ZenohTransport

log = logging.getLogger("dnmpc.agent")

EXIT_SUPERVISOR_LOST = 3  # fell silent and its liveliness token is gone: nobody will stop us


def process_age_s() -> float:
    """Seconds since this OS process started (Linux /proc), not since Python's imports."""
    ticks = os.sysconf("SC_CLK_TCK")
    start = int(open("/proc/self/stat").read().rsplit(")", 1)[1].split()[19]) / ticks
    return float(open("/proc/uptime").read().split()[0]) - start


class _Process:
    """The agent's bus side: its subscriptions, publishers, envelope, clock estimate and supervisor watch."""

    def __init__(self, cfg: AgentConfig, transport: Transport, key: bytes | None = None):
        self.cfg, self.agent = cfg, Agent(cfg, tagged=key is not None)  # a keyed opener verified every tag
        self.keys = keys = RunKeys(cfg.run)
        self.sealer, self.opener = Sealer(key), Opener(key)
        self.measurements = Inbox(transport, keys.measure(cfg.id))
        self.deliveries = Inbox(transport, keys.deliver(cfg.id))
        self.plan_pub = transport.publisher(keys.plan(cfg.id))
        self.control_pub = transport.publisher(keys.control(cfg.id))
        self.estimator = OffsetEstimator()
        self.wall: dict[str, float] = {}  # epoch and rtf of the beacons (wall clock only)
        self.supervisor_seen = self.supervisor_up = False
        self.subs = [transport.subscribe(keys.clock(), self._on_beacon),
                     transport.watch_alive(keys.alive("supervisor"), self._on_supervisor)]
        self.token = transport.token(keys.alive("agent", cfg.id))
        self.last = (0, 0.0)  # step and reference time of the last measurement
        # CPU by phase, timed around the agent's own calls: the pure Agent keeps no benchmark code.
        # "agent": the rest of its step (neighbours' plans resampled, goal, packet built).
        self.cpu, a = Phases(), self.agent
        a.answer = self.cpu.timed("agent", a.answer)
        a.receive = self.cpu.timed("decode", a.receive)
        a.controller.step = self.cpu.timed("solve", a.controller.step)
        a.codec.encode = self.cpu.timed("encode", a.codec.encode)

    def _read(self, kind: str, key_expr: str, data: bytes, decode):
        """A message from the supervisor, opened and decoded; None (counted) if refused."""
        try:
            return decode(self.opener.open(key_expr, data))
        except EnvelopeError as exc:
            self.agent.rejections.add(kind, "supervisor", exc.reason, exc)
        except (MessageError, PacketError) as exc:
            self.agent.rejections.add(kind, "supervisor", Refusal.invalid, exc)
        return None

    def _delivered(self, item: tuple[str, bytes]) -> bytes | None:
        """The packet, authentic from the supervisor; Agent.receive checks its content."""
        return self._read("deliver", item[0], item[1], lambda d: d)

    def _send_control(self, c: Control) -> None:
        self.control_pub.put(self.sealer.seal(self.keys.control(self.cfg.id), encode_control(
            Control(**{**c.__dict__, "rejected": self.agent.rejections.by_kind()}))))

    def _read_clock(self) -> float:  # our clock now, emulated on the wall clock (bus/clock.py)
        return self.cfg.clock.at((time.time() - self.wall["epoch"]) * self.wall["rtf"])

    def _on_beacon(self, key: str, data: bytes) -> None:  # on arrival: late by the beacon's transit only
        b = self._read("clock", key, data, decode_beacon)
        if b is not None:
            self.wall.update(epoch=b.epoch, rtf=b.rtf)
            self.estimator.add(self._read_clock(), b.t_ref)

    def _on_supervisor(self, key: str, present: bool) -> None:
        self.supervisor_up = present
        self.supervisor_seen |= present

    def safe_stop(self) -> bool:
        """No measurement for silence_s: thrust off, said once; True when the supervisor is gone too."""
        cfg, a = self.cfg, self.agent
        gone = self.supervisor_seen and not self.supervisor_up
        log.error("agent %d: no measurement for %.0f s: supervisor %s; safe stop (thrust off)%s", cfg.id,
                  cfg.silence_s, "gone" if gone else "silent", ", exiting" if gone else " until it returns")
        a.counts["supervisor_timeouts"] += 1
        events.emit(events.SafeStop(id=cfg.id, t=self.last[1], supervisor_gone=gone))
        self._send_control(Control(step=self.last[0], u=tuple(cfg.model.safe_input()), source=SUPERVISOR_LOST,
                                   solve_ms=0.0, cost=float("nan"), offset_estimate=a.offset))
        return gone

    def answer(self, m: Measurement) -> None:
        """One sampling instant: clock offset, deliveries, the agent's step, its plan and control out."""
        cfg, a = self.cfg, self.agent
        self.last = (m.step, m.t_ref)
        if self.wall and self.estimator.estimate is not None:  # our clock, less the offset the beacons give
            a.offset = self.estimator.estimate
            now = self._read_clock() - a.offset
        else:
            now = a.lockstep_now(m)
        taken: list[bytes] = []
        while len(taken) < m.n_deliveries:  # lockstep: what is due is announced; forgeries are not counted
            d = self.deliveries.get(timeout=cfg.silence_s)
            if d is None:
                a.counts["missing_deliveries"] += 1
                break
            if (packet := self._delivered(d)) is not None:
                taken.append(packet)
        taken += [p for p in map(self._delivered, self.deliveries.drain()) if p is not None]  # wall: what came
        packet, control = a.answer(m, taken, now)
        if a.seq == 1:
            events.emit(events.FirstSolve(id=cfg.id, age_s=process_age_s(), cpu_s=time.process_time(),
                                         rss_mb=peak_rss_mb()))
        self.plan_pub.put(self.sealer.seal(self.keys.plan(cfg.id), packet))
        self._send_control(control)

    def next_measurement(self) -> Measurement | None | bool:
        """The newest valid measurement (wall clock, fallen behind: the others are skipped); None on
        silence; False when only refused ones came (a forgery must neither count as a measurement nor
        hide a genuine one)."""
        item = self.measurements.get(timeout=self.cfg.silence_s)
        if item is None:
            return None
        valid = [m for m in (self._read("measure", k, d, lambda b: decode_measurement(b, nx=self.cfg.model.n))
                             for k, d in [item, *self.measurements.drain()]) if m is not None]
        if not valid:
            return False
        self.agent.counts["skipped_measurements"] += len(valid) - 1
        return valid[-1]

    def close(self) -> None:
        self.measurements.close()
        self.deliveries.close()
        for sub in self.subs:
            sub.undeclare()
        self.token.undeclare()

    def run(self) -> int:
        silent = False
        self.cpu.start()  # on the thread that runs the loop (in process: each agent's own)
        while True:
            m = self.next_measurement()
            if m is False:
                continue
            if m is None:  # said once per silence; the supervisor applies it if it comes back
                if self.safe_stop() if not silent else (self.supervisor_seen and not self.supervisor_up):
                    return EXIT_SUPERVISOR_LOST
                silent = True
                continue
            if silent:
                log.info("agent %d: measurements again: resuming", self.cfg.id)
                silent = False
            if m.stop:
                return 0
            self.answer(m)


def main(cfg: AgentConfig, key: bytes | None = None, tls: Tls | None = None) -> int:
    """The agent over Zenoh; every message in the run's envelope under ``key`` (None: an insecure run)."""
    # Pay the codec's first-call cost (torch's import for nn: ~2.8 s) before saying ready.
    codec_from_spec(cfg.codec).encode(cfg.model.T * np.arange(cfg.Np + 1), np.zeros((cfg.Np + 1, cfg.model.nz)))
    with open_session(connector(cfg.endpoint, tls=tls, lease_ms=cfg.lease_ms)) as session:
        proc = _Process(cfg, ZenohTransport(session), key)
        log.info("agent %d ready (pid %d)", cfg.id, os.getpid())
        code = proc.run()
        cpu = proc.cpu.seconds()
        proc.close()
    counts = dict(proc.agent.counts)
    log.info("agent %d done: %s, refused %s, peak RSS %.0f MB", cfg.id, counts, proc.agent.rejections.summary(),
             peak_rss_mb())
    if code == 0:
        events.emit(events.Done(id=cfg.id, counts=counts, rss_mb=peak_rss_mb(), cpu_s=cpu))
    return code
