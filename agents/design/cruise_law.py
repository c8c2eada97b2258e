"""Terminal law of a cruising vehicle: LQR about straight motion at the cruise speed.

The AUV linearised at rest is not stabilisable (no lateral force), but at
cruise speed v along heading 0 the heading steers the lateral velocity, and
the model is invariant under rotations of the plane: a gain designed along
heading 0 serves any goal heading once the error is expressed in the goal's
heading frame (OcpProblem.heading_frame, decisions D17).
"""

from __future__ import annotations

import numpy as np

from agents.models.base import VehicleModel

# The agent process builds this gain at start: numpy alone, as scipy.linalg would add 0.2 s
# and 25 MB to every agent (measured by `dnmpc bench agent`).
DOUBLING_TOL = 1e-12
DOUBLING_MAX_STEPS = 60


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The stabilising solution P of P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q, by the
    structure-preserving doubling algorithm (quadratic convergence; A need not be invertible)."""
    n = A.shape[0]
    Ak, G, H = A.copy(), B @ np.linalg.solve(R, B.T), Q.copy()
    for _ in range(DOUBLING_MAX_STEPS):
        W = np.linalg.inv(np.eye(n) + G @ H)
        Ak, G, H_next = Ak @ W @ Ak, G + Ak @ W @ G @ Ak.T, H + Ak.T @ H @ W @ Ak
        done = np.linalg.norm(H_next - H) <= DOUBLING_TOL * max(1.0, np.linalg.norm(H_next))
        H = H_next
        if done:
            return (H + H.T) / 2
    raise ValueError("dare: the doubling iteration did not converge (is (A, B) stabilisable?)")


def cruise_gain(model: VehicleModel, speed: float, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, P): u = u_cruise + K e [3.14] and the DARE cost-to-go P, in the cruise frame.

    Only for models whose state is the fleet output (z = x, the AUV)."""
    x_c = np.zeros(model.n)
    x_c[3] = speed  # (x, y, theta, xdot, ydot, thetadot) moving along +x
    A, B = (np.asarray(a) for a in model.jacobians()(x_c, model.cruise_input(speed)))
    P = dare(A, B, Q, R)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    rho = float(np.abs(np.linalg.eigvals(A + B @ K)).max())
    if not rho < 1:
        raise ValueError(f"cruise_gain: {model.name} at speed {speed}: closed loop not stable "
                         f"(spectral radius {rho:.4f})")
    return K, P
