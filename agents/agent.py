"""One agent (Algorithm 7, online part), without transport: packets in, a control and a packet out.

At each sampling instant: take the delivered packets, convert their stamps
(sender local time) to reference time with the offset each packet carries,
keep each neighbour's latest plan and the leader's (directly or relayed,
hop count kept), solve the OCP, and return the control and the compressed
plan stamped with local time (relaying the leader's). A bad packet is
counted and dropped, never fatal. agents/process.py drives it over Zenoh.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass

import numpy as np

from agents.buffered import Buffered
from agents.controller import Controller, Source
from agents.models.base import VehicleModel
from agents.neighbours import constant_velocity_tail, resample
from agents.ocp import CollisionSpec, OcpProblem, OcpSolver, StepParams
from agents.reference import PathClock, WaypointPath, slot_approach, unwrap_heading
from agents.right_of_way import RightOfWay, way_clear
from bus.clock import LocalClock
from bus.codecs import Trajectory, codec_by_id
from bus.codecs.guard import CodecGuard
from bus.envelope import Refusal
from bus.messages import Control, Measurement
from bus.packet import Packet, PacketError, Plan, Relay, decode_packet, encode_packet
from bus.rejections import Rejections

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
    leader: int | None  # None: every agent flies to its own goal
    # Formation slots relative to the leader, of every agent by id, from each time on (reconfigurations);
    # the alignment a^ij = slot_j - slot_i on the positions [5.95]
    slots: tuple[tuple[float, dict[int, tuple[float, float]]], ...]
    reference: WaypointPath | None  # own goal (the leader's reference, a goal, way-points); None: a slot
    u_cruise: np.ndarray  # trim input of the cruise speed: the terminal law's u_ref
    K: np.ndarray | None  # terminal gain on the goal error in the goal's heading frame; None: 0 (D11, D17)
    collision: CollisionSpec
    codec: str
    xi_N: float  # compression error bound the tightening assumes [5.20]: the codec guard keeps to it
    delta_bar: float  # packets older than this are ignored [5.23]
    constraint_margin: float = 0.0  # rho_x of the online OCP at every step (decisions D15)
    constrained_states: tuple[int, ...] = ()  # rows of x with box constraints in the OCP
    silence_s: float = 30.0
    clock: LocalClock = LocalClock()  # this agent's own clock (offset, drift from reference time)
    lease_ms: int | None = None  # the Zenoh lease (bus/session.py); None: Zenoh's
    keep_right: float = 0.0  # unit of the goal's offset to the right in conflicts (agents/right_of_way.py); 0: off
    leash: float | None = None  # an own path waits while the vehicle is farther than this; None: never
    approach: float | None = None  # a follower farther than this from its slot heads straight for it; None: never
    cruise_speed: float = 0.0  # the reference's speed: the cap of a follower's catch-up (``approach``)


@dataclass
class _Known:
    traj: Trajectory  # on reference time
    stamp: float  # reference time of its first sample (the origin's: two-hop delays add up)


# The goal keeps this many R_min from every neighbour's plan (agents/right_of_way.py): R_min, the
# separation penalty's margin (1 m) and room for the plan to deviate from its goal.
CLEARANCE = 1.5
# A neighbour this many R_min ahead of the own position may still meet the goal within a few horizons:
# a held-up vehicle catches up at its path's speed only where none is that near (decisions D94); the
# right of way relaxes fast only while every neighbour twice as near the own plan moves away (D93).
MARGIN = 2 * CLEARANCE


def _trajectory(plan: Plan, offset: float) -> Trajectory:
    """A plan on reference time: its sender's local stamps less the sender's clock offset."""
    return codec_by_id(plan.codec_id, plan.codec_param).decode(plan.payload, plan.sample_times() - offset, plan.n)


class Agent:
    def __init__(self, cfg: AgentConfig, tagged: bool = False):
        """``tagged``: packets travel in envelopes tagged under the run key, which cover them, so they go
        without their CRC and come without it (bus/packet.py)."""
        self.cfg, self.tagged = cfg, tagged
        pb = OcpProblem(model=cfg.model, Np=cfg.Np, Nc=cfg.Nc, Q=cfg.Q, R=cfg.R, S=cfg.S, K=cfg.K,
                        heading_frame=cfg.K is not None,
                        collision=cfg.collision, constrained_states=cfg.constrained_states)
        self.controller = Controller(OcpSolver(pb))
        self.output = Buffered(cfg.model.output)  # z = output(x, u) per step, without CasADi's call overhead
        self.codec = CodecGuard(cfg.codec, cfg.xi_N, tuple(cfg.model.position))
        self.plans: dict[int, _Known] = {}
        self.leader_plan: _Known | None = None
        self.leader_packet_plan: tuple[Plan, int, float] | None = None  # what we relay: plan, hops, offset
        self.offset = 0.0  # estimate of (local - reference) from the beacons
        self.counts: Counter[str] = Counter()
        self.rejections = Rejections(log, f"agent {cfg.id}")  # refused messages, by kind and sender
        self.seq = 0
        self.path_clock = PathClock(cfg.leash) if cfg.leash is not None else None
        r_min = cfg.collision.r_min
        self.right_of_way = RightOfWay(cfg.keep_right, CLEARANCE * r_min, tuple(cfg.model.position), 2 * MARGIN * r_min)
        self.plan: np.ndarray | None = None  # the last plan's outputs, shifted to the next step

    def receive(self, data: bytes, now: float) -> None:
        """One delivered packet: validated, stale ones ignored, the leader's plan kept for relaying."""
        try:
            pkt = decode_packet(data, n=self.cfg.model.nz, tagged=self.tagged)
            if pkt.agent_id not in self.cfg.neighbours:  # the supervisor carries plans along our edges only
                raise PacketError(f"agent_id: {pkt.agent_id} is not a neighbour {list(self.cfg.neighbours)}")
        except PacketError as exc:
            self.rejections.add("deliver", "supervisor", Refusal.invalid, exc)
            return
        sent = pkt.plan.stamp - pkt.offset  # reference time
        if now - sent > self.cfg.delta_bar:  # the packet's delay, estimated from both clocks [5.23]
            self.counts["stale"] += 1
            return
        self.counts["received"] += 1
        known = _Known(_trajectory(pkt.plan, pkt.offset), sent)
        old = self.plans.get(pkt.agent_id)
        if old is None or old.stamp < known.stamp:
            self.plans[pkt.agent_id] = known
        candidates = []  # the leader's plan: its own packet, decoded just above, or a relay, decoded if newer
        if pkt.agent_id == self.cfg.leader:
            candidates.append((pkt.plan, 1, pkt.offset, known))
        if pkt.relay is not None and pkt.relay.origin == self.cfg.leader:
            candidates.append((pkt.relay.plan, pkt.relay.hops + 1, pkt.relay.origin_offset, None))
        for plan, hops, offset, decoded in candidates:
            stamp = plan.stamp - offset
            if self.leader_plan is None or stamp > self.leader_plan.stamp:
                self.leader_plan = decoded or _Known(_trajectory(plan, offset), stamp)
                self.leader_packet_plan = (plan, hops, offset)

    def slots_at(self, t: float) -> dict[int, tuple[float, float]]:
        """Every agent's formation slot in force at time t (the last reconfiguration before it)."""
        return next(slots for start, slots in reversed(self.cfg.slots) if start <= t + 1e-9)

    def align(self, t: float) -> np.ndarray:
        """a^ij = slot_j - slot_i on the positions, per neighbour slot [5.95]."""
        cfg, slots = self.cfg, self.slots_at(t)
        a = np.zeros((len(cfg.neighbours), cfg.model.nz))
        for k, j in enumerate(cfg.neighbours):
            a[k, :2] = np.subtract(slots[j], slots[cfg.id])
        return a

    def goal(self, t: float, z0: np.ndarray, nearby: np.ndarray | None = None) -> np.ndarray:
        """The goal trajectory at the horizon's steps from t; ``nearby``: the active neighbours'
        positions now (rows), which hold back an own path's catch-up."""
        cfg = self.cfg
        times = t + cfg.model.T * np.arange(cfg.Np + 1)
        if cfg.reference is not None and self.path_clock is None:  # the leader's reference
            g = cfg.reference(times)
        elif cfg.reference is not None:  # the agent's own path; on beyond its point only with the way clear
            # where no offset holds, the homing run turns back at the turn-rate bound at the path's speed (D95)
            # and catches up with the way ahead clear (D94)
            free = self.right_of_way.offset == 0
            radius = cfg.reference.speed / cfg.model.turn_rate_max if free else 0.0
            reach = MARGIN * cfg.collision.r_min
            g = self.path_clock.goal(t, z0, cfg.reference, times - t, radius,
                                     lambda p: free and way_clear(z0[:2], p, nearby, reach))
        elif self.leader_plan is not None:  # the leader's plan, shifted to our slot (decisions D11)
            g, _ = resample(self.leader_plan.traj, times)
            g = g.copy()
            first = self.slots_at(times[0])  # one formation over the horizon but at a reconfiguration: its slot
            g[:, :2] += first[cfg.id] if self.slots_at(times[-1]) is first else \
                np.array([self.slots_at(tk)[cfg.id] for tk in times])
            if cfg.approach is not None and np.linalg.norm(g[0, :2] - z0[:2]) > cfg.approach:
                g = slot_approach(g, z0[:2], times - t, cfg.cruise_speed, cfg.model.coast_rate or 1.0)
        else:  # nothing heard from the leader yet: keep going as we are
            g = constant_velocity_tail(z0, times - t)
        return unwrap_heading(g, z0[2])

    def trim(self, goal: np.ndarray) -> np.ndarray:
        """The terminal law's u_ref: the trim input of the own path's current speed (0 once it holds
        its goal), the cruise trim for a follower."""
        if self.cfg.reference is None:
            return self.cfg.u_cruise
        return self.cfg.model.cruise_input(float(np.hypot(*goal[0, 3:5])))

    def lockstep_now(self, m: Measurement) -> float:
        """Lockstep: the measurement is the beacon and simulated time waits, so the offset is exact."""
        self.offset = self.cfg.clock.at(m.t_ref) - m.t_ref
        return m.t_ref

    def answer(self, m: Measurement, deliveries: list[bytes], now: float) -> tuple[bytes, Control]:
        """A measurement answered at ``now``: the deliveries taken, the OCP solved; the packet as sent
        and the control of the measurement's step."""
        for d in deliveries:
            self.receive(d, now)
        control, packet = self.step(now, np.asarray(m.x))
        return packet, Control(**{**control.__dict__, "step": m.step})

    def step(self, t: float, x: np.ndarray) -> tuple[Control, bytes]:
        """One sampling instant at (estimated) reference time t."""
        cfg = self.cfg
        mdl = cfg.model
        z0 = self.output(x, cfg.u_cruise)[0].ravel()
        times = t + mdl.T * np.arange(cfg.Np + 1)
        neigh = np.zeros((len(cfg.neighbours), cfg.Np + 1, mdl.nz))
        active = np.zeros(len(cfg.neighbours))
        for s, j in enumerate(cfg.neighbours):
            known = self.plans.get(j)
            if known is not None and t - known.stamp <= cfg.delta_bar:
                neigh[s], _ = resample(known.traj, times)  # tail recovery [5.22]
                active[s] = 1.0
        pos = list(mdl.position)
        goal = self.goal(t, z0, neigh[active > 0][:, 0, pos])
        if cfg.keep_right:
            own = constant_velocity_tail(z0, times - t) if self.plan is None else self.plan
            cap = np.inf if self.path_clock is None else self.path_clock.left  # an own path's hold (D65)
            goal = self.right_of_way(goal, neigh, active, mdl.T, own, cap)
            self.counts["keep_right"] += self.right_of_way.offset > 0
        sp = StepParams(x0=x, goal=goal, u_ref=self.trim(goal),
                        neighbours=neigh if len(cfg.neighbours) else None, active=active, align=self.align(t),
                        rho_x=np.full(cfg.Np + 1, cfg.constraint_margin))
        step = self.controller.step(sp)
        plan_z = step.solution.outputs
        self.plan = np.vstack([plan_z[1:], plan_z[-1:]])
        sent = self.codec.encode(times, plan_z)  # within xi_N by construction [5.20]
        plan = Plan(stamp=float(t + self.offset), T=mdl.T, np=cfg.Np + 1, n=mdl.nz, codec_id=sent.codec.codec_id,
                    codec_param=sent.codec.param, payload=sent.payload)  # stamped with local time
        relay = None
        if cfg.leader is not None and cfg.id != cfg.leader and self.leader_packet_plan is not None:
            p, hops, offset = self.leader_packet_plan
            relay = Relay(origin=cfg.leader, hops=hops, plan=p, origin_offset=offset)
        pkt = Packet(agent_id=cfg.id, seq=self.seq, plan=plan, relay=relay, offset=self.offset)
        self.seq += 1
        cost = step.solution.cost if step.source is Source.optimal else float("nan")
        return Control(step=0, u=tuple(step.u), source=str(step.source), solve_ms=step.solve_ms, cost=cost,
                       codec_error=sent.error, offset_estimate=self.offset, slack=step.solution.slack,
                       codec=sent.codec.spec), encode_packet(pkt, tagged=self.tagged)
