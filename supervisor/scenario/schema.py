"""Scenario files (TOML), validated once at load; a bad field is one line naming it.

This schema covers single-system design scenarios (scenarios/oscillator.toml);
fleet scenarios extend it with agents, graph, formation and network.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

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
    """A single-system scenario (see load_any for either kind)."""
    sc = load_any(path)
    if not isinstance(sc, Scenario):
        raise ScenarioError(f"{path}: a fleet scenario where a single-system one is needed")
    return sc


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


# ---- fleet scenarios (Examples 5.6.1, 5.6.2) --------------------------------------------


class FleetDefaults(_Strict):
    model: str = "auv"
    params: dict = Field(default_factory=dict)
    plant: dict = Field(default_factory=dict)  # the TRUE plant's parameter overrides (model mismatch)
    measurement_noise: list[float] = Field(default_factory=list)  # std per state, Gaussian
    T: float = Field(0.1, gt=0)
    Np: int = Field(20, ge=2)
    Nc: int = Field(8, ge=1)
    Q: list[float]
    R: list[float]
    S_factor: float = Field(0.25, ge=0)
    leader_S_scale: float = Field(1.0, ge=0)
    # The terminal law's LQR weighs inputs by this times R: a gentler gain that rarely saturates (D17)
    terminal_R_scale: float = Field(300.0, gt=0)
    small_gain_k: float = Field(5000.0, ge=0)  # k_i of [5.91]; the thesis plots k' = 5000 (Fig. 5.16)
    filter_constant: float = Field(0.95, gt=0, lt=1)


class ClockSpec(_Strict):
    """The agent's own clock: local = (1 + drift) reference + offset."""

    offset: float = 0.0
    drift: float = Field(0.0, gt=-0.1, lt=0.1)


class FleetAgent(_Strict):
    id: int = Field(ge=0)
    clock: ClockSpec = Field(default_factory=ClockSpec)
    role: str = Field("follower", pattern="^(leader|follower)$")
    slot: list[float] = Field(min_length=2, max_length=2)
    x0: list[float]
    model: str | None = None
    params: dict = Field(default_factory=dict)
    plant: dict = Field(default_factory=dict)
    T: float | None = Field(None, gt=0)
    Np: int | None = Field(None, ge=2)
    Nc: int | None = Field(None, ge=1)


class Reference(_Strict):
    waypoints: list[list[float]] = Field(min_length=2)
    speed: float = Field(gt=0)
    turn_radius: float = Field(0.0, ge=0)  # corners rounded by arcs of this radius; 0: sharp (decisions D17)


class Graph(_Strict):
    undirected: list[list[int]] = Field(default_factory=list)
    directed: list[list[int]] = Field(default_factory=list)  # [from, to]


class Delay(_Strict):
    dist: str = Field("uniform", pattern="^(uniform|normal|pareto|constant)$")
    low: float = Field(0.0, ge=0)
    high: float = Field(0.0, ge=0)


class BurstSpec(_Strict):
    """Gilbert-Elliott burst loss: transition probabilities per packet, loss in each state."""

    p_gb: float = Field(ge=0, le=1)
    p_bg: float = Field(ge=0, le=1)
    loss_good: float = Field(0.0, ge=0, le=1)
    loss_bad: float = Field(1.0, ge=0, le=1)


class LinkSpec(_Strict):
    """Settings of one directed link, overriding the network's defaults."""

    src: int = Field(alias="from")
    dst: int = Field(alias="to")
    delay: Delay | None = None
    loss: float | None = Field(None, ge=0, le=1)
    burst: BurstSpec | None = None
    down: list[list[float]] = Field(default_factory=list)  # [[start, end], ...] s


class Partition(_Strict):
    """From start to end, packets cross only within a group."""

    start: float = Field(ge=0)
    end: float = Field(gt=0)
    groups: list[list[int]] = Field(min_length=2)


class Network(_Strict):
    v_max: float = Field(gt=0)  # Delta_bar = r_min / v_max [5.23] unless threshold is given
    threshold: float | None = Field(None, gt=0)
    delay: Delay = Field(default_factory=Delay)
    loss: float = Field(0.0, ge=0, le=1)  # independent random loss per packet
    burst: BurstSpec | None = None  # on every link unless a link says otherwise
    links: list[LinkSpec] = Field(default_factory=list)
    partitions: list[Partition] = Field(default_factory=list)


class Uncertainty(_Strict):
    xi_N: float = Field(0.0, ge=0)
    xi_x: float = Field(0.0, ge=0)
    e_x: float = Field(0.0, ge=0)
    e_w: float = Field(0.0, ge=0)
    # Online tightening radius of every constrained state at every step (decisions D15).
    constraint_margin: float = Field(0.0, ge=0)


class Fault(_Strict):
    """A scheduled failure at simulated time t (the run's network faults are network.partitions and
    network.links[].down). kill_agent: SIGKILL the agent's process (optionally restarted at
    restart_at: it rejoins the fleet); stall_supervisor: the supervisor stops answering for
    ``seconds`` of wall time; kill_supervisor: SIGKILL the supervisor (agents time out)."""

    t: float = Field(ge=0)
    action: str = Field(pattern="^(kill_agent|stall_supervisor|kill_supervisor)$")
    id: int | None = None
    restart_at: float | None = None
    seconds: float = Field(5.0, gt=0)


class FleetScenario(_Strict):
    name: str
    seed: int = 0
    duration: float = Field(gt=0)
    r_min: float = Field(gt=0)
    # The report's pass mark for the formation error (RMS after settling, m; decisions D-V2).
    formation_target: float = Field(1.0, gt=0)
    codec: str = "nn:8"
    reference: Reference
    defaults: FleetDefaults
    agents: list[FleetAgent] = Field(min_length=1)
    graph: Graph = Field(default_factory=Graph)
    network: Network
    uncertainty: Uncertainty = Field(default_factory=Uncertainty)
    faults: list[Fault] = Field(default_factory=list)
    # Wall seconds without a measurement before an agent falls back to a safe stop and says so.
    supervisor_timeout: float = Field(10.0, gt=0)

    @field_validator("agents")
    @classmethod
    def _agents(cls, v):
        ids = [a.id for a in v]
        if len(set(ids)) != len(ids):
            raise ValueError(f"agent ids must be unique, got {ids}")
        if sum(a.role == "leader" for a in v) != 1:
            raise ValueError("exactly one agent must have role = 'leader'")
        return v

    @model_validator(mode="after")
    def _faults(self):
        ids = {a.id for a in self.agents}
        for k, f in enumerate(self.faults):
            where = f"faults.{k}"
            if f.action == "kill_agent":
                if f.id not in ids:
                    raise ValueError(f"{where}.id: kill_agent needs an agent id (ids {sorted(ids)}), got {f.id}")
                if f.restart_at is not None and not f.restart_at > f.t:
                    raise ValueError(f"{where}.restart_at: must come after t = {f.t}, got {f.restart_at}")
            elif f.id is not None or f.restart_at is not None:
                raise ValueError(f"{where}: {f.action} takes no id or restart_at")
        spans = sorted((f.t, f.restart_at if f.restart_at is not None else math.inf, f.id)
                       for f in self.faults if f.action == "kill_agent")
        for (t0, t1, i), (u0, _, j) in itertools.combinations(spans, 2):
            if i == j and u0 < t1:
                raise ValueError(f"faults: agent {i} is killed at {u0} while still down since {t0}")
        return self

    @property
    def leader(self) -> int:
        """The id of the one agent with role = "leader" (validated at load)."""
        return next(a.id for a in self.agents if a.role == "leader")

    @property
    def delta_bar(self) -> float:
        """The delay threshold Delta_bar: given, or R_min / v_max [5.23]."""
        return self.network.threshold or self.r_min / self.network.v_max

    def cooperation_weight(self, agent_id: int) -> np.ndarray:
        """S^ij of agent i for every neighbour j: S_factor Q, scaled by leader_S_scale for the leader
        (S^1j = 0.2 S^ij in Example 5.6.2)."""
        d = self.defaults
        scale = d.leader_S_scale if agent_id == self.leader else 1.0
        return scale * d.S_factor * np.diag(d.Q)

    def receives_from(self) -> dict[int, list[int]]:
        """G^i: the agents i receives from, by id (no self loops)."""
        ids = {a.id for a in self.agents}
        out: dict[int, set[int]] = {i: set() for i in ids}
        edges = [(a, b) for a, b in self.graph.directed]
        edges += [(a, b) for a, b in self.graph.undirected] + [(b, a) for a, b in self.graph.undirected]
        for src, dst in edges:
            if src not in ids or dst not in ids:
                raise ScenarioError(
                    f"{self.name}: graph: edge [{src}, {dst}] names an unknown agent (ids {sorted(ids)})")
            if src == dst:
                raise ScenarioError(f"{self.name}: graph: self loop at agent {src}")
            out[dst].add(src)
        return {i: sorted(s) for i, s in out.items()}

    def adjacency(self) -> tuple[list[int], np.ndarray]:
        """Connectivity matrix Gamma (row i receives from column j), agents in file order."""
        ids = [a.id for a in self.agents]
        A = np.zeros((len(ids), len(ids)))
        for i, js in self.receives_from().items():
            for j in js:
                A[ids.index(i), ids.index(j)] = 1.0
        return ids, A


def read_document(path: str | Path) -> dict:
    """A scenario file's document, unvalidated: TOML, or the same structure as JSON (what
    `dnmpc sweep` writes for each grid cell)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    try:
        return json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'} ({exc})") from None


def load_any(path: str | Path) -> Scenario | FleetScenario:
    """Load a single-system or a fleet scenario (a fleet file has [[agents]])."""
    return validate(read_document(path), str(path))


def load_fleet(path: str | Path) -> FleetScenario:
    """A fleet scenario (see load_any for either kind)."""
    sc = load_any(path)
    if not isinstance(sc, FleetScenario):
        raise ScenarioError(f"{path}: a single-system scenario where a fleet one is needed (`dnmpc design` runs it)")
    return sc


def validate(data: dict, where: str) -> Scenario | FleetScenario:
    """A scenario document (a fleet one has [[agents]]) validated; the first fault is one line
    naming its field, prefixed by ``where``."""
    model = FleetScenario if "agents" in data else Scenario
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        e = exc.errors()[0]
        field = ".".join(str(p) for p in e["loc"])
        if not field:  # a whole-scenario check (the fault schedule): its message names the field
            raise ScenarioError(f"{where}: {e['msg'].removeprefix('Value error, ')}") from None
        value = f" (got {e['input']!r})" if "input" in e and not isinstance(e["input"], dict) else ""
        raise ScenarioError(f"{where}: {field}: {e['msg']}{value}") from None


def fleet_design_inputs(sc: FleetScenario, agent_id: int):
    """One agent of a fleet scenario as Algorithm 8's inputs."""
    from agents.design.fleet import FleetAgentInputs

    models = {a.id: fleet_model(sc, a) for a in sc.agents}
    if agent_id not in models:
        raise ScenarioError(f"{sc.name}: --agent {agent_id}: no such agent (ids {sorted(models)})")
    spec = next(a for a in sc.agents if a.id == agent_id)
    u = sc.uncertainty
    return FleetAgentInputs(
        id=agent_id, model=models[agent_id], Np=spec.Np or sc.defaults.Np, Nc=spec.Nc or sc.defaults.Nc,
        neighbours={j: models[j] for j in sc.receives_from()[agent_id]},
        constrained_states=FLEET_CONSTRAINED_STATES.get(models[agent_id].name, ()),
        xi_x=u.xi_x, e_x=u.e_x, e_w=u.e_w, xi_N=u.xi_N, delta_bar=sc.delta_bar,
    )


def fleet_model(sc: FleetScenario, a: FleetAgent):
    from agents.models import build_model

    return build_model(a.model or sc.defaults.model, a.T or sc.defaults.T, {**sc.defaults.params, **a.params})


# States with box constraints that can become active in a fleet OCP: the AUV's
# turn rate (positions, heading and speeds are bounded only nominally).
FLEET_CONSTRAINED_STATES = {"auv": (5,), "unicycle": ()}
