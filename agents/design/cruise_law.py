"""Terminal law of a cruising vehicle: LQR about straight motion at the cruise speed.

The AUV linearised at rest is not stabilisable (no lateral force), but at
cruise speed v along heading 0 the heading steers the lateral velocity, and
the model is invariant under rotations of the plane: a gain designed along
heading 0 serves any goal heading once the error is expressed in the goal's
heading frame (OcpProblem.heading_frame, decisions D17).
"""

from __future__ import annotations

import numpy as np

from agents.design.riccati import dare, lqr_gain
from agents.models.base import VehicleModel


def cruise_gain(model: VehicleModel, speed: float, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, P): u = u_cruise + K e [3.14] and the DARE cost-to-go P, in the cruise frame.

    Only for models whose state is the fleet output (z = x, the AUV)."""
    x_c = np.zeros(model.n)
    x_c[3] = speed  # (x, y, theta, xdot, ydot, thetadot) moving along +x
    A, B = (np.asarray(a) for a in model.jacobians()(x_c, model.cruise_input(speed)))
    P = dare(A, B, Q, R)
    K = lqr_gain(A, B, P, R)
    rho = float(np.abs(np.linalg.eigvals(A + B @ K)).max())
    if not rho < 1:
        raise ValueError(f"cruise_gain: {model.name} at speed {speed}: closed loop not stable "
                         f"(spectral radius {rho:.4f})")
    return K, P
