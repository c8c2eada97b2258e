"""A small dense SQP for the agent OCP: exact Hessian, convexified, DAQP, l1 merit.

Why not CasADi's sqpmethod (docs/decisions.md D9): with the exact Hessian
its QPs are indefinite near a collision course; its convexification either
stalled ("regularize") or stopped at iteration 0 ("eigen-clip", which also
broke stats()); a Gauss-Newton Hessian converged linearly and, far from the
reference, it accepted failed line searches and climbed. Here every
iteration evaluates f, grad f, g, Jg and the exact Hessian of the Lagrangian
in compiled calls and makes the Hessian positive definite: where adding
rho a'a over the working constraints' gradients a does it, the reduced
Hessian, and so Newton's local convergence, is kept; else its eigenvalues
are replaced by their absolute values (floored), so the QP is convex but
keeps the curvature's size. A step is accepted only when an Armijo decrease
of the l1 merit holds.

Convergence: stationarity |grad f + Jg' lam_g + lam_x|_inf <= tol_du *
max(1, |grad f|_inf) and constraint violation <= tol_pr, the gradient's scale
taken over the first ``n_scale`` variables only (the inputs: a slack's
gradient is its penalty, 1e4, whatever the point). The terminal law's
saturation [3.14] puts kinks in the cost, where the gradient no longer
predicts the merit and the line search fails a hair from the optimum: a
feasible iterate whose stationarity is within tol_du_kink is then accepted,
it improved on the start by descent (docs/decisions.md D30). So is any
feasible iterate after at least one Armijo step: its merit is below the
start's, the shifted plan the controller would fall back to, and a feasible
plan that improves on the shifted one is what suboptimal MPC needs
(Scokaert, Mayne & Rawlings 1999; decisions D50).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import casadi as ca
import numpy as np

from agents.buffered import Buffered
from agents.ocp.codegen import Codegen, default_mode, load, submit
from agents.ocp.codegen import key as codegen_key
from agents.ocp.convexify import convexified, working_gradients
from agents.ocp.qp import DenseQp

ARMIJO = 1e-4
MAX_BACKTRACKS = 30
# A QP step predicting less decrease than this, relative to max(1, |f|), is
# below what the merit can resolve in double precision (costs are O(1e3)):
# at a feasible point it means the point is stationary.
NOISE = 1e-10
# Stationarity below which the termination test tries the last full step's Hessian first: of the
# crossing bench's tries above it, 3 in 325 ended the solve (decisions D70).
STALE_STATIONARITY = 1e-4


FUNCTION_NAMES = ["sqp_eval", "sqp_hess", "sqp_fg"]


def derivatives(fg: ca.Function) -> list[ca.Function]:
    """The SQP's functions of the NLP fg: (w, p) -> (f, g), named as FUNCTION_NAMES."""
    w, p = fg.sx_in()
    return _derivatives(w, p, *fg.call([w, p]))


def _derivatives(w: ca.SX, p: ca.SX, f: ca.SX, g: ca.SX) -> list[ca.Function]:
    """The SQP's functions, named as FUNCTION_NAMES: (f, grad f, g, Jg), the Hessian of the
    Lagrangian, (f, g). First derivatives and the Hessian are separate calls: the Hessian is the
    expensive one (0.65 ms of 0.8 for the AUV at Np = 20 in the VM) and the final KKT check needs
    only first derivatives. The Hessian is the block of the leading variables that have curvature:
    those after them (the OCP's slacks) enter f and g linearly, so the rest of it is zero."""
    lam_g = ca.SX.sym("lam_g", g.size1())
    lag = f + (lam_g.T @ g if g.size1() else 0)
    jac_g = ca.densify(ca.jacobian(g, w))
    curved = ca.jacobian_sparsity(ca.gradient(lag, w), w).get_triplet()[0]  # rows with a nonzero
    head = w[: max(curved, default=0) + 1]
    return [ca.Function("sqp_eval", [w, p], [f, ca.densify(ca.gradient(f, w)), g, jac_g]),
            ca.Function("sqp_hess", [w, p, lam_g], [ca.densify(ca.hessian(lag, head)[0])]),
            ca.Function("sqp_fg", [w, p], [f, g])]


def _finite(*values) -> bool:
    """An overflow in the functions (e.g. a potential far outside its range) is a failed solve, which
    the controller falls back from, never an exception that ends the agent."""
    return all(np.isfinite(v).all() for v in values)


@dataclass(frozen=True)
class SqpOptions:
    max_iter: int = 50
    tol_pr: float = 1e-6
    # Relative stationarity: costs are O(10-1000); 1e-6 of the gradient scale
    # leaves the cost within ~1e-9 relative of a local optimum.
    tol_du: float = 1e-6
    # Stationarity accepted where the line search stalls (at a kink) or the iterations run out:
    # the crossing AUVs' stalls all ended below 1.6e-4 (decisions D30).
    tol_du_kink: float = 1e-3


@dataclass
class SqpResult:
    w: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    success: bool
    status: str
    iterations: int


class DenseSqp:
    """min f(w, p) s.t. lbx <= w <= ubx, lbg <= g(w, p) <= ubg, for small dense w."""

    def __init__(self, w: ca.SX, p: ca.SX, f: ca.SX, g: ca.SX, options: SqpOptions = SqpOptions(),
                 n_scale: int | None = None, codegen: Codegen | None = None):
        self.options = options
        self.nw, self.ng = w.size1(), g.size1()
        self._scale = slice(0, self.nw if n_scale is None else n_scale)
        fg = ca.Function("sqp_fg", [w, p], [f, g])
        mode = default_mode() if codegen is None else Codegen(codegen)
        functions = None
        if mode is not Codegen.off:
            k = codegen_key(fg, inspect.getsource(_derivatives))
            # a cold cache: compile for later (or now) and differentiate here meanwhile
            functions = load(k, FUNCTION_NAMES) or submit(k, fg, derivatives, FUNCTION_NAMES, mode)
        functions = functions or derivatives(fg)
        self._eval, self._hess, self._merit_eval = (Buffered(fn) for fn in functions)
        self._n_curved = self._hess.function.size1_out(0)  # the variables after these enter linearly
        self._qp_solver = DenseQp(self.nw, self.ng)

    @staticmethod
    def _violation(w, g, lbx, ubx, lbg, ubg) -> float:
        v = max(0.0, (lbx - w).max(), (w - ubx).max())  # w is never empty
        if g.size:
            v = max(v, (lbg - g).max(), (g - ubg).max())
        return float(v)

    def _l1(self, g, lbg, ubg) -> float:
        if not g.size:
            return 0.0
        return float(np.maximum(lbg - g, 0.0).sum() + np.maximum(g - ubg, 0.0).sum())

    def _qp(self, hc, gf, g, jg, w, lbx, ubx, lbg, ubg):
        """The QP's step d and multipliers (lam_g, lam_x) at w with Hessian hc; None if it failed."""
        return self._qp_solver.solve(hc, gf, jg, lbg - g, ubg - g, lbx - w, ubx - w)

    @staticmethod
    def _slope(gf, d, lam_g, nu, l1) -> tuple[float, float]:
        """The merit's penalty weight raised to exceed the multipliers, and the l1 merit's directional
        derivative along the QP step d."""
        nu = max(nu, 1.1 * np.max(np.abs(lam_g), initial=0.0))
        return nu, gf @ d - nu * l1

    def _line_search(self, w, d, p, merit0, slope, nu, lbx, ubx, lbg, ubg):
        """Armijo backtracking on the l1 merit: (alpha, the accepted point), or None."""
        alpha = 1.0
        for _ in range(MAX_BACKTRACKS):
            trial = np.clip(w + alpha * d, lbx, ubx)
            ft, gt = (v.ravel() for v in self._merit_eval(trial, p))
            if float(ft[0]) + nu * self._l1(gt, lbg, ubg) <= merit0 + ARMIJO * alpha * min(slope, 0.0):
                return alpha, trial
            alpha *= 0.5
        return None

    def solve(self, w0, p, lbx, ubx, lbg, ubg) -> SqpResult:
        opt = self.options
        bounds = (lbx, ubx, lbg, ubg)
        w = np.clip(np.asarray(w0, dtype=float), lbx, ubx)
        lam_g = np.zeros(self.ng)
        lam_x = np.zeros(self.nw)
        nu = 1.0  # l1 penalty weight of the merit, raised to exceed the multipliers
        descended = False  # an Armijo step was taken: the merit is below the start's
        stale = None  # the convexified Hessian of the last step, if it was a full one
        for it in range(opt.max_iter + 1):
            f, gf, g, jg = self._eval(w, p)
            f, gf, g = float(f.item()), gf.ravel(), g.ravel()
            if not _finite(f, gf, g, jg):
                return SqpResult(w, lam_g, lam_x, False, "non-finite function values", it)
            viol = self._violation(w, g, lbx, ubx, lbg, ubg)
            stat = (np.max(np.abs(gf + jg.T @ lam_g + lam_x), initial=0.0)
                    / max(1.0, np.max(np.abs(gf[self._scale]), initial=0.0)))
            if it > 0 and viol <= opt.tol_pr and stat <= opt.tol_du:
                return SqpResult(w, lam_g, lam_x, True, "converged", it)
            if it == opt.max_iter:
                break
            l1 = self._l1(g, lbg, ubg)
            feasible = viol <= opt.tol_pr
            # After a full step to a nearly stationary point the last Hessian models it well enough to
            # tell that no resolvable decrease is left (most solves end so), at the price of a QP, not
            # a Hessian and its decomposition (decisions D70); where it predicts a decrease, the exact
            # Hessian's QP steps as before.
            near = stale is not None and feasible and stat <= STALE_STATIONARITY
            qp = self._qp(stale, gf, g, jg, w, *bounds) if near else None
            if qp is not None and -self._slope(gf, qp[0], qp[1], nu, l1)[1] <= NOISE * max(1.0, abs(f)):
                return SqpResult(w, qp[1], qp[2], True, "converged (no resolvable decrease)", it)
            a = working_gradients(w, gf, jg, lam_g, lam_x, lbx, ubx, self._n_curved)
            hc = convexified(*self._hess(w, p, lam_g), a, self.nw)
            if hc is None:
                return SqpResult(w, lam_g, lam_x, False, "non-finite Hessian", it)
            qp = self._qp(hc, gf, g, jg, w, *bounds)
            if qp is None:
                return SqpResult(w, lam_g, lam_x, False, f"QP failed: {self._qp_solver.status}", it)
            d, new_lam_g, new_lam_x = qp
            if abs(d).max() <= 1e-12 * (1.0 + abs(w).max()):
                lam_g, lam_x, stale = new_lam_g, new_lam_x, None
                continue  # no step: the next evaluation checks the KKT conditions
            nu, slope = self._slope(gf, d, new_lam_g, nu, l1)
            if feasible and -slope <= NOISE * max(1.0, abs(f)):
                return SqpResult(w, new_lam_g, new_lam_x, True, "converged (no resolvable decrease)", it)
            step = self._line_search(w, d, p, f + nu * l1, slope, nu, *bounds)
            if step is None:
                return self._stalled(w, lam_g, lam_x, feasible, stat, descended, it)
            (alpha, w), descended = step, True
            lam_g = (1 - alpha) * lam_g + alpha * new_lam_g
            lam_x = (1 - alpha) * lam_x + alpha * new_lam_x
            stale = hc if alpha == 1.0 else None
        if viol <= opt.tol_pr and (stat <= opt.tol_du_kink or descended):
            return SqpResult(w, lam_g, lam_x, True, f"maximum iterations (stationarity {stat:.1e})", opt.max_iter)
        return SqpResult(w, lam_g, lam_x, False, "maximum iterations", opt.max_iter)

    def _stalled(self, w, lam_g, lam_x, feasible, stat, descended, it) -> SqpResult:
        """A line search that found no Armijo step: at a kink or after descent a feasible iterate is taken
        (decisions D30, D50), anything else fails."""
        if feasible and stat <= self.options.tol_du_kink:
            return SqpResult(w, lam_g, lam_x, True, f"stalled at a kink (stationarity {stat:.1e})", it)
        if feasible and descended:
            return SqpResult(w, lam_g, lam_x, True, f"stalled after descent (stationarity {stat:.1e})", it)
        return SqpResult(w, lam_g, lam_x, False, "line search failed", it)
