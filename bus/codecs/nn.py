"""nn: the method's codec, a time-to-state network with H tanh units [5.19]-[5.20].

    x(s) = W tanh(a s + b) + c,   s = time scaled to [-1, 1]

The payload is the network's weights and biases (a, b in R^H, W in R^{n x H},
c in R^n, float32), q = H (n + 2) + n numbers. The receiver evaluates the net
at its own sample times; decoding is numpy only.

Encoding trains the hidden layer (a, b) with torch L-BFGS under a fixed
iteration budget, warm-started from the previous packet's hidden weights, and
solves the output layer (W, c) in closed form at every step (variable
projection): for fixed hidden weights the fit is a linear least-squares
problem, so only 2H parameters are left to the gradient method. A cold L-BFGS
fit of every weight took about 270 ms; this takes a few milliseconds (see
benchmarks/results/codecs.json and docs/decisions.md).
"""

from __future__ import annotations

import functools

import numpy as np

from bus.codecs.base import Codec, Trajectory, check_input, unit_time

# Ridge on the output-layer normal equations: keeps them solvable when two
# hidden units become collinear; small against the O(1) scaled data.
RIDGE = 1e-9
# L-BFGS iterations per packet. Measured (n=6, np=40, H=8, warm-started on
# consecutive plans, 2 cores): 0 -> 4.8e-3 max position error in 0.08 ms,
# 8 -> 2.2e-3 in 4.9 ms, 20 -> 1.3e-3 in 12.4 ms; each costs about 0.6 ms,
# so 8 keeps the encode well inside a 0.1 s sampling period.
DEFAULT_ITERATIONS = 8
# Initial slope of the hidden units: with centres spread over [-1, 1] the
# transitions overlap, so the cold basis already spans smooth curves.
INITIAL_SLOPE = 2.5


def initial_hidden(h: int) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic cold start: H units with centres spread evenly over [-1, 1]."""
    centres = np.linspace(-1.0, 1.0, h) if h > 1 else np.zeros(1)
    a = np.full(h, INITIAL_SLOPE)
    a[1::2] *= -1.0  # alternate orientation so the basis is not all increasing
    return a, -a * centres


def _features(s: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.tanh(s.ravel()[:, None] * a + b)  # np.outer's product without its wrapper (a decode's every evaluation)


def output_layer(s, xn, a, b) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares output layer for fixed hidden weights: returns W (n, H), c (n)."""
    phi = np.ones((s.size, a.size + 1))
    phi[:, :-1] = _features(s, a, b)
    sol = _SOLVE(phi.T @ phi + _ridge(a.size + 1), phi.T @ xn, signature="dd->d")  # np.linalg.solve's own
    return sol[:-1].T, sol[-1]


def train_hidden(s, xn, a, b, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Variable-projection L-BFGS on the hidden weights (torch, float64)."""
    import torch  # only the encoding side of the nn codec needs torch

    torch.set_num_threads(1)  # tiny tensors: threads only add overhead, and agents are many
    h = a.size
    S = torch.as_tensor(s, dtype=torch.float64)[:, None]
    X = torch.as_tensor(xn, dtype=torch.float64)
    ones = torch.ones((s.size, 1), dtype=torch.float64)
    ridge = RIDGE * torch.eye(h + 1, dtype=torch.float64)
    p = torch.tensor(np.concatenate([a, b]), dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS(
        [p], lr=1.0, max_iter=iterations, line_search_fn="strong_wolfe",
        tolerance_grad=1e-12, tolerance_change=1e-15, history_size=10,
    )

    def closure():
        opt.zero_grad()
        phi = torch.cat([torch.tanh(S * p[:h] + p[h:]), ones], dim=1)
        w = torch.linalg.solve(phi.T @ phi + ridge, phi.T @ X)
        loss = torch.mean((phi @ w - X) ** 2)
        loss.backward()
        return loss

    start = p.detach().clone()
    opt.step(closure)
    q = p.detach().numpy()
    if not np.all(np.isfinite(q)):  # a diverged line search keeps the start
        q = start.numpy()
    return q[:h].copy(), q[h:].copy()


# np.linalg.solve's own gufuncs, called without its per-call checks and error-state context, which cost
# two thirds of a small fit's solve (decisions D75); same LAPACK routine, same bits. A singular system
# gives NaN where np.linalg.solve raises: a residual that is not finite rejects the LM step that made it.
_SOLVE, _SOLVE1 = np.linalg._umath_linalg.solve, np.linalg._umath_linalg.solve1


def _projected_residuals(P: np.ndarray, s: np.ndarray, xn: np.ndarray) -> np.ndarray:
    """The fit's residuals, one row per set of hidden weights P[i] = (a, b), each with its output
    layer solved: batched, so the Jacobian's 2H + 1 fits cost one numpy call, not 2H + 1."""
    h = P.shape[1] // 2
    phi = np.ones((P.shape[0], s.size, h + 1))
    phi[:, :, :h] = np.tanh(s[None, :, None] * P[:, None, :h] + P[:, None, h:])
    phit = phi.transpose(0, 2, 1)
    sol = _SOLVE(phit @ phi + _ridge(h + 1), phit @ xn, signature="dd->d")
    r = phi @ sol
    r -= xn
    return r.reshape(P.shape[0], -1)


@functools.cache
def _ridge(k: int) -> np.ndarray:  # built once per size: np.eye cost a tenth of a small fit
    return RIDGE * np.eye(k)


# Levenberg-Marquardt damping: start, bounds, and the factors of a rejected / accepted step.
LM_DAMPING = (1e-3, 1e-12, 1e8, 4.0, 1 / 3)
FD_STEP = 1e-7  # forward differences of the projected residual (O(1) weights, float64)
# LM steps per packet. Measured on NMPC plans (benchmarks/results/codecs.json, H = 8): 2 steps
# match nn:8's position error at np = 40 and beat it at np = 20 in a quarter of its time; more
# steps fit the velocity kink at Nc better and the positions worse.
LM_ITERATIONS = 2


def train_hidden_lm(s, xn, a, b, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Variable-projection Levenberg-Marquardt on the hidden weights, numpy only: the same
    problem as train_hidden, without torch in the process. Never returns a worse fit."""
    with np.errstate(all="ignore"):  # once: a NaN or inf is caught where it matters, as a fit not finite
        p = _train_lm(s, xn, np.concatenate([a, b]).astype(float), iterations)
    h = a.size
    return p[:h].copy(), p[h:].copy()


def _train_lm(s, xn, p, iterations: int) -> np.ndarray:
    lam, lam_min, lam_max, up, down = LM_DAMPING
    r = _projected_residuals(p[None], s, xn)[0]
    cost = r @ r
    eye = np.eye(p.size)
    for _ in range(iterations):
        J = ((_projected_residuals(p + FD_STEP * eye, s, xn) - r) / FD_STEP).T
        A, minus_g = J.T @ J, -(J.T @ r)
        scaling = np.diag(np.diag(A)) + 1e-12 * eye
        while lam <= lam_max:
            trial = p + _SOLVE1(A + lam * scaling, minus_g, signature="dd->d")
            r_new = _projected_residuals(trial[None], s, xn)[0]
            cost_new = r_new @ r_new
            if cost_new < cost and np.isfinite(r_new).all():
                p, r, cost = trial, r_new, cost_new
                lam = max(lam * down, lam_min)
                break
            lam *= up
        else:
            break  # no step decreases the fit: a (local) minimum
    return p


class NNCodec(Codec):
    name = "nn"
    codec_id = 4
    default_param = 8
    param_range = (1, 256)
    train = staticmethod(train_hidden)  # torch L-BFGS, as the method
    weigh_by_range = False  # train on every state scaled to [-1, 1] alike

    def __init__(self, param: int, iterations: int = DEFAULT_ITERATIONS):
        super().__init__(param)
        self.iterations = iterations
        self._warm: tuple[np.ndarray, np.ndarray] | None = None

    def layout(self, np_, n):
        h = self.param
        return [("<f4", h), ("<f4", h), ("<f4", n * h), ("<f4", n)]

    def encode(self, times, states):
        t, x = check_input(times, states)
        s = unit_time(t, t[0], t[-1])
        mu = x.mean(axis=0)
        scale = np.maximum(np.ptp(x, axis=0) / 2.0, 1e-9)
        xn = (x - mu) / scale
        a, b = self._warm if self._warm is not None else initial_hidden(self.param)
        if self.iterations > 0:
            # weighed by range, the fit is in the states' own units: positions, which move most, count most
            target = xn * (scale / scale.max()) if self.weigh_by_range else xn
            a, b = self.train(s, target, a, b, self.iterations)
        # The receiver sees float32 hidden weights: fit the output layer to those.
        a, b = a.astype(np.float32).astype(float), b.astype(np.float32).astype(float)
        w, c = output_layer(s, xn, a, b)
        self._warm = (a, b)
        return self.pack(t.size, x.shape[1], a, b, w * scale[:, None], mu + scale * c)

    def _decode(self, parts, times, n):
        a, b, w, c = parts
        w = w.reshape(n, self.param)
        t0, t1 = times[0], times[-1]

        def fn(t):
            return _features(unit_time(t, t0, t1), a, b) @ w.T + c

        return Trajectory(fn, t0, t1, n)


class NNLMCodec(NNCodec):
    """The same network and payload, trained by numpy Levenberg-Marquardt (train_hidden_lm) on
    the states in their own units: an nn agent without torch's 2.8 s import and 270 MB
    (docs/decisions.md D19)."""

    name = "nnlm"
    codec_id = 5
    train = staticmethod(train_hidden_lm)
    weigh_by_range = True

    def __init__(self, param: int, iterations: int = LM_ITERATIONS):
        super().__init__(param, iterations)
