"""Single-system design scenarios (scenarios/oscillator.toml): one agent, its offline design
(Algorithms 2-6) and the Algorithm 1 online run."""

from __future__ import annotations

from pydantic import Field, field_validator

from agents.design.lipschitz import Measure
from supervisor.scenario.section import Section


class AgentSpec(Section):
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


class DesignSpec(Section):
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


class DisturbanceSpec(Section):
    decay: float = Field(ge=0, lt=1)
    phi_max: float = Field(ge=0)


class OnlineSpec(Section):
    steps: int = Field(ge=1)


class Scenario(Section):
    name: str
    seed: int = 0
    agent: AgentSpec
    design: DesignSpec
    disturbance: DisturbanceSpec
    online: OnlineSpec
