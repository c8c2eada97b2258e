"""Nonlinear oscillator of chapters 3-4: true plant [3.59], nominal model [3.62].

    x1+ = x1 + a1 (-x2 + b1 (1 + x1) u) + w1
    x2+ = x2 + a2 ( x1 + b2 (1 - 4 x2) u) + w2

True: a1, b1, a2, b2 = 0.051, 0.4902, 0.049, 0.5102; nominal: 0.05, 0.5, 0.05, 0.5.
The disturbance w enters additively and is added by the plant simulator.
Constraints [3.61]: -2 <= u <= 2, -0.4 <= x1 <= 0.225, -0.49 <= x2 <= 0.175.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.models.base import VehicleModel

COEFFICIENTS = {"true": (0.051, 0.4902, 0.049, 0.5102), "nominal": (0.05, 0.5, 0.05, 0.5)}


def oscillator(variant: str = "nominal", T: float = 1.0) -> VehicleModel:
    if variant not in COEFFICIENTS:
        raise ValueError(f"oscillator: variant {variant!r} not in {sorted(COEFFICIENTS)}")
    a1, b1, a2, b2 = COEFFICIENTS[variant]
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    xn = ca.vertcat(
        x[0] + a1 * (-x[1] + b1 * (1 + x[0]) * u[0]),
        x[1] + a2 * (x[0] + b2 * (1 - 4 * x[1]) * u[0]),
    )
    return VehicleModel(
        name="oscillator", T=T, n=2, m=1,
        f=ca.Function("f", [x, u], [xn], ["x", "u"], ["x_next"]),
        x_lower=np.array([-0.4, -0.49]), x_upper=np.array([0.225, 0.175]),
        u_lower=np.array([-2.0]), u_upper=np.array([2.0]),
        output=ca.Function("z", [x, u], [x]),
        state_names=("x1", "x2"),
        params={"variant": variant},
    )
