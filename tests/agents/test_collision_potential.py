"""Collision potential [5.24]-[5.28]: weights, exact definition, smooth surrogate."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.ocp.collision_potential import (
    MEAN_FLOOR,
    exact_distances,
    exact_potential,
    filter_weight,
    separation_penalty,
    smooth_potential,
    speed_excess,
    weighted_mean_distance,
)
from agents.ocp.problem import CollisionSpec


@settings(max_examples=200, deadline=None)
@given(d1=st.floats(0, 50), gap=st.floats(1e-6, 50), r=st.floats(0.01, 0.999), r_min=st.floats(1.0, 50))
def test_filter_weights_strictly_decreasing_and_bounded(d1, gap, r, r_min):
    # (distances within 100 R_min: beyond, r^(d/R_min) may underflow; Phi uses relative weights)
    spec = CollisionSpec(r_min=r_min, filter_constant=r, lambda_max=2.0)
    w1, w2 = filter_weight(np.array([d1, d1 + gap]), spec)
    assert w1 > w2 > 0
    assert w1 <= spec.lambda_max


def test_potential_far_away_has_no_underflow():
    spec = CollisionSpec(r_min=1.0, filter_constant=0.01)
    p_i = np.zeros((3, 2))
    p_j = np.array([[0.5, 0.0], [5e3, 0.0], [1e4, 0.0]])
    assert np.isfinite(exact_potential(p_i, p_j, np.zeros(3), spec))
    smooth = ca.Function("phi", [], [smooth_potential(ca.DM(p_i), ca.DM(p_j), ca.DM(np.zeros(3)), spec)])()["o0"]
    assert np.isfinite(float(smooth))


def test_exact_potential_closed_form():
    """Two samples: d = (1, 3), r = 0.5, R_min = 2: Phi = (l1 + l2) R / (l1 d1 + l2 d2)."""
    spec = CollisionSpec(r_min=2.0, filter_constant=0.5)
    p_i = np.array([[0.0, 0.0], [0.0, 0.0]])
    p_j = np.array([[1.0, 0.0], [0.0, 3.0]])
    l1, l2 = 0.5 ** (1 / 2), 0.5 ** (3 / 2)
    expected = (l1 + l2) * 2.0 / (l1 * 1 + l2 * 3)
    assert exact_potential(p_i, p_j, np.zeros(2), spec) == pytest.approx(expected, rel=1e-12)
    assert weighted_mean_distance(p_i, p_j, np.zeros(2), spec) == pytest.approx(2.0 / expected)
    # Radii shrink the distance [5.24] and never below zero.
    np.testing.assert_allclose(exact_distances(p_i, p_j, np.array([0.5, 5.0])), [0.5, 0.0])
    # No collision course: every d_k >= R_min gives Phi = 0 [5.25].
    assert exact_potential(p_i, 10 * p_j + 5, np.zeros(2), spec) == 0.0


@pytest.mark.parametrize("d,inside", [(4.0, 2.5 - 0.25), (6.25, 0.25**2 / (2 * 0.5)), (7.0, 0.0), (20.0, 0.0)])
def test_separation_penalty_closed_form(d, inside):
    """A neighbour d away at step 1 (and 1 m at the measured step 0, which no decision moves),
    radii 0.5, R_min 5, margin 1, beta 2: the hinge of r_min + margin - (d - rho), its corner
    rounded over 1 / beta = 0.5 m (x^2 / 1 below it, x - 0.25 above), exactly 0 outside."""
    spec = CollisionSpec(r_min=5.0, sharpness=2.0, separation_margin=1.0)
    p_i = np.zeros((2, 2))
    p_j = np.array([[1.0, 0.0], [0.0, d]])
    rho = np.full(2, 0.5)
    value = float(ca.Function("sep", [], [separation_penalty(ca.DM(p_i), ca.DM(p_j), ca.DM(rho), spec)])()["o0"])
    assert value == pytest.approx(inside, rel=1e-6, abs=1e-12)


def test_potential_is_weak_where_the_separation_penalty_is_not():
    """A plan that meets the neighbour at one step of 21 and is 20 m off at the others: the
    potential, R_min over a near-uniform mean distance, stays about 0.26; the separation
    penalty pays the full 6 m of that one step, less its rounded corner's 1 / (2 beta) (decisions D49)."""
    spec = CollisionSpec(r_min=5.0)
    p_i = np.zeros((21, 2))
    p_j = np.tile([20.0, 0.0], (21, 1))
    p_j[10] = 0.0
    rho = np.zeros(21)
    assert exact_potential(p_i, p_j, rho, spec) < 0.3
    value = float(ca.Function("sep", [], [separation_penalty(ca.DM(p_i), ca.DM(p_j), ca.DM(rho), spec)])()["o0"])
    assert value == pytest.approx(6.0 - 0.25, abs=0.01)


def test_smooth_potential_converges_to_exact():
    """Agreement between the surrogate and the definition as the sharpness grows."""
    rng = np.random.default_rng(3)
    K = 21
    p_i = np.cumsum(rng.normal(0, 0.5, (K, 2)), axis=0)
    p_j = p_i + np.column_stack([np.linspace(6, 1.5, K), np.linspace(-2, 1, K)])
    rho = np.full(K, 0.3)
    exact = exact_potential(p_i, p_j, rho, CollisionSpec(r_min=5.0))
    errs = []
    for beta in (1.0, 2.0, 8.0, 32.0):
        spec = CollisionSpec(r_min=5.0, sharpness=beta)
        smooth = float(ca.Function("phi", [], [smooth_potential(ca.DM(p_i), ca.DM(p_j), ca.DM(rho), spec)])()["o0"])
        errs.append(abs(smooth - exact) / exact)
    # What remains at high sharpness is the floor added to the mean distance, MEAN_FLOOR R_min / mean.
    floor = MEAN_FLOOR * 5.0 / weighted_mean_distance(p_i, p_j, rho, CollisionSpec(r_min=5.0))
    assert errs[-1] == pytest.approx(floor, rel=1e-2)
    assert all(a >= b for a, b in zip(errs, errs[1:], strict=False)) and errs[0] > 2 * errs[-1]


@pytest.mark.parametrize("kwargs,match", [({"r_min": 0}, "r_min"), ({"filter_constant": 1.0}, "filter_constant"),
                                          ({"sharpness": -1}, "sharpness"), ({"mode": "sum"}, "sum")])
def test_spec_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CollisionSpec(**{"r_min": 5.0, **kwargs})


def test_speed_excess_closed_form():
    """Speeds (9, 3, 6.5) against a bound of 5: the squared excess after the measured step, 1.5^2;
    the step-0 speed of 9 is the measured state's, and 3 is within the bound (decisions D80)."""
    v = np.array([[9.0, 0.0], [0.0, 3.0], [3.9, 5.2]])
    value = float(ca.Function("speed", [], [speed_excess(ca.DM(v), 5.0)])()["o0"])
    assert value == pytest.approx(1.5**2, rel=1e-6)
