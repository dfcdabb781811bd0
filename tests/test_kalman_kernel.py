"""The compiled predict and update of the estimator's Kalman filter against the numpy path they replace.

The kernel (wbik/core/kernel/kalman.c) must give the prediction to the bit and the update to
rounding, for any number of feet, trust pattern, missing heights and external measurements, and
must refuse arrays it cannot read rather than compute with them.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wbik.core import kernel
from wbik.core.estimation import KalmanNoise, LegKalmanFilter


def test_the_kalman_kernel_is_built():
    """`make test` runs on the built package: a kernel that failed to compile must not pass unseen."""
    assert kernel.kalman is not None, kernel.WHY_NOT
    assert LegKalmanFilter(4)._k is kernel.kalman
    assert LegKalmanFilter(4, native=False)._k is None


def _pair(n_feet: int, rng: np.random.Generator) -> tuple[LegKalmanFilter, LegKalmanFilter]:
    a, b = LegKalmanFilter(n_feet), LegKalmanFilter(n_feet, native=False)
    feet = rng.normal(scale=0.3, size=(n_feet, 3))
    for f in (a, b):
        f.initialize(np.array([0.1, -0.2, 0.3]), np.array([0.2, 0.0, -0.1]), feet)
    return a, b


def _same_state(a: LegKalmanFilter, b: LegKalmanFilter) -> None:
    b.x[:] = a.x
    b.P[:] = a.P


tick = st.tuples(
    st.floats(1e-4, 0.02),                                   # dt
    st.booleans(),                                           # an accelerometer
    st.lists(st.sampled_from([0.0, 5e-4, 0.3, 1.0]), min_size=4, max_size=4),   # trust per foot
    st.lists(st.booleans(), min_size=4, max_size=4),         # a height for that foot
    st.booleans(), st.booleans(),                            # external position / velocity
)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 4), st.lists(tick, min_size=1, max_size=25), st.integers(0, 2**31 - 1))
def test_predict_to_the_bit_and_update_to_rounding(n_feet, ticks, seed):
    rng = np.random.default_rng(seed)
    a, b = _pair(n_feet, rng)
    for dt, has_acc, trust, has_h, ext_p, ext_v in ticks:
        c = np.array(trust[:n_feet])
        acc = rng.normal(size=3) + np.array([0.0, 0.0, 9.81]) if has_acc else None
        _same_state(a, b)
        a.predict(dt, acc, c)
        b.predict(dt, acc, c)
        assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P)
        rel = rng.normal(scale=0.3, size=(n_feet, 3))
        leg_v = rng.normal(scale=0.5, size=(n_feet, 3))
        heights = np.where(np.array(has_h[:n_feet]), rng.normal(scale=0.01, size=n_feet), np.nan)
        p = rng.normal(size=3) if ext_p else None
        v = rng.normal(size=3) if ext_v else None
        _same_state(a, b)
        a.update(rel, leg_v, c, heights, p, v)
        b.update(rel, leg_v, c, heights, p, v)
        scale = np.abs(b.P).max()
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12 * (1 + np.abs(b.x).max()))
        np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-12 * scale)
        assert np.array_equal(a.P, a.P.T), "the kernel's covariance must stay exactly symmetric"


def test_a_singular_innovation_is_refused_and_leaves_the_state_alone():
    """An innovation covariance that is not positive definite raises on both paths, state untouched."""
    noise = KalmanNoise()
    for native in (True, False):
        f = LegKalmanFilter(2, noise, native=native)
        f.initialize(np.zeros(3), np.zeros(3), np.zeros((2, 3)))
        f.P[:] = -np.eye(f.N)                 # no covariance can be negative: S is not positive definite
        x0, P0 = f.x.copy(), f.P.copy()
        with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
            f.update(np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2), np.zeros(2))
        assert np.array_equal(f.x, x0) and np.array_equal(f.P, P0)


def test_the_kernel_refuses_arrays_it_cannot_read():
    k = kernel.kalman
    N = 18
    x, P, q, trust = np.zeros(N), np.eye(N), np.zeros(N), np.zeros(4)
    k.predict(x, P, 0.002, None, q, 0.1, trust)                       # the right arrays: accepted
    with pytest.raises(TypeError, match="float64"):
        k.predict(x.astype(np.float32), P, 0.002, None, q, 0.1, trust)
    with pytest.raises(ValueError, match="C-contiguous"):   # numpy refuses the buffer itself
        k.predict(x, np.asfortranarray(P + np.triu(np.ones((N, N)), 1)), 0.002, None, q, 0.1, trust)
    with pytest.raises(ValueError, match="N = 6 \\+ 3n"):
        k.predict(x, P, 0.002, None, q, 0.1, np.zeros(3))
    with pytest.raises(ValueError):
        k.predict(x, P, 0.002, np.zeros(2), q, 0.1, trust)
    ro = x.copy()
    ro.flags.writeable = False
    with pytest.raises((TypeError, BufferError, ValueError)):
        k.predict(ro, P, 0.002, None, q, 0.1, trust)
    n = 4
    rel, lv, c, h = np.zeros((n, 3)), np.zeros((n, 3)), np.ones(n), np.zeros(n)
    var = (1e-4, 1e-2, 1e-4, 1e-4, 1e-4, 1e-3)
    assert k.update(x, P, rel, lv, c, h, None, np.zeros(3), *var) == 0
    with pytest.raises(TypeError, match="float64"):
        k.update(x, P, rel, lv, c.astype(np.int64), h, None, None, *var)
    with pytest.raises(ValueError, match="N = 6 \\+ 3n"):
        k.update(x, P, rel[:3], lv[:3], c[:3], h[:3], None, None, *var)
    with pytest.raises(ValueError, match="external"):
        k.update(x, P, rel, lv, c, h, np.zeros(2), None, *var)
    with pytest.raises(TypeError):
        k.update(x, P, rel, lv, c, h, None, None, *var[:5])


def test_external_measurements_that_are_views_reach_the_kernel():
    """A measurement's external position may be any float array (a strided view): both paths take it."""
    a, b = _pair(4, np.random.default_rng(3))
    p = np.arange(6.0)[::2] * 0.01
    v = np.array([0.1, 0.0, 0.0], dtype=np.float32)
    args = (np.full((4, 3), 0.1), np.zeros((4, 3)), np.ones(4), np.zeros(4), p, v)
    a.update(*args)
    b.update(*args)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)


def test_arrays_of_any_layout_reach_the_kernel():
    """Strided views, float32 and reversed arrays are read by value on both paths (the kernel gets copies)."""
    a, b = _pair(4, np.random.default_rng(5))
    rng = np.random.default_rng(6)
    acc = (rng.normal(size=6) + 9.81)[::2]                     # a strided view
    trust = np.array([1.0, 0.0, 0.5, 1.0], dtype=np.float32)
    for f in (a, b):
        f.predict(0.002, acc, trust)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P)
    rel = rng.normal(scale=0.3, size=(4, 6))[:, ::2]           # a non-contiguous n × 3
    leg_v = np.asfortranarray(rng.normal(scale=0.5, size=(4, 3)))
    heights = np.array([0.01, np.nan, 0.0, -0.01])[::-1]      # reversed
    for f in (a, b):
        f.update(rel, leg_v, trust, heights)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-12 * np.abs(b.P).max())
