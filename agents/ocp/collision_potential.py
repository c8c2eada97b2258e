"""Spatially filtered collision potential [5.24]-[5.28], smooth and exact.

Distance between uncertainty balls at step k [5.24]:
    d_k = max(0, |p_k - p_k^j| - rho_k),   rho_k = rho_x,k + rho_w,k
Collision course [5.25]: R_min - d_k > 0 for some k in 0..Np.
Potential of one neighbour [5.26]:
    Phi_j = 1[course] * lambda_bar R_min / sum_k lambda(d_k) d_k,  lambda_bar = sum_k lambda(d_k)
i.e. R_min over the lambda-weighted mean distance, with lambda(d) strictly
decreasing in d so that the closest approach dominates.

The NLP needs derivatives, so :func:`smooth_potential` replaces max(0, x) by a
softplus of sharpness beta, |.| by sqrt(|.|^2 + eps^2), the indicator by a
logistic of the soft minimum distance; :func:`exact_potential` evaluates the
definition itself, for reporting.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from agents.ocp.problem import CollisionSpec

# Smoothing of |.| at zero distance (length units): keeps the gradient finite
# when two predicted positions coincide; negligible against R_min of order 1-10.
NORM_EPS = 1e-3
# Floor of the weighted mean distance, relative to R_min: bounds Phi by 1e3 in
# the smooth form instead of dividing by zero.
MEAN_FLOOR = 1e-3


def filter_weight(d, spec: CollisionSpec) -> np.ndarray:
    """lambda(d) = lambda_max r^(d / R_min): strictly decreasing in d for r in (0, 1).

    Phi and the weighted mean are invariant to scaling all weights, so they
    are computed with weights relative to the closest sample,
    r^((d - d_min) / R_min), which never underflow to 0 / 0.
    """
    return spec.lambda_max * np.exp(math.log(spec.filter_constant) * np.asarray(d, dtype=float) / spec.r_min)


def _softplus(x, beta: float):
    # max(x, 0) + log(1 + exp(-|x|)) / beta: the same function, without overflow.
    return ca.fmax(x, 0) + ca.log1p(ca.exp(-beta * ca.fabs(x))) / beta


def smooth_potential(p_i: ca.SX, p_j: ca.SX, rho: ca.SX, spec: CollisionSpec) -> ca.SX:
    """Smooth Phi_j for positions p_i, p_j of shape (K, 2) and radii rho (K, 1)."""
    beta = spec.sharpness
    diff = p_i - p_j
    dist = ca.sqrt(ca.sum2(diff**2) + NORM_EPS**2) - rho
    d = _softplus(dist, beta)  # [5.24]
    d_min = ca.mmin(d)
    lam = ca.exp(math.log(spec.filter_constant) * (d - d_min) / spec.r_min)  # relative weights
    mean = ca.sum1(lam * d) / ca.sum1(lam)
    soft_min = d_min - ca.log(ca.sum1(ca.exp(-beta * (d - d_min)))) / beta
    course = 1.0 / (1.0 + ca.exp(-beta * (spec.r_min - soft_min)))  # [5.25]
    return course * spec.r_min / (mean + MEAN_FLOOR * spec.r_min)  # [5.26]


def _hinge(x, width: float):
    # max(x, 0) with its corner rounded over [0, width] (a quadratic piece): C1, exactly 0 for x <= 0
    return ca.if_else(x <= 0, 0, ca.if_else(x < width, x**2 / (2 * width), x - width / 2))


def separation_penalty(p_i: ca.SX, p_j: ca.SX, rho: ca.SX, spec: CollisionSpec) -> ca.SX:
    """Sum over steps 1..K-1 of how far the balls [5.24] come inside r_min + separation_margin: a
    smooth hinge (its corner rounded over 1 / beta), the exact penalty of the separation constraint.

    The potential [5.26] is R_min over a weighted mean of the horizon's distances, so a plan that
    meets a neighbour at one step and stays far at the others costs little (Phi ~ 1 at a touch):
    it repels, it does not forbid. Step 0 is the measured state, which no decision moves. The
    hinge is exactly 0 outside the margin: a softplus's tail, from seven neighbours 11.5 m off,
    outweighed a parked vehicle's pull to a goal 1.4 m away (decisions D84).
    """
    dist = ca.sqrt(ca.sum2((p_i - p_j) ** 2) + NORM_EPS**2) - rho
    inside = _hinge(spec.r_min + spec.separation_margin - dist, 1.0 / spec.sharpness)
    return ca.sum1(inside[1:, :])


def speed_excess(velocity: ca.SX, limit: float) -> ca.SX:
    """Sum over steps 1..K-1 of the squared speed above ``limit`` for planar velocities of shape (K, 2):
    zero below the bound, so it leaves every plan within it alone.

    The AUV's speed is bounded only nominally (80 m/s) and it accelerates at up to 16 m/s^2: under
    the separation penalty of several neighbours at once a plan dashed and looped at 16 m/s, where a
    turn at the rate bound takes a circle of 16 m. ``limit`` is the speed whose turn at the rate
    bound fits in R_min (decisions D80). Step 0 is the measured state, which no decision moves.
    """
    speed = ca.sqrt(ca.sum2(velocity**2) + NORM_EPS**2)
    return ca.sumsqr(ca.fmax(speed[1:, :] - limit, 0))


def exact_distances(p_i: np.ndarray, p_j: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """d_k of [5.24] with max(0, .)."""
    return np.maximum(0.0, np.linalg.norm(np.asarray(p_i) - np.asarray(p_j), axis=1) - np.asarray(rho))


def exact_potential(p_i: np.ndarray, p_j: np.ndarray, rho: np.ndarray, spec: CollisionSpec) -> float:
    """Phi_j by its definition [5.24]-[5.26] (inf when the balls touch at every step)."""
    d = exact_distances(p_i, p_j, rho)
    if not np.any(spec.r_min - d > 0):
        return 0.0
    lam = filter_weight(d - d.min(), spec)
    weighted = float(np.sum(lam * d))
    return math.inf if weighted == 0.0 else float(np.sum(lam)) * spec.r_min / weighted


def weighted_mean_distance(p_i: np.ndarray, p_j: np.ndarray, rho: np.ndarray, spec: CollisionSpec) -> float:
    """The quantity whose growth from one step to the next marks successful avoidance [5.29]."""
    d = exact_distances(p_i, p_j, rho)
    lam = filter_weight(d - d.min(), spec)
    return float(np.sum(lam * d) / np.sum(lam))

