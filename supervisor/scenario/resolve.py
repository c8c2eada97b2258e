"""Scenarios resolved into what the parts need: per-agent settings (the agent's own, else the
fleet's defaults, in one place), vehicle models, and the offline design's inputs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from supervisor.scenario.design_schema import Scenario
from supervisor.scenario.schema import FleetAgent, FleetScenario, ScenarioError


@dataclass(frozen=True)
class AgentSettings:
    """One fleet agent's settings with the defaults filled in."""
    spec: FleetAgent
    model: str
    T: float
    Np: int
    Nc: int
    params: dict  # the controller's model parameters
    plant: dict  # the true plant's: the controller's with the mismatch of defaults.plant and the agent's plant


def settings(sc: FleetScenario, agent_id: int) -> AgentSettings:
    a = next((a for a in sc.agents if a.id == agent_id), None)
    if a is None:
        raise ScenarioError(f"{sc.name}: agent {agent_id}: no such agent (ids {[b.id for b in sc.agents]})")
    d = sc.defaults
    params = {**d.params, **a.params}
    return AgentSettings(spec=a, model=a.model or d.model, T=a.T or d.T, Np=a.Np or d.Np, Nc=a.Nc or d.Nc,
                         params=params, plant={**params, **d.plant, **a.plant})


def design_inputs(sc: Scenario):
    """The scenario as the offline design's inputs (agents know nothing of scenario files)."""
    from agents.design.pipeline import DesignInputs
    from agents.models import build_model

    a, d = sc.agent, sc.design
    model = build_model(a.model, a.T, a.params)
    plant = build_model(a.model, a.T, {**a.params, **a.plant})
    n, m = model.n, model.m

    def vec(name, v, size):
        arr = np.asarray(v, dtype=float)
        if arr.shape != (size,):
            raise ScenarioError(f"{sc.name}: {name}: expected {size} numbers, got {len(v)}")
        return arr

    return DesignInputs(
        model=model, plant=plant, Np=a.Np, Nc=a.Nc, Q=np.diag(vec("agent.Q", a.Q, n)),
        R=np.diag(vec("agent.R", a.R, m)), S=np.diag(vec("agent.S", a.S or [0.0] * n, n)),
        x0=vec("agent.x0", a.x0, n), xi_x=d.xi_x, xi_w=d.xi_w, e_x_rel=d.e_x_rel, e_w_rel=d.e_w_rel,
        L_fw=d.L_fw, L_gw=d.L_gw, w_max=vec("design.w_max", d.w_max, n), lipschitz_measure=d.lipschitz_measure,
        S_tilde_factor=d.S_tilde_factor, terminal_level=d.terminal_level,
        M_x_max=vec("design.M_x_max", d.M_x_max, n), M_u_max=vec("design.M_u_max", d.M_u_max, m),
        boundary_points=d.boundary_points, disturbance_decay=sc.disturbance.decay,
        phi_max=sc.disturbance.phi_max, steps=sc.online.steps, seed=sc.seed,
    )


def fleet_design_inputs(sc: FleetScenario, agent_id: int):
    """One agent of a fleet scenario as Algorithm 8's inputs."""
    from agents.design.fleet import FleetAgentInputs

    models = {a.id: fleet_model(sc, a.id) for a in sc.agents}
    if agent_id not in models:
        raise ScenarioError(f"{sc.name}: --agent {agent_id}: no such agent (ids {sorted(models)})")
    own = settings(sc, agent_id)
    u = sc.uncertainty
    return FleetAgentInputs(
        id=agent_id, model=models[agent_id], Np=own.Np, Nc=own.Nc,
        neighbours={j: models[j] for j in sc.receives_from()[agent_id]},
        constrained_states=models[agent_id].constrained,
        xi_x=u.xi_x, e_x=u.e_x, e_w=u.e_w, xi_N=u.xi_N, delta_bar=sc.delta_bar,
    )


def fleet_model(sc: FleetScenario, agent_id: int):
    """The controller's model of an agent (its own T and parameters)."""
    from agents.models import build_model

    s = settings(sc, agent_id)
    return build_model(s.model, s.T, s.params)
