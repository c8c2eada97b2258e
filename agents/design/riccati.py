"""The discrete algebraic Riccati equation and its LQR gain, for the cruise law and the terminal set."""

from __future__ import annotations

import numpy as np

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


def lqr_gain(A: np.ndarray, B: np.ndarray, P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """u = K x with K = -(R + B' P B)^-1 B' P A."""
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
