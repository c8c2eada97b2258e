"""Fleet scenario -> the configurations of the agent processes and of the supervisor."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.agent import AgentConfig
from agents.design.cruise_law import cruise_gain
from agents.models import build_model
from agents.models.registry import cruise_input
from agents.ocp import CollisionSpec
from agents.reference import WaypointPath
from bus.clock import LocalClock
from supervisor.runtime.config import PlantSpec, SupervisorConfig
from supervisor.runtime.network.link_model import Burst, LinkModel
from supervisor.scenario.schema import FLEET_CONSTRAINED_STATES, FleetScenario, ScenarioError, fleet_model

# Fine integration step of the true plants; every agent's T must be a multiple of it.
PLANT_STEP_S = 0.01


def _spec(sc: FleetScenario, agent_id: int):
    for a in sc.agents:
        if a.id == agent_id:
            return a
    raise ScenarioError(f"{sc.name}: --id {agent_id}: no such agent (ids {[a.id for a in sc.agents]})")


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
    model = fleet_model(sc, a)
    # the AUV coasts to rest under its drag mu1 / m: its own goal slows down the same way
    rate = model.params["mu1"] / model.params["m"] if model.name == "auv" else None
    try:
        return WaypointPath(points, sc.agent_speed(a), turn_radius=turn, arrival_rate=rate)
    except ValueError as exc:
        raise ScenarioError(f"{sc.name}: agents[{a.id}]: {exc}") from None


def agent_config(sc: FleetScenario, agent_id: int, endpoint: str, run: str) -> AgentConfig:
    a = _spec(sc, agent_id)
    d = sc.defaults
    model = fleet_model(sc, a)
    Q = np.diag(d.Q)
    neighbours = tuple(sc.receives_from()[agent_id])
    in_formation = {b.id: b.role == "leader" or sc.keeps_slot(b) for b in sc.agents}
    # Cooperation [5.95] only between members of the formation: agents on their own goals keep no
    # offsets from each other, their neighbours matter for collision avoidance only.
    S = [sc.cooperation_weight(agent_id) if in_formation[agent_id] and in_formation[j] else np.zeros((model.nz,) * 2)
         for j in neighbours]
    u_cruise = cruise_input(model, sc.cruise_speed)
    R = np.diag(d.R)
    # AUV only: its state is the fleet output z, the gain's coordinates (decisions D17)
    K = cruise_gain(model, sc.cruise_speed, Q, d.terminal_R_scale * R)[0] if model.name == "auv" else None
    return AgentConfig(
        id=agent_id, run=run, endpoint=endpoint, model=model, Np=a.Np or d.Np, Nc=a.Nc or d.Nc, Q=Q,
        R=R, S=tuple(S), K=K, neighbours=neighbours, leader=sc.leader,
        slots=tuple((t, {i: tuple(v) for i, v in slots.items()}) for t, slots in sc.slot_schedule()),
        reference=own_path(sc, a), u_cruise=u_cruise,
        collision=CollisionSpec(r_min=sc.r_min, filter_constant=d.filter_constant), codec=sc.codec,
        xi_N=sc.uncertainty.xi_N,
        delta_bar=sc.delta_bar, constraint_margin=sc.uncertainty.constraint_margin,
        constrained_states=FLEET_CONSTRAINED_STATES.get(model.name, ()), silence_s=sc.supervisor_timeout,
        clock=LocalClock(a.clock.offset, a.clock.drift), keep_right=d.keep_right * sc.r_min,
        # only an agent's own goal waits for it: a leader on the scenario's reference keeps reference
        # time, as the formation examples were designed
        leash=d.leash * sc.r_min if a.own_path is not None else None,
    )


def supervisor_config(sc: FleetScenario, endpoint: str, run: str, out: Path, seed: int,
                      duration: float | None, clock: str = "lockstep", rtf: float = 1.0,
                      through_router: bool = False) -> SupervisorConfig:
    plants = []
    for a in sc.agents:
        model = fleet_model(sc, a)
        ratio = model.T / PLANT_STEP_S
        if abs(ratio - round(ratio)) > 1e-9:
            raise ScenarioError(f"{sc.name}: agents[{a.id}].T: {model.T} is not a multiple of {PLANT_STEP_S} s")
        plant = build_model(a.model or sc.defaults.model, PLANT_STEP_S,
                            {**sc.defaults.params, **a.params, **sc.defaults.plant, **a.plant})  # mismatch
        x0 = np.asarray(a.x0, dtype=float)
        if x0.shape != (model.n,):
            raise ScenarioError(f"{sc.name}: agents[{a.id}].x0: expected {model.n} numbers, got {x0.size}")
        noise = np.zeros(model.n) if not sc.defaults.measurement_noise else np.asarray(
            sc.defaults.measurement_noise, dtype=float)
        if noise.shape != (model.n,):
            raise ScenarioError(f"{sc.name}: defaults.measurement_noise: expected {model.n} numbers for agent {a.id}")
        plants.append(PlantSpec(id=a.id, T=model.T, plant=plant, x0=x0, noise=noise,
                                x_lower=model.x_lower, x_upper=model.x_upper, u_lower=model.u_lower,
                                u_upper=model.u_upper, constrained=FLEET_CONSTRAINED_STATES.get(model.name, ()),
                                clock=LocalClock(a.clock.offset, a.clock.drift)))
    receivers: dict[int, list[int]] = {a.id: [] for a in sc.agents}
    for dst, srcs in sc.receives_from().items():
        for src in srcs:
            receivers[src].append(dst)
    net = sc.network
    overrides = {(ln.src, ln.dst): ln for ln in net.links}
    links = {}
    for src, dsts in receivers.items():
        for dst in dsts:
            o = overrides.pop((src, dst), None)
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
    if overrides:
        src, dst = next(iter(overrides))
        raise ScenarioError(f"{sc.name}: network.links: {src} -> {dst} is not an edge of the graph")
    return SupervisorConfig(run=run, endpoint=endpoint, out=out, h=PLANT_STEP_S,
                            duration=duration if duration is not None else sc.duration, plants=tuple(plants),
                            receivers=receivers, links=links, leader=sc.leader, r_min=sc.r_min, seed=seed,
                            record_every=round(0.1 / PLANT_STEP_S), clock=clock, rtf=rtf,
                            through_router=through_router, faults=tuple(sc.faults), scenario=sc)
