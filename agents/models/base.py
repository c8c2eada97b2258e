"""A discrete-time vehicle model x+ = f(x, u) with its boxes and fleet output."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class VehicleModel:
    """Discrete model [5.1] with constraint boxes X, U [5.2].

    ``f``: CasADi Function (x, u) -> x+ at sampling time ``T``.
    ``output``: (x, u) -> z, the fleet coordinates (x, y, theta, xdot, ydot,
    thetadot) in which plans are exchanged and cooperation is costed, so that
    different vehicle types can fly in one formation. ``position`` indexes the
    planar position within z (and within x where the state is the output).

    What the fleet needs to know of a vehicle type lives here, so a new type
    is one new module: ``constrained`` (rows of x whose boxes can become
    active in a fleet OCP), ``trim`` (speed -> the input that holds it
    straight ahead, the terminal law's u_ref, D11) and ``state_is_output``
    (x is z itself: the heading-frame terminal gain applies, D17), ``coast_rate``
    (an own goal's path slows down as the vehicle coasts to rest, D31), ``turn_rate_max``
    (a speed bound in collision avoidance: the speed whose turn at this rate fits in R_min, D80),
    ``tail_limit`` ((z, u) -> the input nearest u that keeps the constrained rows in their boxes one
    step on, applied by the terminal law before the input box, D81).
    """

    name: str
    T: float
    n: int
    m: int
    f: ca.Function
    x_lower: np.ndarray
    x_upper: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    output: ca.Function
    state_names: tuple[str, ...]
    position: tuple[int, ...] = (0, 1)
    params: dict = field(default_factory=dict)
    constrained: tuple[int, ...] = ()
    trim: Callable[[float], np.ndarray] | None = None
    state_is_output: bool = False
    coast_rate: float | None = None  # 1/s: how fast the speed decays without thrust (linear drag); None: unknown
    turn_rate_max: float | None = None  # rad/s, where speed is a state the inputs do not bound; None: no bound
    tail_limit: ca.Function | None = None  # (z, u) -> u for the terminal law; None: the input box only

    @functools.cached_property
    def nz(self) -> int:  # asked several times per agent step; CasADi's answer costs a few microseconds
        return int(self.output.size1_out(0))

    def safe_input(self) -> np.ndarray:
        return safe_input(self.u_lower, self.u_upper)

    def cruise_input(self, speed: float) -> np.ndarray:
        """The trim input that holds ``speed`` straight ahead, within U (zero without a trim)."""
        u = np.zeros(self.m) if self.trim is None else np.asarray(self.trim(speed), dtype=float)
        return np.clip(u, self.u_lower, self.u_upper)

    def planar(self, x) -> np.ndarray:
        """The planar position of state x (of z where the state is the output)."""
        return np.asarray(x)[..., list(self.position)]

    def step(self, x, u) -> np.ndarray:
        return np.asarray(self.f(x, u)).ravel()

    def outputs(self, xs, us) -> np.ndarray:
        """Fleet outputs of states (rows); the input of the last state repeats the last input."""
        us = np.asarray(us, dtype=float)
        us = np.vstack([us, us[-1:]])[: len(xs)]
        return np.array([np.asarray(self.output(x, u)).ravel() for x, u in zip(xs, us, strict=True)])

    def jacobians(self) -> ca.Function:
        """(x, u) -> (df/dx, df/du), used for PLDI vertices and Lipschitz constants."""
        x = ca.SX.sym("x", self.n)
        u = ca.SX.sym("u", self.m)
        fx = self.f(x, u)
        return ca.Function("jacobians", [x, u], [ca.jacobian(fx, x), ca.jacobian(fx, u)])


def safe_input(u_lower: np.ndarray, u_upper: np.ndarray) -> np.ndarray:
    """The zero input projected into U: the safe stop (the AUV cuts thrust; decisions D12)."""
    return np.clip(np.zeros(np.size(u_lower)), u_lower, u_upper)


def discretise_rk4(rhs: ca.Function, T: float, substeps: int = 1) -> ca.Function:
    """Classic RK4 of xdot = rhs(x, u) over T with zero-order-hold input."""
    n = rhs.size1_in(0)
    m = rhs.size1_in(1)
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    h = T / substeps
    xk = x
    for _ in range(substeps):
        k1 = rhs(xk, u)
        k2 = rhs(xk + h / 2 * k1, u)
        k3 = rhs(xk + h / 2 * k2, u)
        k4 = rhs(xk + h * k3, u)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("f", [x, u], [xk], ["x", "u"], ["x_next"])


def linear_model(A, B, T: float = 1.0, x_bound: float = 1e6, u_bound: float = 1e6) -> VehicleModel:
    """x+ = A x + B u: for closed-form tests (DARE) and linearised design."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    f = ca.Function("f", [x, u], [ca.DM(A) @ x + ca.DM(B) @ u], ["x", "u"], ["x_next"])
    out = ca.Function("z", [x, u], [x])
    return VehicleModel(
        name="linear", T=T, n=n, m=m, f=f,
        x_lower=np.full(n, -x_bound), x_upper=np.full(n, x_bound),
        u_lower=np.full(m, -u_bound), u_upper=np.full(m, u_bound),
        output=out, state_names=tuple(f"x{i + 1}" for i in range(n)),
        position=tuple(range(min(2, n))),
    )
