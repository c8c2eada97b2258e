"""Buffered: a CasADi Function through its buffer API gives the Function's own numbers, bit for bit, in
its shapes, densifies structurally sparse results, and refuses what it cannot bind (a sparse input)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from agents.buffered import Buffered
from agents.models.auv import auv


def test_the_auvs_output_and_mapped_step_are_the_functions_own():
    model = auv()
    rng = np.random.default_rng(7)
    out, step = Buffered(model.output), Buffered(model.f.map(3))
    for _ in range(20):
        x, u = rng.normal(size=model.n), rng.normal(size=model.m)
        assert np.array_equal(out(x, u)[0], np.asarray(model.output(x, u)))
        X, U = rng.normal(size=(model.n, 3)), rng.normal(size=(model.m, 3))  # matrices: column-major
        assert np.array_equal(step(X, U)[0], np.asarray(model.f.map(3)(X, U)))


def test_a_structural_zero_is_densified_and_a_sparse_input_refused():
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.vertcat(x[0] * x[1], ca.SX(1, 1))])  # the second result is a structural zero
    assert not f.sparsity_out(0).is_dense()
    np.testing.assert_array_equal(Buffered(f)(np.array([2.0, 3.0]))[0].ravel(), [6.0, 0.0])
    s = ca.SX.sym("s", ca.Sparsity.diag(2))
    with pytest.raises(ValueError, match="sparse input"):
        Buffered(ca.Function("g", [s], [ca.trace(s)]))
