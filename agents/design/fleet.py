"""Algorithm 8 for one agent of a fleet: tightening with delays and compression (Lemma 5.3.1).

Each neighbour j's plan reaches agent i up to Delta_bar late (packets later
than that are lost [5.23]), so its last Delta_ij = ceil(Delta_bar / T^i)
samples are re-predicted with the information model g~ [5.22]; before that
the error is j's own prediction error plus the compression error xi_N
[5.32], after it the tail grows with L_gw [5.33]. g~ is the constant-velocity
predictor of agents/neighbours.py, whose Jacobian over one step is
[[I, T I], [0, I]] in (position and heading, rates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.design.controllable_set import feasibility_lhs_multi
from agents.design.lipschitz import lipschitz_constants
from agents.design.tightening import NeighbourBound, rho_multi, tighten_box
from agents.models.base import VehicleModel


def information_lipschitz(T: float) -> float:
    """L_gw of the constant-velocity predictor over one sampling time: |[[1, T], [0, 1]]|_2."""
    return float(np.linalg.norm(np.array([[1.0, T], [0.0, 1.0]]), 2))


@dataclass(frozen=True)
class FleetAgentInputs:
    id: int
    model: VehicleModel
    Np: int
    Nc: int
    neighbours: dict[int, VehicleModel]  # G^i: id -> that neighbour's nominal model
    constrained_states: tuple[int, ...]
    xi_x: float
    e_x: float
    e_w: float
    xi_N: float
    delta_bar: float  # seconds


def design_agent(inp: FleetAgentInputs) -> dict:
    m = inp.model
    lip = lipschitz_constants(m, m.x_lower, m.x_upper, m.u_lower, m.u_upper)
    L_gw = information_lipschitz(m.T)
    delay_steps = min(inp.Np, math.ceil(inp.delta_bar / m.T - 1e-9))
    bounds = []
    for mj in inp.neighbours.values():
        Lj = lip.L_fx if mj is m else lipschitz_constants(mj, mj.x_lower, mj.x_upper, mj.u_lower, mj.u_upper).L_fx
        bounds.append(NeighbourBound(L_fx=Lj, xi_x=inp.xi_x, e_x=inp.e_x, delay_steps=delay_steps))
    rx, rw, per = rho_multi(inp.Np, lip.L_fx, inp.xi_x, inp.e_x, bounds, L_gw, inp.e_w, inp.xi_N)
    rows = list(inp.constrained_states)
    lo, hi = tighten_box(m.x_lower[rows], m.x_upper[rows], rx)
    return {
        "id": inp.id,
        "neighbours": list(inp.neighbours),
        "lipschitz": {"L_fx": lip.L_fx, "L_fu": lip.L_fu, "L_gw": L_gw, "points": lip.points},
        "bounds": {"xi_x": inp.xi_x, "e_x": inp.e_x, "e_w": inp.e_w, "xi_N": inp.xi_N},
        "delay": {"delta_bar_s": inp.delta_bar, "delta_steps": delay_steps, "tail_from_step": inp.Np - delay_steps},
        "rho_x": rx.tolist(), "rho_w": rw.tolist(),
        "rho_w_per_neighbour": {str(j): r.tolist() for j, r in zip(inp.neighbours, per, strict=True)},
        "tightened": {"states": [m.state_names[r] for r in rows], "lower": lo.tolist(), "upper": hi.tolist()},
        "feasibility_lhs": feasibility_lhs_multi(inp.Nc, lip.L_fx, inp.xi_x, inp.e_x),  # [5.48]
    }
