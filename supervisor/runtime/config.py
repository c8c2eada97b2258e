"""What the supervisor runs: its plants and its network, resolved from a scenario (supervisor/scenario)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bus.clock import LocalClock
from supervisor.runtime.network.link_model import LinkModel
from supervisor.runtime.network.real_links import RealLinks


@dataclass(frozen=True)
class PlantSpec:
    id: int
    T: float
    plant: object  # VehicleModel at the fine step h (true parameters)
    x0: np.ndarray
    noise: np.ndarray  # measurement noise, std per state
    x_lower: np.ndarray
    x_upper: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    constrained: tuple[int, ...]
    clock: LocalClock = LocalClock()

    def sample_step(self, k: int, h: float) -> int:
        """The plant step nearest the reference time at which this agent's clock reads k T."""
        return round(self.clock.reference(k * self.T) / h)

    def first_sample(self) -> int:
        """The first k whose instant is not before the run's start."""
        return math.ceil(self.clock.offset / self.T - 1e-9)


@dataclass(frozen=True)
class SupervisorConfig:
    run: str
    endpoint: str
    out: Path
    h: float
    duration: float
    plants: tuple[PlantSpec, ...]
    receivers: dict[int, list[int]]  # sender -> agents that receive from it
    links: dict[tuple[int, int], LinkModel]  # (from, to)
    leader: int
    r_min: float
    seed: int
    record_every: int  # fine steps between recorded states
    clock: str = "lockstep"  # or "wall"
    rtf: float = 1.0  # wall: simulated seconds per wall second
    through_router: bool = False  # connect to a zenohd router at ``endpoint`` instead of listening there
    faults: tuple = ()  # scenario Faults, by time
    scenario: object = None  # the FleetScenario: what the summary's derived fields are computed against
    real_links: RealLinks | None = None  # a cluster run's agent links: their cuts (decisions D26)
    lease_ms: int | None = None  # the Zenoh lease (bus/session.py); None: Zenoh's
