"""Planar hovercraft / AUV [5.94], state z = (x, y, theta, xdot, ydot, thetadot), input (uR, uL).

    m xddot     = -mu1 xdot + (uR + uL) cos theta
    m yddot     = -mu1 ydot + (uR + uL) sin theta
    I thetaddot = -mu2 thetadot + (uR - uL) r

The thesis prints (uR + uL) in the yaw equation and r = 8.9; we use the
thrust difference and r = 0.1 (METHOD.md 13, docs/decisions.md).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.models.base import VehicleModel, discretise_rk4

DEFAULTS = {"m": 0.75, "I": 0.00316, "mu1": 0.15, "mu2": 0.005, "r": 0.1,
            "u_max": 6.0, "thetadot_max_deg": 57.0, "v_max": 80.0, "p_max": 1e4, "substeps": 1}


def auv_rhs(m: float, inertia: float, mu1: float, mu2: float, r: float) -> ca.Function:
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 2)
    th, xd, yd, thd = x[2], x[3], x[4], x[5]
    thrust = u[0] + u[1]
    rhs = ca.vertcat(
        xd, yd, thd,
        (-mu1 * xd + thrust * ca.cos(th)) / m,
        (-mu1 * yd + thrust * ca.sin(th)) / m,
        (-mu2 * thd + (u[0] - u[1]) * r) / inertia,
    )
    return ca.Function("auv_rhs", [x, u], [rhs])


def turn_rate_limit(T: float, inertia: float, mu2: float, r: float, wmax: float) -> ca.Function:
    """(z, u) -> u with the thrust difference clamped so the turn rate after one step T stays within
    wmax: the yaw equation is linear, thetadot+ = a thetadot + b (uR - uL) with a = exp(-mu2 T / I),
    b = r (1 - a) / mu2 for an input held over the step. The terminal law's tail uses it (decisions
    D81): unclamped, a tail after a swerve spun the AUV at up to 16 rad/s against a bound of 1."""
    z, u = ca.SX.sym("z", 6), ca.SX.sym("u", 2)
    a = float(np.exp(-mu2 * T / inertia))
    b = r * (1 - a) / mu2
    bound = (1 - 1e-3) * wmax  # inside the box the OCP tightens by its margin
    diff = ca.fmin(ca.fmax(u[0] - u[1], (-bound - a * z[5]) / b), (bound - a * z[5]) / b)
    total = u[0] + u[1]
    return ca.Function("turn_rate_limit", [z, u], [ca.vertcat(total + diff, total - diff) / 2])


def auv(T: float = 0.1, **params) -> VehicleModel:
    p = {**DEFAULTS, **params}
    unknown = set(p) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"auv: unknown parameter(s) {sorted(unknown)} (allowed: {sorted(DEFAULTS)})")
    rhs = auv_rhs(p["m"], p["I"], p["mu1"], p["mu2"], p["r"])
    # RK4 substeps per T. Against a 100-substep reference at T = 0.1, one step
    # errs by at most 1.1e-4 per step for |uR - uL| <= 1 (turn rates within the
    # bound need about 0.05) and 3.3e-3 at a full thrust difference; two
    # substeps by 6e-6 and 1.9e-4. One keeps the OCP half the size (its
    # Hessian dominates the solve); a "true" plant may ask for more.
    f = discretise_rk4(rhs, T, substeps=int(p["substeps"]))
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 2)
    wmax = np.deg2rad(p["thetadot_max_deg"])
    big = p["p_max"]
    return VehicleModel(
        name="auv", T=T, n=6, m=2, f=f,
        x_lower=np.array([-big, -big, -1e3, -p["v_max"], -p["v_max"], -wmax]),
        x_upper=np.array([big, big, 1e3, p["v_max"], p["v_max"], wmax]),
        u_lower=np.zeros(2), u_upper=np.full(2, p["u_max"]),
        output=ca.Function("z", [x, u], [x]),
        state_names=("x", "y", "theta", "xdot", "ydot", "thetadot"),
        params=p,
        constrained=(5,),  # the turn rate; positions, heading and speeds are bounded only nominally
        trim=lambda v: np.full(2, p["mu1"] * v / 2),  # drag mu1 v balanced by the two thrusters
        state_is_output=True,
        coast_rate=p["mu1"] / p["m"],  # xdot' = -mu1/m xdot without thrust [5.94]
        turn_rate_max=float(wmax),
        tail_limit=turn_rate_limit(T, p["I"], p["mu2"], p["r"], float(wmax)),
    )
