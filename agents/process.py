"""One agent as an OS process: the pure ``Agent`` (agents/agent.py) driven over Zenoh.

Every measurement (one per own sampling instant, on the agent's own clock):
estimate the clock offset (lockstep: from the measurement, which is the
beacon; wall clock: from the supervisor's beacons, bus/clock.py), take the
deliveries it announces, hand them to the agent, step it, publish the
compressed plan, then the control. Without a measurement for ``silence_s``
the agent falls back to a safe stop (thrust off) and says so, until
measurements return.
"""

from __future__ import annotations

import logging
import os
import resource
import time

import numpy as np

from agents.agent import Agent, AgentConfig
from bus.clock import OffsetEstimator
from bus.codecs import codec_from_spec
from bus.keys import RunKeys
from bus.messages import SUPERVISOR_LOST, Control, MessageError, decode_beacon, decode_measurement, encode_control
from bus.session import Inbox, connector, open_session, publisher

log = logging.getLogger("dnmpc.agent")


def process_age_s() -> float:
    """Seconds since this OS process started (Linux /proc), not since Python's imports."""
    ticks = os.sysconf("SC_CLK_TCK")
    start = int(open("/proc/self/stat").read().rsplit(")", 1)[1].split()[19]) / ticks
    return float(open("/proc/uptime").read().split()[0]) - start


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(cfg: AgentConfig) -> int:
    keys = RunKeys(cfg.run)
    agent = Agent(cfg)
    # Pay the codec's first-call cost (torch's import for nn: ~2.8 s) before saying ready.
    warm = np.zeros((cfg.Np + 1, cfg.model.nz))
    codec_from_spec(cfg.codec).encode(cfg.model.T * np.arange(cfg.Np + 1), warm)
    with open_session(connector(cfg.endpoint)) as session:
        measurements = Inbox(session, keys.measure(cfg.id))
        deliveries = Inbox(session, keys.deliver(cfg.id))
        plan_pub = publisher(session, keys.plan(cfg.id))
        control_pub = publisher(session, keys.control(cfg.id))
        estimator = OffsetEstimator()
        wall: dict[str, float] = {}  # epoch and rtf of the beacons (wall clock only)

        def read_clock() -> float:  # our clock now, emulated on the wall clock (bus/clock.py)
            return cfg.clock.at((time.time() - wall["epoch"]) * wall["rtf"])

        def on_beacon(sample) -> None:  # read on arrival: the estimate is late by the beacon's transit only
            try:
                b = decode_beacon(sample.payload.to_bytes())
            except MessageError as exc:
                agent.counts["bad_beacons"] += 1
                log.warning("agent %d: beacon rejected: %s", cfg.id, exc)
                return
            wall.update(epoch=b.epoch, rtf=b.rtf)
            estimator.add(read_clock(), b.t_ref)

        beacons = session.declare_subscriber(keys.clock(), on_beacon)
        token = session.liveliness().declare_token(keys.alive("agent", cfg.id))
        log.info("agent %d ready (pid %d)", cfg.id, os.getpid())
        safe = cfg.model.safe_input()
        silent, last_step = False, 0
        while True:
            item = measurements.get(timeout=cfg.silence_s)
            if item is None:
                if not silent:  # once per silence; the supervisor applies it if it comes back
                    log.error("agent %d: no measurement for %.0f s: supervisor lost; safe stop (thrust off) "
                              "until it returns", cfg.id, cfg.silence_s)
                    agent.counts["supervisor_timeouts"] += 1
                    control_pub.put(encode_control(Control(step=last_step, u=tuple(safe), source=SUPERVISOR_LOST,
                                                           solve_ms=0.0, cost=float("nan"),
                                                           offset_estimate=agent.offset)))
                silent = True
                continue
            if silent:
                log.info("agent %d: measurements again: resuming", cfg.id)
                silent = False
            newer = measurements.drain()
            if newer:  # wall clock, fallen behind: answer the newest measurement only
                agent.counts["skipped_measurements"] += len(newer)
                item = newer[-1]
            try:
                m = decode_measurement(item[1])
            except MessageError as exc:
                agent.counts["bad_measurements"] += 1
                log.warning("agent %d: measurement rejected: %s", cfg.id, exc)
                continue
            if m.stop:
                break
            last_step = m.step
            if wall and estimator.estimate is not None:  # our clock, less the offset the beacons give
                agent.offset = estimator.estimate
                now = read_clock() - agent.offset
            else:
                now = agent.lockstep_now(m)
            taken = []
            for _ in range(m.n_deliveries):  # lockstep: what is due is announced
                d = deliveries.get(timeout=cfg.silence_s)
                if d is None:
                    agent.counts["missing_deliveries"] += 1
                    break
                taken.append(d[1])
            taken += [d[1] for d in deliveries.drain()]  # wall clock: nothing is announced, take what has arrived
            packet, control = agent.answer(m, taken, now)
            if agent.seq == 1:  # `dnmpc bench agent` reads this line
                log.info("agent %d first solve %.2f s after process start, peak RSS %.0f MB",
                         cfg.id, process_age_s(), peak_rss_mb())
            plan_pub.put(packet)
            control_pub.put(control)
        beacons.undeclare()
        token.undeclare()
    log.info("agent %d done: %s, peak RSS %.0f MB", cfg.id, dict(agent.counts), peak_rss_mb())
    return 0
