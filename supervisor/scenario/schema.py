"""Fleet scenario files (TOML), validated once at load; a bad field is one line naming it.

Examples 5.6.1 and 5.6.2: agents, graph, formation, network (its section in
supervisor/scenario/network_schema.py), faults. Single-system design
scenarios are supervisor/scenario/design_schema.py.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from pydantic import Field, field_validator, model_validator

from supervisor.scenario.network_schema import LinkSpec, Network
from supervisor.scenario.section import Section


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the field."""



class FleetDefaults(Section):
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
    # Symmetric conflicts (decisions D31): the goal moves this many R_min to the right while a
    # neighbour's plan comes within 2 R_min (0: the plain potential) ...
    keep_right: float = Field(1.0, ge=0)
    # ... and an own path waits while its vehicle is more than this many R_min behind it.
    leash: float = Field(1.0, gt=0)


class ClockSpec(Section):
    """The agent's own clock: local = (1 + drift) reference + offset."""

    offset: float = 0.0
    drift: float = Field(0.0, gt=-0.1, lt=0.1)


class FleetAgent(Section):
    id: int = Field(ge=0)
    clock: ClockSpec = Field(default_factory=ClockSpec)
    role: str = Field("follower", pattern="^(leader|follower)$")
    slot: list[float] | None = Field(None, min_length=2, max_length=2)  # needed unless it has its own goal
    x0: list[float]
    model: str | None = None
    params: dict = Field(default_factory=dict)
    plant: dict = Field(default_factory=dict)
    T: float | None = Field(None, gt=0)
    Np: int | None = Field(None, ge=2)
    Nc: int | None = Field(None, ge=1)
    # An own goal instead of a slot behind the leader: fly from x0 to ``goal`` and hold, or along
    # ``waypoints`` (from x0), at ``speed`` (default: the reference's).
    goal: list[float] | None = Field(None, min_length=2, max_length=2)
    waypoints: list[list[float]] | None = Field(None, min_length=1)
    speed: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _own_path(self):
        if self.goal is not None and self.waypoints is not None:
            raise ValueError("give goal or waypoints, not both")
        if self.waypoints is not None and any(len(w) != 2 for w in self.waypoints):
            raise ValueError("waypoints: every way-point is [x, y]")
        if self.slot is None and self.own_path is None:
            raise ValueError("slot: needed by an agent without its own goal or waypoints")
        return self

    @property
    def own_path(self) -> list[list[float]] | None:
        """The way-points of the agent's own goal after its start, or None (it keeps a slot)."""
        return [self.goal] if self.goal is not None else self.waypoints


class Reconfigure(Section):
    """From t on, the formation's slots (relative to the leader) of the agents named, by id."""

    t: float = Field(gt=0)
    slots: dict[int, list[float]] = Field(min_length=1)

    @field_validator("slots")
    @classmethod
    def _slots(cls, v):
        for i, xy in v.items():
            if len(xy) != 2:
                raise ValueError(f"slot of agent {i}: expected [x, y], got {xy}")
        return v


class Reference(Section):
    waypoints: list[list[float]] = Field(min_length=2)
    speed: float = Field(gt=0)
    turn_radius: float = Field(0.0, ge=0)  # corners rounded by arcs of this radius; 0: sharp (decisions D17)


class Graph(Section):
    undirected: list[list[int]] = Field(default_factory=list)
    directed: list[list[int]] = Field(default_factory=list)  # [from, to]


class Uncertainty(Section):
    xi_N: float = Field(0.0, ge=0)
    xi_x: float = Field(0.0, ge=0)
    e_x: float = Field(0.0, ge=0)
    e_w: float = Field(0.0, ge=0)
    # Online tightening radius of every constrained state at every step (decisions D15).
    constraint_margin: float = Field(0.0, ge=0)


class Fault(Section):
    """A scheduled failure at simulated time t (the run's network faults are network.partitions and
    network.links[].down). kill_agent: SIGKILL the agent's process (optionally restarted at
    restart_at: it rejoins the fleet); stall_supervisor: the supervisor stops answering for
    ``seconds`` of wall time; kill_supervisor: SIGKILL the supervisor (agents time out)."""

    t: float = Field(ge=0)
    action: str = Field(pattern="^(kill_agent|stall_supervisor|kill_supervisor)$")
    id: int | None = None
    restart_at: float | None = None
    seconds: float = Field(5.0, gt=0)


class FleetScenario(Section):
    name: str
    seed: int = 0
    duration: float = Field(gt=0)
    r_min: float = Field(gt=0)
    # The report's pass mark for the formation error (RMS after settling, m; decisions D36).
    formation_target: float = Field(1.0, gt=0)
    codec: str = "nn:8"
    reference: Reference | None = None  # the leader's path; needed when a leader has no own goal
    defaults: FleetDefaults
    agents: list[FleetAgent] = Field(min_length=1)
    reconfigure: list[Reconfigure] = Field(default_factory=list)  # formation changes, by time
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
        if sum(a.role == "leader" for a in v) > 1:
            raise ValueError("at most one agent may have role = 'leader'")
        if not any(a.role == "leader" for a in v):
            keeps = [a.id for a in v if a.own_path is None]
            if keeps:
                raise ValueError(f"without a leader every agent needs its own goal or waypoints "
                                 f"(agents {keeps} have none)")
        return v

    @model_validator(mode="after")
    def _paths(self):
        for k, a in enumerate(self.agents):
            needs_reference = a.role == "leader" and a.own_path is None
            if needs_reference and self.reference is None:
                raise ValueError(f"reference: the leader (agent {a.id}) has no goal, so the scenario needs one")
            if a.own_path is not None and a.speed is None and self.reference is None:
                raise ValueError(f"agents.{k}.speed: agent {a.id} has a goal and there is no reference speed")
        ids = {a.id for a in self.agents}
        for k, r in enumerate(self.reconfigure):
            if self.leader is None:
                raise ValueError(f"reconfigure.{k}: a formation change needs a leader")
            unknown = sorted(set(r.slots) - ids)
            if unknown:
                raise ValueError(f"reconfigure.{k}.slots: unknown agent ids {unknown} (ids {sorted(ids)})")
        if [r.t for r in self.reconfigure] != sorted(r.t for r in self.reconfigure):
            raise ValueError("reconfigure: entries must be in order of t")
        return self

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
        real = [ln.agent for ln in self.network.links if ln.agent is not None]
        for i in real:
            if i not in ids:
                raise ValueError(f"network.links: agent = {i}: no such agent (ids {sorted(ids)})")
            if real.count(i) > 1:
                raise ValueError(f"network.links: agent = {i}: more than one real link")
        spans = sorted((f.t, f.restart_at if f.restart_at is not None else math.inf, f.id)
                       for f in self.faults if f.action == "kill_agent")
        for (t0, t1, i), (u0, _, j) in itertools.combinations(spans, 2):
            if i == j and u0 < t1:
                raise ValueError(f"faults: agent {i} is killed at {u0} while still down since {t0}")
        return self

    @property
    def leader(self) -> int | None:
        """The id of the agent with role = "leader", or None when every agent has its own goal."""
        return next((a.id for a in self.agents if a.role == "leader"), None)

    @property
    def cruise_speed(self) -> float:
        """The trim speed of the terminal law: the reference's, else the fastest own goal's."""
        if self.reference is not None:
            return self.reference.speed
        return max(a.speed for a in self.agents if a.speed is not None)

    def agent_speed(self, a: FleetAgent) -> float:
        return a.speed if a.speed is not None else self.cruise_speed

    def keeps_slot(self, a: FleetAgent) -> bool:
        """A follower that flies in formation behind the leader (not on its own goal)."""
        return a.role == "follower" and a.own_path is None

    def slot_schedule(self) -> list[tuple[float, dict[int, np.ndarray]]]:
        """The slots of every agent from each time on: the agents' own, then each reconfiguration."""
        now = {a.id: np.asarray(a.slot or [0.0, 0.0], dtype=float) for a in self.agents}
        out = [(0.0, dict(now))]
        for r in self.reconfigure:
            now.update({i: np.asarray(xy, dtype=float) for i, xy in r.slots.items()})
            out.append((r.t, dict(now)))
        return out

    @property
    def real_links(self) -> dict[int, LinkSpec]:
        """The agents' real links (`dnmpc cluster up`): agent id -> its cuts and bandwidth."""
        return {ln.agent: ln for ln in self.network.links if ln.agent is not None}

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
