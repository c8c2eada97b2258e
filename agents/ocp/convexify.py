"""A positive definite stand-in for the SQP's Hessian, so that its QPs are convex.

First h + rho a'a, with a the gradients of the constraints taken as active at the iterate (its
working constraints): where that is positive definite it has h's curvature in the null space of
a, the reduced Hessian, and so keeps Newton's local convergence (decisions D74). Else h's
eigenvalues are replaced by their absolute values, floored, which keeps the curvature's size
but changes the reduced Hessian where h is indefinite. Only the block of the curved variables
is factored; the variables after it (the OCP's slacks) enter f and g linearly, and their zero
block gets the floor, as its zero eigenvalues would (decisions D63).
"""

from __future__ import annotations

import numpy as np

# Eigenvalue floor relative to the largest |eigenvalue| (or entry): keeps the QP strictly convex
# with a condition number at most about 1e8.
EIG_FLOOR = 1e-8
# The weights rho, relative to the Hessian's largest entry, tried on the working constraints'
# unit gradients before the eigenvalues are reflected (decisions D74, D79: 100 as well brought
# 8 iterations in 1028 and conditions up to 1e10).
AUGMENT_RHO = (1.0, 100.0)


def working_gradients(w, gf, jg, lam_g, lam_x, lbx, ubx, k: int) -> np.ndarray:
    """The gradients, over the first k (curved) variables, of the constraints taken as active at w: the
    bounds w sits on and the Lagrangian's slope presses it against, the bounds with a nonzero
    multiplier, the rows with a nonzero multiplier.

    A bound the slope points away from is left out: the shifted warm start of a bang-bang plan sits on
    bounds its optimum leaves, and rho a'a along them gave the first step a wrong reduced Hessian and
    the solve a second iteration (decisions D86)."""
    slope = gf[:k] + jg[:, :k].T @ lam_g
    on = ((w[:k] <= lbx[:k]) & (slope > 0)) | ((w[:k] >= ubx[:k]) & (slope < 0)) | (lam_x[:k] != 0)
    rows = jg[lam_g != 0, :k]
    # unit rows: rho a'a then adds at most rho per row to the scale (a row's gradient of norm 85 made
    # a QP Hessian of condition 7e13 that DAQP could not solve, decisions D79)
    rows = rows / np.maximum(np.linalg.norm(rows, axis=1, keepdims=True), np.finfo(float).tiny)
    return np.vstack([np.eye(k)[on], rows])


def convexified(h: np.ndarray, a: np.ndarray, n: int) -> np.ndarray | None:
    """The (n, n) QP Hessian for the curved block h and working gradients a; None if h is not finite
    (the eigensolver would not converge)."""
    if not np.isfinite(h).all():
        return None
    k = h.shape[0]
    hc = np.zeros((n, n))
    aug = _augmented(h, a)
    if aug is not None:
        hc[:k, :k], floor = aug
    else:
        # eigh reads the lower triangle: CasADi's Hessian is symmetric to the bit, so no 0.5 (h + h')
        # (decisions D73; scipy's LAPACK wrapper was cheaper still, but scipy in the agents started
        # a second BLAS thread pool in the fork server)
        vals, vecs = np.linalg.eigh(h)
        absvals = np.abs(vals)
        floor = EIG_FLOOR * max(1.0, absvals.max())
        hc[:k, :k] = (vecs * np.maximum(absvals, floor)) @ vecs.T
    linear = np.arange(k, n)
    hc[linear, linear] = floor
    return hc


def _augmented(h: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, float] | None:
    """h + rho a'a for the first rho of AUGMENT_RHO (times h's scale) whose eigenvalues all exceed the
    floor (a Cholesky factorisation of it less the floor), and the floor; None if none does."""
    scale = max(1.0, np.abs(h).max())
    floor = EIG_FLOOR * scale
    aa, shift = a.T @ a, floor * np.eye(h.shape[0])
    for rho in AUGMENT_RHO[: 1 if not a.size else None]:
        m = h + (rho * scale) * aa
        try:
            np.linalg.cholesky(m - shift)
        except np.linalg.LinAlgError:  # not positive definite: a larger rho, or the reflection
            continue
        return m, floor
    return None
