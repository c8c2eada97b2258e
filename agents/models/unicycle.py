"""Kinematic unicycle, state (x, y, theta), input (v, omega); RK4 at the agent's T.

Its fleet output is (x, y, theta, v cos theta, v sin theta, omega), the AUV's
state layout, so unicycles and AUVs share one formation.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.models.base import VehicleModel, discretise_rk4

DEFAULTS = {"v_max": 3.0, "omega_max": 1.0, "p_max": 1e4}


def unicycle(T: float = 0.1, **params) -> VehicleModel:
    p = {**DEFAULTS, **params}
    unknown = set(p) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unicycle: unknown parameter(s) {sorted(unknown)} (allowed: {sorted(DEFAULTS)})")
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    rhs = ca.Function("uni_rhs", [x, u], [ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1])])
    z = ca.vertcat(x[0], x[1], x[2], u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1])
    big = p["p_max"]
    return VehicleModel(
        name="unicycle", T=T, n=3, m=2, f=discretise_rk4(rhs, T),
        x_lower=np.array([-big, -big, -1e3]), x_upper=np.array([big, big, 1e3]),
        u_lower=np.array([0.0, -p["omega_max"]]), u_upper=np.array([p["v_max"], p["omega_max"]]),
        output=ca.Function("z", [x, u], [z]),
        state_names=("x", "y", "theta"),
        params=p,
        trim=lambda v: np.array([v, 0.0]),
    )
