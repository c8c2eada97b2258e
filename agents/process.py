"""One agent as an OS process (Algorithm 7, online part), lockstep with the supervisor.

Every measurement (one per own sampling instant, on the agent's own clock):
estimate the clock offset (lockstep: from the measurement, which is the
beacon; wall clock: from the supervisor's beacons, bus/clock.py), take the deliveries
it announces, decode them, convert their stamps (sender local time) to
reference time with the offset each packet carries, keep each neighbour's
latest plan and the leader's (directly or relayed, hop count kept), solve
the OCP, publish the compressed plan stamped with local time (relaying the
leader's), then the control. A bad packet is counted and
dropped, never fatal. Without a measurement for ``silence_s`` the agent
falls back to a safe stop (thrust off) and says so, until measurements return.
"""

from __future__ import annotations

import logging
import os
import resource
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from agents.controller import Controller, Source
from agents.models.base import VehicleModel
from agents.neighbours import constant_velocity_tail, resample
from agents.ocp import CollisionSpec, OcpProblem, OcpSolver, StepParams
from agents.reference import WaypointPath, unwrap_heading
from bus.clock import LocalClock, OffsetEstimator
from bus.codecs import Trajectory, codec_by_id, codec_from_spec
from bus.keys import RunKeys
from bus.messages import SUPERVISOR_LOST, Control, MessageError, decode_beacon, decode_measurement, encode_control
from bus.packet import Packet, PacketError, Plan, Relay, decode_packet, encode_packet
from bus.session import Inbox, connector, open_session, publisher

log = logging.getLogger("dnmpc.agent")


@dataclass(frozen=True)
class AgentConfig:
    id: int
    run: str
    endpoint: str
    model: VehicleModel
    Np: int
    Nc: int
    Q: np.ndarray
    R: np.ndarray
    S: tuple[np.ndarray, ...]  # one per neighbour, in ``neighbours`` order
    neighbours: tuple[int, ...]  # G^i: the agents i receives from
    align: np.ndarray  # (M, nz) a^ij = slot_j - slot_i on the positions [5.95]
    leader: int
    slot: np.ndarray  # own formation position relative to the leader
    reference: WaypointPath
    u_cruise: np.ndarray  # trim input of the cruise speed: the terminal law's u_ref
    K: np.ndarray | None  # terminal gain on the goal error in the goal's heading frame; None: 0 (D11, D17)
    collision: CollisionSpec
    codec: str
    delta_bar: float  # packets older than this are ignored [5.23]
    constraint_margin: float = 0.0  # rho_x of the online OCP at every step (decisions D15)
    constrained_states: tuple[int, ...] = ()  # rows of x with box constraints in the OCP
    silence_s: float = 30.0
    clock: LocalClock = LocalClock()  # this agent's own clock (offset, drift from reference time)


@dataclass
class _Known:
    traj: Trajectory  # on reference time
    stamp: float  # reference time of its first sample (the origin's: two-hop delays add up)


def _trajectory(plan: Plan, offset: float) -> Trajectory:
    """A plan on reference time: its sender's local stamps less the sender's clock offset."""
    return codec_by_id(plan.codec_id, plan.codec_param).decode(plan.payload, plan.sample_times() - offset, plan.n)


class Agent:
    def __init__(self, cfg: AgentConfig):
        self.cfg = cfg
        pb = OcpProblem(model=cfg.model, Np=cfg.Np, Nc=cfg.Nc, Q=cfg.Q, R=cfg.R, S=cfg.S, K=cfg.K,
                        heading_frame=cfg.K is not None,
                        collision=cfg.collision, constrained_states=cfg.constrained_states)
        self.controller = Controller(OcpSolver(pb))
        self.codec = codec_from_spec(cfg.codec)
        self.plans: dict[int, _Known] = {}
        self.leader_plan: _Known | None = None
        self.leader_packet_plan: tuple[Plan, int, float] | None = None  # what we relay: plan, hops, offset
        self.offset = 0.0  # estimate of (local - reference) from the beacons
        self.counts: Counter[str] = Counter()
        self.seq = 0

    def receive(self, data: bytes, now: float) -> None:
        """One delivered packet: validated, stale ones ignored, the leader's plan kept for relaying."""
        try:
            pkt = decode_packet(data)
        except PacketError as exc:
            self.counts["rejected"] += 1
            log.warning("agent %d: packet rejected: %s", self.cfg.id, exc)
            return
        sent = pkt.plan.stamp - pkt.offset  # reference time
        if now - sent > self.cfg.delta_bar:  # the packet's delay, estimated from both clocks [5.23]
            self.counts["stale"] += 1
            return
        self.counts["received"] += 1
        known = _Known(_trajectory(pkt.plan, pkt.offset), sent)
        if pkt.agent_id in self.cfg.neighbours:
            old = self.plans.get(pkt.agent_id)
            if old is None or old.stamp < known.stamp:
                self.plans[pkt.agent_id] = known
        candidates = []
        if pkt.agent_id == self.cfg.leader:
            candidates.append((pkt.plan, 1, pkt.offset))
        if pkt.relay is not None and pkt.relay.origin == self.cfg.leader:
            candidates.append((pkt.relay.plan, pkt.relay.hops + 1, pkt.relay.origin_offset))
        for plan, hops, offset in candidates:
            stamp = plan.stamp - offset
            if self.leader_plan is None or stamp > self.leader_plan.stamp:
                self.leader_plan = _Known(_trajectory(plan, offset), stamp)
                self.leader_packet_plan = (plan, hops, offset)

    def goal(self, t: float, z0: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        times = t + cfg.model.T * np.arange(cfg.Np + 1)
        if cfg.id == cfg.leader:
            g = cfg.reference(times)
        elif self.leader_plan is not None:  # the leader's plan, shifted to our slot (decisions D11)
            g, _ = resample(self.leader_plan.traj, times)
            g = g.copy()
            g[:, :2] += cfg.slot
        else:  # nothing heard from the leader yet: keep going as we are
            g = constant_velocity_tail(z0, times - t)
        return unwrap_heading(g, z0[2])

    def step(self, t: float, x: np.ndarray) -> tuple[Control, bytes]:
        """One sampling instant at (estimated) reference time t."""
        cfg = self.cfg
        mdl = cfg.model
        z0 = np.asarray(mdl.output(x, cfg.u_cruise)).ravel()
        times = t + mdl.T * np.arange(cfg.Np + 1)
        neigh = np.zeros((len(cfg.neighbours), cfg.Np + 1, mdl.nz))
        active = np.zeros(len(cfg.neighbours))
        for s, j in enumerate(cfg.neighbours):
            known = self.plans.get(j)
            if known is not None and t - known.stamp <= cfg.delta_bar:
                neigh[s], _ = resample(known.traj, times)  # tail recovery [5.22]
                active[s] = 1.0
        sp = StepParams(x0=x, goal=self.goal(t, z0), u_ref=cfg.u_cruise,
                        neighbours=neigh if len(cfg.neighbours) else None, active=active, align=cfg.align,
                        rho_x=np.full(cfg.Np + 1, cfg.constraint_margin))
        step = self.controller.step(sp)
        plan_z = step.solution.outputs
        payload = self.codec.encode(times, plan_z)
        back = self.codec.decode(payload, times, mdl.nz)(times)
        codec_error = float(np.max(np.abs(back[:, :2] - plan_z[:, :2])))
        plan = Plan(stamp=float(t + self.offset), T=mdl.T, np=cfg.Np + 1, n=mdl.nz, codec_id=self.codec.codec_id,
                    codec_param=self.codec.param, payload=payload)  # stamped with local time
        relay = None
        if cfg.id != cfg.leader and self.leader_packet_plan is not None:
            p, hops, offset = self.leader_packet_plan
            relay = Relay(origin=cfg.leader, hops=hops, plan=p, origin_offset=offset)
        pkt = Packet(agent_id=cfg.id, seq=self.seq, plan=plan, relay=relay, offset=self.offset)
        self.seq += 1
        cost = step.solution.cost if step.source is Source.optimal else float("nan")
        return Control(step=0, u=tuple(step.u), source=str(step.source), solve_ms=step.solve_ms, cost=cost,
                       codec_error=codec_error, offset_estimate=self.offset), encode_packet(pkt)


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
            else:  # lockstep: the measurement is the beacon and simulated time waits, so this is exact
                agent.offset = cfg.clock.at(m.t_ref) - m.t_ref
                now = m.t_ref
            for _ in range(m.n_deliveries):  # lockstep: what is due is announced
                d = deliveries.get(timeout=cfg.silence_s)
                if d is None:
                    agent.counts["missing_deliveries"] += 1
                    break
                agent.receive(d[1], now)
            for d in deliveries.drain():  # wall clock: nothing is announced, take what has arrived
                agent.receive(d[1], now)
            control, packet = agent.step(now, np.asarray(m.x))
            if agent.seq == 1:  # `dnmpc bench agent` reads this line
                log.info("agent %d first solve %.2f s after process start, peak RSS %.0f MB",
                         cfg.id, process_age_s(), peak_rss_mb())
            plan_pub.put(packet)
            control_pub.put(encode_control(Control(**{**control.__dict__, "step": m.step})))
        beacons.undeclare()
        token.undeclare()
    log.info("agent %d done: %s, peak RSS %.0f MB", cfg.id, dict(agent.counts), peak_rss_mb())
    return 0
