"""Scenario files (TOML), validated once at load; a bad field is one line naming it.

This schema covers single-system design scenarios (scenarios/oscillator.toml);
fleet scenarios extend it with agents, graph, formation and network.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from agents.design.lipschitz import Measure


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AgentSpec(_Strict):
    model: str
    params: dict = Field(default_factory=dict)
    plant: dict = Field(default_factory=dict)  # parameter overrides of the "true" plant
    T: float = Field(gt=0)
    Np: int = Field(ge=1)
    Nc: int = Field(ge=1)
    Q: list[float]
    R: list[float]
    S: list[float] = Field(default_factory=list)
    x0: list[float]

    @field_validator("Nc")
    @classmethod
    def _nc(cls, v, info):
        if "Np" in info.data and v > info.data["Np"]:
            raise ValueError(f"must not exceed Np = {info.data['Np']}")
        return v


class DesignSpec(_Strict):
    xi_x: float = Field(ge=0)
    xi_w: float = Field(ge=0)
    e_x_rel: float = Field(ge=0)
    e_w_rel: float = Field(ge=0)
    L_fw: float = Field(ge=0)
    L_gw: float = Field(ge=0)
    w_max: list[float]
    lipschitz_measure: Measure = Measure.norm
    S_tilde_factor: float = Field(ge=0)
    terminal_level: float = Field(gt=0)
    M_x_max: list[float]
    M_u_max: list[float]
    boundary_points: int = Field(ge=4, le=720)


class DisturbanceSpec(_Strict):
    decay: float = Field(ge=0, lt=1)
    phi_max: float = Field(ge=0)


class OnlineSpec(_Strict):
    steps: int = Field(ge=1)


class Scenario(_Strict):
    name: str
    seed: int = 0
    agent: AgentSpec
    design: DesignSpec
    disturbance: DisturbanceSpec
    online: OnlineSpec


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the field."""


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        e = exc.errors()[0]
        field = ".".join(str(p) for p in e["loc"])
        value = f" (got {e['input']!r})" if "input" in e and not isinstance(e["input"], dict) else ""
        raise ScenarioError(f"{path}: {field}: {e['msg']}{value}") from None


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
