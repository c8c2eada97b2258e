"""The SQP's QP: DAQP's dense dual active set, started from the last QP's working set.

min 0.5 d' H d + q' d  s.t.  lbx <= d <= ubx, lba <= A d <= uba, with H positive definite (the
SQP's convexified Hessian). The SQP's QPs of one solve and of consecutive steps differ little, so
the working set of the last one is the first guess of the next: the median QP of the crossing
bench then takes one DAQP iteration (decisions D72). DAQP keeps pointers to the arrays it was
set up with, so the problem data live in buffers of this object, refilled in place.
"""

from __future__ import annotations

import daqp
import numpy as np

# DAQP's infinity. An infinite bound that becomes finite from one QP to the next (or back) left
# DAQP 0.11's warm start at a point that is no KKT point (exit flag 1, zero multipliers); its own
# large number does not (tests/agents/test_qp.py).
INF = 1e30
# The rows' violation DAQP may leave (its default 1e-6): times the merit's penalty weight it can
# exceed the decrease a QP step predicts near an optimum (decisions D79).
PRIMAL_TOL = 1e-9
# DAQP's proximal weight for a QP it failed: the transitions' swaps had QPs (36 variables, the
# slacks' curvature at the floor) on which DAQP cycled from warm and cold starts alike and which
# its proximal iterations (and qpOASES) solved (decisions D79).
PROXIMAL = 1e-6
# DAQP's exit flags below zero (daqp's api/types.h): a failed QP, which fails the solve
_FAILURES = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit", -5: "nonconvex",
             -6: "overdetermined initial working set", -7: "time limit", -8: "unsupported"}


class DenseQp:
    """One QP shape (n variables, m rows), solved again and again from the last working set."""

    def __init__(self, n: int, m: int):
        self.n = n
        self._H, self._q, self._A = np.zeros((n, n)), np.zeros(n), np.zeros((m, n))
        self._upper, self._lower = np.zeros(n + m), np.zeros(n + m)  # the bounds of d, then of A d
        self._model: daqp.Model | None = None
        self.status = ""  # why the last QP failed

    def solve(self, H, q, A, lba, uba, lbx, ubx) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The step d and the multipliers of the rows and of the bounds (CasADi's signs: positive where an
        upper bound is active); None if the QP failed (``status`` says why)."""
        n = self.n
        # DAQP factors H at an update, half of its cost: not again for the last QP's (D70's test, D86)
        same_h = self._model is not None and np.array_equal(self._H, H)
        self._H[:], self._q[:], self._A[:] = H, q, A
        self._upper[:n], self._upper[n:], self._lower[:n], self._lower[n:] = ubx, uba, lbx, lba
        np.clip(self._upper, -INF, INF, out=self._upper)
        np.clip(self._lower, -INF, INF, out=self._lower)
        warm, flag = self._model is not None, 0
        if warm:  # the working set of the last solve stays; DAQP rejects an update of an empty A
            flag = self._model.update(H=None if same_h else self._H, f=self._q, A=self._A if self._A.size else None,
                                      bupper=self._upper, blower=self._lower)
        # after an update it refused (a Hessian it finds not positive definite) DAQP's solve answers
        # NaN with exit flag 1: that QP failed
        d, flag, info = self._solved(warm) if flag >= 0 else (None, flag, {})
        if flag < 0:  # once more, cold and proximal; the next QP starts from an empty working set
            d, flag, info = self._solved(False, PROXIMAL)
            self._model = None
        if flag < 0:
            self.status = f"{_FAILURES.get(flag, 'failed')} (DAQP exit flag {flag})"
            return None
        lam = info["lam"]
        # DAQP leaves a variable on an active bound within rounding of it (a slack at 9e-16, not 0):
        # on the bound exactly, as qpOASES put it (decisions D79)
        d = np.where(lam[:n] > 0, self._upper[:n], np.where(lam[:n] < 0, self._lower[:n], d))
        return d, lam[n:], lam[:n]

    def _solved(self, warm: bool, eps_prox: float | None = None):
        """DAQP's answer (d, exit flag, info) from the updated workspace, or from a new one (an empty
        working set), with proximal iterations of weight eps_prox if given."""
        if not warm:
            self._model = daqp.Model()
            self._model.settings = {"primal_tol": PRIMAL_TOL, **({} if eps_prox is None else {"eps_prox": eps_prox})}
            flag, _ = self._model.setup(self._H, self._q, self._A, self._upper, self._lower)
            if flag < 0:  # a model whose setup failed raises on solve
                return None, flag, {}
        d, _, flag, info = self._model.solve()
        return d, flag, info
