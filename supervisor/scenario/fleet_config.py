"""Fleet scenario -> the configurations of the agent processes and of the supervisor."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.agent import AgentConfig
from agents.design.cruise_law import cruise_gain
from agents.models import build_model
from agents.ocp import CollisionSpec
from agents.reference import WaypointPath
from bus.clock import LocalClock
from supervisor.runtime.config import PlantSpec, SupervisorConfig
from supervisor.runtime.network.link_model import Burst, LinkModel
from supervisor.runtime.network.real_links import Cut, RealLinks
from supervisor.scenario.gate import PLANT_STEP_S
from supervisor.scenario.resolve import fleet_model, settings
from supervisor.scenario.schema import FleetScenario, ScenarioError

# A follower farther than this many R_min from its slot heads straight for it (decisions D64): at
# one R_min followers circled their slots, handed over at the speed of their catch-up
APPROACH = 3.0


def own_path(sc: FleetScenario, a) -> WaypointPath | None:
    """The agent's own goal as a path from its start: the leader's reference, its goal or waypoints;
    None for a follower that keeps its slot."""
    turn = sc.reference.turn_radius if sc.reference is not None else 0.0
    if a.own_path is None:
        if a.role != "leader":
            return None
        ref = sc.reference
        return WaypointPath(ref.waypoints, ref.speed, turn_radius=ref.turn_radius)
    start = [float(a.x0[0]), float(a.x0[1])]
    points = [start] + [p for p in a.own_path if p != start]
    if len(points) < 2:
        raise ScenarioError(f"{sc.name}: agents[{a.id}]: its goal is where it starts")
    # the vehicle coasts to rest under its drag: its own goal slows down the same way (D31)
    rate = fleet_model(sc, a.id).coast_rate
    try:
        return WaypointPath(points, sc.agent_speed(a), turn_radius=turn, arrival_rate=rate)
    except ValueError as exc:
        raise ScenarioError(f"{sc.name}: agents[{a.id}]: {exc}") from None


def speed_limit(sc: FleetScenario, model) -> float | None:
    """The speed at which a turn at the model's turn-rate bound fits in R_min (decisions D80); None
    for a model without one (the unicycle's speed is an input, bounded)."""
    return None if model.turn_rate_max is None else sc.r_min * model.turn_rate_max


def agent_config(sc: FleetScenario, agent_id: int, endpoint: str, run: str, lease_ms: int | None = None) -> AgentConfig:
    own = settings(sc, agent_id)
    a, d = own.spec, sc.defaults
    model = fleet_model(sc, agent_id)
    Q = np.diag(d.Q)
    neighbours = tuple(sc.receives_from()[agent_id])
    in_formation = {b.id: b.role == "leader" or sc.keeps_slot(b) for b in sc.agents}
    # Cooperation [5.95] only between members of the formation: agents on their own goals keep no
    # offsets from each other, their neighbours matter for collision avoidance only.
    S = [sc.cooperation_weight(agent_id) if in_formation[agent_id] and in_formation[j] else np.zeros((model.nz,) * 2)
         for j in neighbours]
    u_cruise = model.cruise_input(sc.cruise_speed)
    R = np.diag(d.R)
    # where the state is the fleet output z, the gain's coordinates (decisions D17)
    K = cruise_gain(model, sc.cruise_speed, Q, d.terminal_R_scale * R)[0] if model.state_is_output else None
    return AgentConfig(
        id=agent_id, run=run, endpoint=endpoint, model=model, Np=own.Np, Nc=own.Nc, Q=Q,
        R=R, S=tuple(S), K=K, neighbours=neighbours, leader=sc.leader,
        slots=tuple((t, {i: tuple(v) for i, v in slots.items()}) for t, slots in sc.slot_schedule()),
        reference=own_path(sc, a), u_cruise=u_cruise,
        collision=CollisionSpec(r_min=sc.r_min, filter_constant=d.filter_constant,
                                speed_limit=speed_limit(sc, model)), codec=sc.codec,
        xi_N=sc.uncertainty.xi_N,
        delta_bar=sc.delta_bar, constraint_margin=sc.uncertainty.constraint_margin,
        constrained_states=model.constrained, silence_s=sc.supervisor_timeout,
        clock=LocalClock(a.clock.offset, a.clock.drift), lease_ms=lease_ms,
        # the formation's leader has the right of way: its goal is the formation's reference (D64)
        keep_right=0.0 if agent_id == sc.leader else d.keep_right * sc.r_min,
        # only an agent's own goal waits for it: a leader on the scenario's reference keeps reference
        # time, as the formation examples were designed
        leash=d.leash * sc.r_min if a.own_path is not None else None,
        approach=APPROACH * sc.r_min if sc.keeps_slot(a) else None, cruise_speed=sc.cruise_speed,
    )


def real_links(sc: FleetScenario, netns_tag: str | None) -> RealLinks | None:
    """The scenario's real links in the cluster ``netns_tag``; an error if it has some and no cluster."""
    if sc.real_links and netns_tag is None:
        i = next(iter(sc.real_links))
        raise ScenarioError(f"{sc.name}: network.links: agent = {i}: a real link (cut, bandwidth_kbit) needs "
                            "`dnmpc cluster up` (network namespaces)")
    if netns_tag is None:
        return None
    return RealLinks(tag=netns_tag, cuts=tuple(sorted(Cut(i, *iv) for i, ln in sc.real_links.items() for iv in ln.cut)),
                     bandwidth_kbit={i: ln.bandwidth_kbit for i, ln in sc.real_links.items()
                                     if ln.bandwidth_kbit is not None})


def supervisor_config(sc: FleetScenario, endpoint: str, run: str, out: Path, seed: int,
                      duration: float | None, clock: str = "lockstep", rtf: float = 1.0,
                      through_router: bool = False, netns_tag: str | None = None,
                      lease_ms: int | None = None) -> SupervisorConfig:
    """The supervisor's configuration; ``netns_tag``: the namespaces of a cluster run (`dnmpc cluster up`),
    which the scenario's real links (cut, bandwidth_kbit) need."""
    plants = []
    for a in sc.agents:
        model, own = fleet_model(sc, a.id), settings(sc, a.id)  # checked at load (supervisor/scenario/gate.py)
        plant = build_model(own.model, PLANT_STEP_S, own.plant)  # the true parameters: mismatch
        x0 = np.asarray(a.x0, dtype=float)
        noise = np.zeros(model.n) if not sc.defaults.measurement_noise else np.asarray(
            sc.defaults.measurement_noise, dtype=float)
        plants.append(PlantSpec(id=a.id, T=model.T, plant=plant, x0=x0, noise=noise,
                                x_lower=model.x_lower, x_upper=model.x_upper, u_lower=model.u_lower,
                                u_upper=model.u_upper, constrained=model.constrained,
                                clock=LocalClock(a.clock.offset, a.clock.drift)))
    receivers: dict[int, list[int]] = {a.id: [] for a in sc.agents}
    for dst, srcs in sc.receives_from().items():
        for src in srcs:
            receivers[src].append(dst)
    net = sc.network
    overrides = {(ln.src, ln.dst): ln for ln in net.links if ln.agent is None}
    links = {}
    for src, dsts in receivers.items():
        for dst in dsts:
            o = overrides.get((src, dst))
            dl = o.delay if o is not None and o.delay is not None else net.delay
            loss = o.loss if o is not None and o.loss is not None else net.loss
            b = o.burst if o is not None and o.burst is not None else net.burst
            down = [tuple(iv) for iv in (o.down if o is not None else [])]
            for part in net.partitions:  # src and dst in different groups: the link is down meanwhile
                group = {i: g for g, members in enumerate(part.groups) for i in members}
                if group.get(src) != group.get(dst):
                    down.append((part.start, part.end))
            links[(src, dst)] = LinkModel(
                dist=dl.dist, low=dl.low, high=dl.high, threshold=sc.delta_bar, loss=loss,
                burst=None if b is None else Burst(b.p_gb, b.p_bg, b.loss_good, b.loss_bad), down=tuple(down))
    return SupervisorConfig(run=run, endpoint=endpoint, out=out, h=PLANT_STEP_S,
                            duration=duration if duration is not None else sc.duration, plants=tuple(plants),
                            receivers=receivers, links=links, leader=sc.leader, r_min=sc.r_min, seed=seed,
                            record_every=round(0.1 / PLANT_STEP_S), clock=clock, rtf=rtf,
                            through_router=through_router, faults=tuple(sc.faults),
                            real_links=real_links(sc, netns_tag), lease_ms=lease_ms, scenario=sc)
