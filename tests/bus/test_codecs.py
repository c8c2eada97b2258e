"""Codec round trips within stated error bounds, and resampling at other times."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bus.codecs import CodecError, codec_by_id, codec_from_spec, codec_names
from tests.helpers import TORCH

pytestmark = TORCH  # nn:8 throughout

# Error bounds, relative to each state's range over the horizon (ptp) or, for
# formats whose rounding scales with magnitude, to its largest |value|:
F32_REL = 2.0**-23 * 4  # float32 rounding of values and of O(1)-conditioned products
F16_REL = 2.0**-11  # float16 half-ulp of offsets no larger than the range
CHEB_REL = 1e-5  # float32 coefficients of an exact polynomial fit, times |x|max
NN_REL = 5e-3  # nn:8 on cubic trajectories: measured worst 1.1e-3 over 300 random cases


def cubic_trajectory(draw_np, n, T, t0, coef, offset):
    t = t0 + T * np.arange(draw_np)
    s = np.linspace(-1.0, 1.0, draw_np)
    return t, np.vander(s, 4) @ coef + offset


trajectories = st.builds(
    lambda np_, n, T, t0, seed: (np_, n, T, t0, np.random.default_rng(seed)),
    st.integers(9, 60), st.integers(1, 8), st.floats(0.01, 1.0), st.floats(-1e3, 1e3),
    st.integers(0, 2**32 - 1),
)


def sample(draw):
    np_, n, T, t0, rng = draw
    coef = rng.normal(0, 10, (4, n))
    offset = rng.normal(0, 100, n)
    return cubic_trajectory(np_, n, T, t0, coef, offset)


def bound(spec: str, x: np.ndarray) -> np.ndarray:
    ptp = np.ptp(x, axis=0)
    big = np.max(np.abs(x), axis=0)
    return {
        "raw64": 0.0 * big,
        "raw32": F32_REL * big,
        "f16": F16_REL * ptp + 1e-12,
        "cheb:7": CHEB_REL * big,
        "cheb:3": CHEB_REL * big,
        "nn:8": NN_REL * ptp + F32_REL * big,
        "nnlm:8": NN_REL * ptp + F32_REL * big,
    }[spec]


@pytest.mark.parametrize("spec", ["raw64", "raw32", "f16", "cheb:3", "cheb:7", "nn:8", "nnlm:8"])
@settings(max_examples=40, deadline=None)
@given(draw=trajectories)
def test_round_trip_within_bound(spec, draw):
    t, x = sample(draw)
    codec = codec_from_spec(spec)
    payload = codec.encode(t, x)
    assert len(payload) == codec.payload_size(len(t), x.shape[1])
    got = codec.decode(payload, t, x.shape[1])(t)
    assert got.shape == x.shape
    assert np.all(np.abs(got - x) <= bound(spec, x))


@pytest.mark.parametrize("spec", ["cheb:3", "nn:8", "nnlm:8"])
def test_resampled_at_receiver_grid(spec):
    """A receiver with T=0.07, Np=30 evaluates a T=0.1, Np=40 plan at its own instants."""
    t = 5.0 + 0.1 * np.arange(40)
    truth = lambda tt: np.column_stack([2.0 * tt + 3.0, np.sin(0.3 * tt), 0.01 * tt**3])  # noqa: E731
    codec = codec_from_spec(spec)
    traj = codec.decode(codec.encode(t, truth(t)), t, 3)
    mine = 5.23 + 0.07 * np.arange(30)  # inside the sender's span [5.0, 8.9]
    err = np.abs(traj(mine) - truth(mine))
    scale = np.ptp(truth(t), axis=0)
    tol = {"cheb:3": 2e-3, "nn:8": NN_REL, "nnlm:8": NN_REL}[spec]  # sin(0.3 t) is not a cubic: cheb:3 truncation 1e-3
    assert np.all(err <= tol * scale)
    assert traj.t_start == pytest.approx(5.0) and traj.t_end == pytest.approx(8.9)


def test_linear_interpolation_between_samples():
    """raw codecs interpolate linearly: exact on a straight line at any time inside the span."""
    t = np.arange(10) * 0.1
    x = np.column_stack([3.0 * t - 1.0, -t])
    traj = codec_from_spec("raw64").decode(codec_from_spec("raw64").encode(t, x), t, 2)
    q = np.array([0.05, 0.333, 0.8999])
    np.testing.assert_allclose(traj(q), np.column_stack([3 * q - 1, -q]), atol=1e-12)


def test_f16_keeps_precision_far_from_origin():
    t = np.arange(40) * 0.1
    x = np.column_stack([1e5 + 2.0 * t, -3e4 + t])
    codec = codec_from_spec("f16")
    got = codec.decode(codec.encode(t, x), t, 2)(t)
    assert np.max(np.abs(got - x)) <= F16_REL * 8.0  # range of the offsets, not 1e5


def test_nn_warm_start_does_not_lose_accuracy():
    """Consecutive shifted plans, warm-started: each stays within the cold fit's bound."""
    codec = codec_from_spec("nn:8")
    T = 0.1
    full_t = T * np.arange(80)
    full_x = np.column_stack([np.cos(0.2 * full_t) * 10, np.sin(0.2 * full_t) * 10, 0.2 * full_t])
    for k in range(20):
        t, x = full_t[k : k + 40], full_x[k : k + 40]
        got = codec.decode(codec.encode(t, x), t, 3)(t)
        assert np.all(np.abs(got - x) <= NN_REL * np.ptp(x, axis=0))


def test_nnlm_sends_the_nn_network_and_never_fits_worse_than_its_start():
    """nnlm:8 and nn:8 share the network and payload layout; its LM steps only ever lower the fit's
    residual, so the trained fit is at least as good as the untrained basis (iterations = 0)."""
    from bus.codecs.nn import NNLMCodec, _projected_residuals, initial_hidden, train_hidden_lm

    t = 0.1 * np.arange(30)
    x = np.column_stack([10 * np.cos(0.4 * t), 10 * np.sin(0.4 * t), 0.4 * t, np.sin(2 * t)])
    lm, nn = codec_from_spec("nnlm:8"), codec_from_spec("nn:8")
    assert lm.layout(30, 4) == nn.layout(30, 4) and lm.codec_id != nn.codec_id
    s = 2 * t / t[-1] - 1
    xn = (x - x.mean(0)) / (np.ptp(x, 0) / 2)
    a0, b0 = initial_hidden(8)
    start = _projected_residuals(np.concatenate([a0, b0])[None], s, xn)[0]
    a, b = train_hidden_lm(s, xn, a0, b0, iterations=6)
    end = _projected_residuals(np.concatenate([a, b])[None], s, xn)[0]
    assert end @ end < start @ start
    cold = NNLMCodec(8, iterations=0)
    err = lambda c: np.max(np.abs(c.decode(c.encode(t, x), t, 4)(t) - x))  # noqa: E731
    assert err(NNLMCodec(8, iterations=6)) <= err(cold) * 1.05


def test_bad_input_and_specs_raise_codec_error():
    with pytest.raises(CodecError, match="unknown 'zip'"):
        codec_from_spec("zip")
    with pytest.raises(CodecError, match="must be an integer"):
        codec_from_spec("cheb:x")
    with pytest.raises(CodecError, match="parameter must be in"):
        codec_from_spec("nn:0")
    with pytest.raises(CodecError, match="strictly increasing"):
        codec_from_spec("raw64").encode([0.0, 0.0], np.zeros((2, 1)))
    with pytest.raises(CodecError, match="finite"):
        codec_from_spec("raw64").encode([0.0, 1.0], np.array([[0.0], [np.nan]]))
    with pytest.raises(CodecError, match="at least 8 samples"):
        codec_from_spec("cheb:7").encode(np.arange(5.0), np.zeros((5, 1)))
    with pytest.raises(CodecError, match="out of range"):
        codec_from_spec("f16").encode([0.0, 1.0], np.array([[0.0], [1e6]]))
    with pytest.raises(CodecError, match="unknown codec id"):
        codec_by_id(99, 0)


def test_registry_ids_unique_and_round_trip():
    ids = set()
    for name in codec_names():
        c = codec_from_spec(name)
        ids.add(c.codec_id)
        assert codec_by_id(c.codec_id, c.param).spec == c.spec
    assert len(ids) == len(codec_names())


@pytest.mark.parametrize("xi_N", [0.0, 1e-4, 5e-2])
def test_guard_sends_within_xi_n_and_counts_escalations(xi_N):
    """A trajectory that bends hard within the horizon (nn:8 errs by ~0.1 on it): every packet sent,
    as a receiver decodes it, is within xi_N; each escalated packet is counted by the codec sent."""
    from bus.codecs.guard import CodecGuard, ladder, position_error

    t = 0.1 * np.arange(21)
    x = np.column_stack([30 * np.cos(t), 30 * np.sin(3 * t), t, 0 * t, 0 * t, 0 * t]) + [120.0, -40.0, 0, 0, 0, 0]
    guard = CodecGuard("nn:8", xi_N)
    for k in range(3):
        sent = guard.encode(t + k, x)
        assert sent.error <= xi_N
        assert position_error(sent.codec, sent.payload, t + k, x, (0, 1)) == sent.error  # what a receiver gets
    assert guard.max_error <= xi_N
    escalated = sum(guard.escalations.values())
    base_error = position_error(guard.rungs[0], guard.rungs[0].encode(t, x), t, x, (0, 1))
    assert (escalated > 0) == (base_error > xi_N)  # escalates exactly when the configured codec would not do
    if xi_N == 0.0:
        assert guard.escalations == {"raw64": 3}  # only the exact rung meets a zero bound
    assert [c.spec for c in ladder("nn:8")] == ["nn:8", "f16", "raw32", "raw64"]
    assert [c.spec for c in ladder("f16")] == ["f16", "raw32", "raw64"]


# nnlm's four segments are one float32 run, read and checked as one; f16's are a float64 and a float16 run
@pytest.mark.parametrize(("spec", "segment"), [("nnlm:4", 0), ("nnlm:4", 3), ("f16", 0), ("f16", 1)])
def test_a_non_finite_number_in_any_segment_is_refused(spec, segment):
    c = codec_from_spec(spec)
    t = np.linspace(0.0, 2.0, 11)
    payload = bytearray(c.encode(t, np.stack([t, t**2], axis=1)))
    layout = c.layout(11, 2)
    offset = sum(np.dtype(dt).itemsize * count for dt, count in layout[:segment])
    inf = np.array(np.inf, dtype=layout[segment][0]).tobytes()
    payload[offset:offset + len(inf)] = inf
    with pytest.raises(CodecError, match="non-finite"):
        c.decode(bytes(payload), t, 2)


def test_lm_solves_are_numpys_and_a_start_that_is_not_finite_comes_back_unchanged():
    """nnlm calls np.linalg.solve's gufuncs directly: the same answers, bit for bit. A warm start whose
    fit is not finite (an overflowed weight) is never stepped from, and nothing raises or warns."""
    import warnings

    from bus.codecs.nn import _SOLVE, _SOLVE1, initial_hidden, train_hidden_lm

    rng = np.random.default_rng(3)
    a, b, v = rng.normal(size=(5, 9, 9)), rng.normal(size=(5, 9, 6)), rng.normal(size=9)
    assert np.array_equal(_SOLVE(a, b, signature="dd->d"), np.linalg.solve(a, b))
    assert np.array_equal(_SOLVE1(a[0], v, signature="dd->d"), np.linalg.solve(a[0], v))
    s = np.linspace(-1.0, 1.0, 21)
    xn = np.stack([s, s**2], axis=1)
    a0, b0 = initial_hidden(4)
    a0[1] = np.inf  # inf * s at s = 0: NaN features
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a1, b1 = train_hidden_lm(s, xn, a0, b0, iterations=2)
    assert np.array_equal(a1, a0) and np.array_equal(b1, b0)


def test_a_payload_is_checked_against_its_own_layout_whatever_was_checked_before():
    """A layout's runs are worked out once per (codec, parameter, np, n): a payload accepted for its
    own plan shape and parameter is still refused under another, and sizes follow the closed forms."""
    t = np.linspace(0.0, 2.0, 11)
    x = np.stack([t, t**2], axis=1)
    f16, nn4, nn5 = codec_from_spec("f16"), codec_from_spec("nnlm:4"), codec_from_spec("nnlm:5")
    p16, p4 = f16.encode(t, x), nn4.encode(t, x)
    for _ in range(2):
        assert [p.size for p in f16.check_payload(p16, 11, 2)] == [2, 10 * 2]
        assert [p.size for p in nn4.check_payload(p4, 11, 2)] == [4, 4, 2 * 4, 2]
        for codec, payload, np_, n in ((f16, p16, 10, 2), (f16, p16, 11, 3), (nn5, p4, 11, 2), (nn4, p4, 11, 3)):
            with pytest.raises(CodecError, match="expected"):
                codec.check_payload(payload, np_, n)
    assert f16.payload_size(10, 2) == 8 * 2 + 2 * 9 * 2
    assert nn5.payload_size(11, 3) == 4 * (5 * (3 + 2) + 3)  # q = H (n + 2) + n float32 [5.19]
