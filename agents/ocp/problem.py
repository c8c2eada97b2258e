"""Frozen description of one agent's OCP [5.10], [5.16], [5.27], validated once.

The description fixes dimensions, weights and structure; everything that
changes from step to step (current state, goal trajectory, neighbour plans,
alignment vectors, tightening radii) is a :class:`StepParams`, passed to the
compiled solver as parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from agents.models.base import VehicleModel


class PotentialMode(StrEnum):
    multiplicative = "multiplicative"  # J (1 + Phi) [5.27], the default
    additive = "additive"  # J + weight * Phi, as the fleet example [5.95] writes it


# Price of one unit of slack on a state box or the terminal set. Exact when it exceeds the sum of
# the hard problem's multipliers: IPOPT measured at most 87 on the crossing AUVs (decisions D29).
SLACK_PENALTY = 1e4
# The separation penalty's price (cost per metre inside the margin, per step and neighbour) and its
# margin beyond R_min (m) for the neighbours' replanning between their plans (decisions D49).
SEPARATION_WEIGHT = 1e3
SEPARATION_MARGIN = 1.0
# The speed bound's price, per (m/s)^2 above it and step: a metre per second over it for the horizon
# outweighs the separation penalty of several neighbours at once (1e4-5e4, decisions D80).
SPEED_WEIGHT = 1e4


def _matrix(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 1 and shape[0] == shape[1] and a.size == shape[0]:
        a = np.diag(a)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape} (or a diagonal of {shape[0]}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite")
    return a


def _psd(name: str, a: np.ndarray, strict: bool = False) -> None:
    if not np.allclose(a, a.T, atol=1e-12):
        raise ValueError(f"{name}: must be symmetric")
    lo = np.linalg.eigvalsh(a).min()
    if lo < (1e-12 if strict else -1e-12):
        kind = "definite" if strict else "semidefinite"
        raise ValueError(f"{name}: must be positive {kind} (min eigenvalue {lo:.3g})")


@dataclass(frozen=True)
class CollisionSpec:
    """Spatially filtered potential [5.24]-[5.28] and its smooth surrogate; ``mode`` and
    ``scale`` say how Phi enters the cost (see OcpProblem.potential_scale).

    ``filter_constant`` r in (0, 1): weights lambda(d) = lambda_max r^(d / r_min),
    strictly decreasing in the distance d so that the closest approach along
    the horizon dominates (docs/decisions.md D7). ``sharpness`` beta (1/length)
    of the softplus replacing max(0, .) and of the logistic replacing the
    collision-course indicator; the exact value uses the non-smooth forms.
    """

    r_min: float
    filter_constant: float = 0.95
    lambda_max: float = 1.0
    sharpness: float = 2.0
    mode: PotentialMode = PotentialMode.multiplicative
    scale: float | None = None  # J0 of decisions D6; None: OcpProblem.potential_scale's default
    # The separation penalty beside the potential (collision_potential.separation_penalty, decisions
    # D49): price per metre and step inside r_min + separation_margin of a neighbour's plan; 0: off.
    separation_weight: float = SEPARATION_WEIGHT
    separation_margin: float = SEPARATION_MARGIN
    # The speed at which a vehicle can still turn away from a neighbour (collision_potential.speed_excess,
    # decisions D80); the fleet coordinates' velocity rows (3, 4) above it cost SPEED_WEIGHT. None: off.
    speed_limit: float | None = None

    def __post_init__(self):
        if not self.r_min > 0:
            raise ValueError(f"collision.r_min: must be positive, got {self.r_min}")
        if not 0 < self.filter_constant < 1:
            raise ValueError(f"collision.filter_constant: must be in (0, 1), got {self.filter_constant}")
        if not self.lambda_max > 0:
            raise ValueError(f"collision.lambda_max: must be positive, got {self.lambda_max}")
        if not self.sharpness > 0:
            raise ValueError(f"collision.sharpness: must be positive, got {self.sharpness}")
        if not self.separation_weight >= 0:
            raise ValueError(f"collision.separation_weight: must be non-negative, got {self.separation_weight}")
        if not self.separation_margin >= 0:
            raise ValueError(f"collision.separation_margin: must be non-negative, got {self.separation_margin}")
        if self.speed_limit is not None and not self.speed_limit > 0:
            raise ValueError(f"collision.speed_limit: must be positive, got {self.speed_limit}")
        if self.scale is not None and not self.scale >= 0:
            raise ValueError(f"collision.scale: must be non-negative, got {self.scale}")
        object.__setattr__(self, "mode", PotentialMode(self.mode))


@dataclass(frozen=True)
class OcpProblem:
    """One agent's OCP in fleet coordinates z = model.output(x, u).

    Cost [5.10] in the quadratic form [5.95] over l = 0..Np-1 plus the terminal
    weight Qf on z_Np; inputs u_0..u_{Nc-1} are decisions and u_l = u_ref +
    K (z_l - g_l) for Nc <= l < Np, saturated to U [3.14], the error taken in
    the goal's heading frame when ``heading_frame`` is set. ``S`` holds one
    cooperation weight S^ij per neighbour slot.
    """

    model: VehicleModel
    Np: int
    Nc: int
    Q: np.ndarray
    R: np.ndarray
    Qf: np.ndarray | None = None
    S: tuple[np.ndarray, ...] = ()
    K: np.ndarray | None = None
    heading_frame: bool = False  # K acts on the goal error in the goal's heading frame (decisions D17)
    terminal_level: float | None = None  # a of X_f = {e : e' Qf e <= a}, l = Nc..Np [5.16]
    collision: CollisionSpec | None = None
    constrained_states: tuple[int, ...] | None = None  # rows of x with box constraints; None: all
    slack_penalty: float = SLACK_PENALTY  # mu of the soft state constraints' L1 penalty (decisions D29)
    angle_states: tuple[int, ...] = ()  # z rows that are angles (goal errors wrapped)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        m = self.model
        if not isinstance(self.Np, int) or self.Np < 1:
            raise ValueError(f"Np: must be a positive integer, got {self.Np!r}")
        if not isinstance(self.Nc, int) or not 1 <= self.Nc <= self.Np:
            raise ValueError(f"Nc: must be an integer in [1, Np={self.Np}], got {self.Nc!r}")
        nz = m.nz
        set_ = object.__setattr__
        set_(self, "Q", _matrix("Q", self.Q, (nz, nz)))
        set_(self, "R", _matrix("R", self.R, (m.m, m.m)))
        _psd("Q", self.Q)
        _psd("R", self.R, strict=True)
        set_(self, "Qf", _matrix("Qf", self.Q if self.Qf is None else self.Qf, (nz, nz)))
        _psd("Qf", self.Qf)
        set_(self, "S", tuple(_matrix(f"S[{j}]", s, (nz, nz)) for j, s in enumerate(self.S)))
        for j, s in enumerate(self.S):
            _psd(f"S[{j}]", s)
        set_(self, "K", _matrix("K", np.zeros((m.m, nz)) if self.K is None else self.K, (m.m, nz)))
        if self.heading_frame and nz != 6:
            raise ValueError(f"heading_frame: needs the six fleet coordinates (x, y, theta, xdot, ydot, thetadot), "
                             f"the model has nz = {nz}")
        if self.collision is not None and self.collision.speed_limit is not None and nz != 6:
            raise ValueError(f"collision.speed_limit: needs the six fleet coordinates (velocity rows 3, 4), "
                             f"the model has nz = {nz}")
        if self.terminal_level is not None and not self.terminal_level > 0:
            raise ValueError(f"terminal_level: must be positive, got {self.terminal_level}")
        rows = tuple(range(m.n)) if self.constrained_states is None else tuple(self.constrained_states)
        if any(not 0 <= r < m.n for r in rows):
            raise ValueError(f"constrained_states: indices must be in [0, {m.n}), got {rows}")
        set_(self, "constrained_states", rows)
        if not self.slack_penalty > 0:
            raise ValueError(f"slack_penalty: must be positive, got {self.slack_penalty}")

    @property
    def n_neighbours(self) -> int:
        return len(self.S)

    @property
    def potential_scale(self) -> float:
        """J0: the weight of Phi beside J. Multiplicative: J (1 + Phi) + J0 Phi; additive: J + J0 Phi.

        [5.27] alone, J (1 + Phi), cannot repel an agent that is on its goal
        (J = 0). J0 defaults to Np R_min^2 lambda_max(Q): the cost of an error
        of R_min in the most heavily weighted coordinate over the whole
        horizon, so that avoiding outweighs tracking (decisions D6).
        """
        c = self.collision
        if c is None:
            return 0.0
        if c.scale is not None:
            return c.scale
        return self.Np * c.r_min**2 * float(np.linalg.eigvalsh(self.Q).max())


@dataclass
class StepParams:
    """What changes every step. Shapes: x0 (n,), goal (Np+1, nz), u_ref (m,),
    neighbours (M, Np+1, nz) with active (M,) in {0, 1}, align (M, nz),
    rho_x (Np+1,) state tightening radii [5.30], rho_w (Np+1,) neighbour
    uncertainty radii used in [5.24]."""

    x0: np.ndarray
    goal: np.ndarray
    u_ref: np.ndarray | None = None
    neighbours: np.ndarray | None = None
    active: np.ndarray | None = None
    align: np.ndarray | None = None
    rho_x: np.ndarray | None = None
    rho_w: np.ndarray | None = None
