"""The base estimator's Kalman filter against the textbook filter written out in full.

The reference below builds F, Q, H and R as dense matrices from the model in
``wbik.core.estimation.kalman``'s docstring and applies x ← F x + B a, P ← F P Fᵀ + Q, then
K = P Hᵀ (H P Hᵀ + R)⁻¹, x ← x + K (z − H x), P ← (I − K H) P. It keeps one leg-velocity row per
stance foot (variance σ_u² / c_i) where the filter fuses them into one (variance σ_u² / Σ c_i):
the same information, so the same posterior. The filter must agree with it to rounding for any
number of feet, trust pattern, missing heights and external measurements.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wbik.core.estimation import KalmanNoise, LegKalmanFilter
from wbik.core.estimation.kalman import MIN_TRUST


def reference_predict(x, P, dt, acc, trust, noise: KalmanNoise):
    N = len(x)
    F = np.eye(N)
    F[0:3, 3:6] = dt * np.eye(3)
    x = F @ x
    if acc is not None:
        x[0:3] += 0.5 * dt * dt * acc
        x[3:6] += dt * acc
    sa = noise.acceleration if acc is not None else noise.acceleration_missing
    feet = [(noise.foot_stance ** 2 + (1.0 - c) * noise.foot_swing ** 2) * dt for c in trust]
    Q = np.diag([noise.position_process ** 2 * dt] * 3 + [sa * sa * dt] * 3 + [f for f in feet for _ in range(3)])
    return x, F @ P @ F.T + Q


def reference_update(x, P, rel, leg_v, trust, heights, ext_p, ext_v, noise: KalmanNoise):
    N, n = len(x), len(trust)
    H, z, r = [], [], []

    def row(cols_values, value, var):
        h = np.zeros(N)
        for col, v in cols_values:
            h[col] = v
        H.append(h)
        z.append(value)
        r.append(var)

    for i in range(n):
        for a in range(3):
            row([(a, -1.0), (6 + 3 * i + a, 1.0)], rel[i, a], noise.kinematics ** 2)
    for i in range(n):
        if trust[i] > MIN_TRUST:
            for a in range(3):
                row([(3 + a, 1.0)], leg_v[i, a], noise.leg_velocity ** 2 / trust[i])
            if np.isfinite(heights[i]):
                row([(6 + 3 * i + 2, 1.0)], heights[i], noise.foot_height ** 2 / trust[i])
    for a in range(3):
        if ext_p is not None:
            row([(a, 1.0)], ext_p[a], noise.external_position ** 2)
        if ext_v is not None:
            row([(3 + a, 1.0)], ext_v[a], noise.external_velocity ** 2)
    H, z, R = np.array(H), np.array(z), np.diag(r)
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    x = x + K @ (z - H @ x)
    P = (np.eye(N) - K @ H) @ P
    return x, 0.5 * (P + P.T)


def _filter(n_feet: int, rng: np.random.Generator) -> LegKalmanFilter:
    f = LegKalmanFilter(n_feet)
    f.initialize(np.array([0.1, -0.2, 0.3]), np.array([0.2, 0.0, -0.1]), rng.normal(scale=0.3, size=(n_feet, 3)))
    return f


tick = st.tuples(
    st.floats(1e-4, 0.02),                                   # dt
    st.booleans(),                                           # an accelerometer
    st.lists(st.sampled_from([0.0, 5e-4, 0.3, 1.0]), min_size=4, max_size=4),   # trust per foot
    st.lists(st.booleans(), min_size=4, max_size=4),         # a height for that foot
    st.booleans(), st.booleans(),                            # external position / velocity
)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 4), st.lists(tick, min_size=1, max_size=25), st.integers(0, 2**31 - 1))
def test_predict_and_update_are_the_textbook_filter(n_feet, ticks, seed):
    rng = np.random.default_rng(seed)
    f = _filter(n_feet, rng)
    noise = f.noise
    for dt, has_acc, trust, has_h, ext_p, ext_v in ticks:
        c = np.array(trust[:n_feet])
        acc = rng.normal(size=3) + np.array([0.0, 0.0, 9.81]) if has_acc else None
        x, P = reference_predict(f.x.copy(), f.P.copy(), dt, acc, c, noise)
        f.predict(dt, acc, c)
        np.testing.assert_allclose(f.x, x, rtol=0, atol=1e-12 * (1 + np.abs(x).max()))
        np.testing.assert_allclose(f.P, P, rtol=0, atol=1e-12 * np.abs(P).max())
        rel = rng.normal(scale=0.3, size=(n_feet, 3))
        leg_v = rng.normal(scale=0.5, size=(n_feet, 3))
        heights = np.where(np.array(has_h[:n_feet]), rng.normal(scale=0.01, size=n_feet), np.nan)
        p = rng.normal(size=3) if ext_p else None
        v = rng.normal(size=3) if ext_v else None
        x, P = reference_update(f.x.copy(), f.P.copy(), rel, leg_v, c, heights, p, v, noise)
        f.update(rel, leg_v, c, heights, p, v)
        np.testing.assert_allclose(f.x, x, rtol=0, atol=1e-9 * (1 + np.abs(x).max()))
        np.testing.assert_allclose(f.P, P, rtol=0, atol=1e-9 * np.abs(P).max())
        assert np.array_equal(f.P, f.P.T), "the covariance must stay exactly symmetric"


def test_the_feet_pin_the_velocity_and_leave_the_horizontal_position_free():
    """What the filter computes, read as estimation: a second of stance ticks makes the velocity better
    known than one tick's fused leg velocity tells (σ_u / √n) and the height better than one foot's
    height row, while p_xy keeps the prior's uncertainty plus its random walk (unobservable)."""
    f = _filter(4, np.random.default_rng(1))
    noise, std0 = f.noise, f.position_std().copy()
    for _ in range(500):
        f.predict(0.002, np.array([0.0, 0.0, 9.81]), np.ones(4))
        f.update(np.zeros((4, 3)), np.zeros((4, 3)), np.ones(4), np.zeros(4))
    assert f.velocity_std().max() < noise.leg_velocity / np.sqrt(4)
    assert f.position_std()[2] < noise.foot_height            # the height: from the feet on the ground
    assert f.position_std()[:2].min() >= std0[:2].min()      # x, y: never better than at the start


def test_a_singular_innovation_is_refused_and_leaves_the_state_alone():
    """An innovation covariance that is not positive definite raises, state untouched."""
    f = LegKalmanFilter(2, KalmanNoise())
    f.initialize(np.zeros(3), np.zeros(3), np.zeros((2, 3)))
    f.P[:] = -np.eye(f.N)                 # no covariance can be negative: S is not positive definite
    x0, P0 = f.x.copy(), f.P.copy()
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        f.update(np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2), np.zeros(2))
    assert np.array_equal(f.x, x0) and np.array_equal(f.P, P0)


def test_arrays_of_any_layout_are_read_by_value():
    """Strided views, float32, Fortran-ordered and reversed arrays give what their float64 copies give."""
    rng = np.random.default_rng(6)
    a, b = _filter(4, np.random.default_rng(5)), _filter(4, np.random.default_rng(5))
    acc = (rng.normal(size=6) + 9.81)[::2]                     # a strided view
    trust = np.array([1.0, 0.0, 0.5, 1.0], dtype=np.float32)
    a.predict(0.002, acc, trust)
    b.predict(0.002, np.array(acc), trust.astype(float))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P)
    rel = rng.normal(scale=0.3, size=(4, 6))[:, ::2]           # a non-contiguous n × 3
    leg_v = np.asfortranarray(rng.normal(scale=0.5, size=(4, 3)))
    heights = np.array([0.01, np.nan, 0.0, -0.01])[::-1]      # reversed
    p = np.arange(6.0)[::2] * 0.01
    v = np.array([0.1, 0.0, 0.0], dtype=np.float32)
    a.update(rel, leg_v, trust, heights, p, v)
    b.update(np.array(rel), np.array(leg_v), trust.astype(float), np.array(heights), np.array(p), v.astype(float))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P)
