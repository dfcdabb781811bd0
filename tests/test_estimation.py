"""The base state estimator against synthetic truth: a Go1 walk planned by the open-loop walking
controller, its IMU and joint sensors synthesised by finite differences (tests/walk_truth.py).

Figures quoted in the docstrings were measured on the runs below (500 Hz, seeded noise); the
bounds leave margins of about 2–5× on them (10× and more on the noise-free runs, which measure
only the finite-difference truth).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from walk_truth import SensorNoise, measurements, run_estimator, walk_truth
from wbik.core import load_robot
from wbik.core.estimation import (
    BaseEstimate,
    BaseEstimator,
    ContactTrust,
    EstimatorOptions,
    MissingMeasurementError,
    planned_progress,
    stance_progress,
)
from wbik.core.measurement import Measurement
from wbik.core.walking import BaseCommand, FlatTerrain, SlopeTerrain, WalkingController
from wbik.core.walking.gait import gait_named

GO1 = load_robot("go1")
# The synthetic truth is the walking controller's plan, whose stance foot frames (the foot spheres'
# centres) stand still one foot radius above the ground: the estimator is told so.
SYNTHETIC = EstimatorOptions(foot_height_offset=GO1.foot_radius)

DT = 0.002
# A rough robot: encoders to 2 mrad, joint velocities to 0.1 rad/s, a gyro with 0.02 rad/s noise and
# 0.01 rad/s bias, an accelerometer with 0.3 m/s² noise and 0.2 m/s² bias, a 3 mrad jittery attitude.
NOISY = SensorNoise(joint_position=0.002, joint_velocity=0.1, gyro=0.02, accel=0.3, attitude=0.003,
                    gyro_bias=(0.01, -0.01, 0.005), accel_bias=(0.2, -0.1, 0.1))


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


@pytest.fixture(scope="module")
def trot(go1):
    """6 s of trotting at vx = 0.4 m/s while turning at 0.3 rad/s (2.27 m of path)."""
    return walk_truth(go1, 6.0, DT, lambda t: BaseCommand(0.4, 0.0, 0.3) if t > 0.2 else BaseCommand())


def errors(truth, P, V):
    """Velocity error (K × 3) and position error with the start aligned in x, y (the free origin)."""
    ev = V - truth.v
    off = truth.p[0] - P[0]
    off[2] = 0.0
    return ev, P + off - truth.p


def rms(x):
    return np.sqrt((x ** 2).mean(axis=0))


def test_trot_noise_free_tracks_the_truth(go1, trot):
    """Noise-free sensors: velocity error 3e-5 m/s rms (0.9 mm/s at the start of the motion), position
    drift 1e-5 m over the walk: the filter's model and conventions match the kinematics exactly."""
    est = BaseEstimator(go1, SYNTHETIC)
    P, V, E = run_estimator(est, trot, measurements(trot), FlatTerrain())
    ev, ep = errors(trot, P, V)
    assert rms(ev).max() < 5e-4
    assert np.abs(ev).max() < 0.01
    assert np.linalg.norm(ep, axis=1).max() < 5e-4
    assert abs(P[0, 2] - trot.p[0, 2]) < 1e-4          # the height starts right from the stance feet
    # the planned trot is what the estimator used: two feet at a time, ramps at touch-down and lift-off
    trust = np.array([e.contact_trust for e in E])
    assert np.all(trust[~trot.contacts] == 0.0)
    assert 0.0 < trust[trot.contacts].min() < 0.2 and trust.max() == 1.0
    np.testing.assert_allclose(E[-1].quat_xyzw,
                               pin.Quaternion(trot.R[-1]).coeffs() * np.sign(pin.Quaternion(trot.R[-1]).w), atol=1e-9)


def test_trot_with_noise_and_bias(go1, trot):
    """The rough robot (NOISY): velocity error ≈ 0.009 m/s rms per axis (max 0.037), position drift
    ≈ 9 mm over 2.27 m of path (0.4 %), height within 0.3 mm; the same with another seed."""
    for seed in (1, 2):
        est = BaseEstimator(go1, SYNTHETIC)
        P, V, E = run_estimator(est, trot, measurements(trot, NOISY, np.random.default_rng(seed)), FlatTerrain())
        ev, ep = errors(trot, P, V)
        assert rms(ev).max() < 0.025
        assert np.abs(ev).max() < 0.12
        assert np.linalg.norm(ep[:, :2], axis=1).max() < 0.04
        assert np.abs(ep[:, 2]).max() < 0.003
        # the reported standard deviations are honest, if conservative: the error is within 2σ
        assert np.all(rms(ev) < 2 * E[-1].velocity_std)


def test_standing_robot_stays_put(go1):
    """Standing 3 s with the rough sensors: the base stays within 2.1 mm of where it started (biased
    accelerometer and all), its velocity within 0.008 m/s rms, its height within 0.04 mm."""
    stand = walk_truth(go1, 3.0, DT)
    assert np.ptp(stand.p, axis=0).max() < 1e-6        # the truth does not move
    est = BaseEstimator(go1, SYNTHETIC)
    P, V, E = run_estimator(est, stand, measurements(stand, NOISY, np.random.default_rng(3)), FlatTerrain())
    assert np.linalg.norm(P - P[0], axis=1).max() < 0.008
    assert rms(V).max() < 0.02
    assert abs(P[-1, 2] - stand.p[0, 2]) < 0.002
    assert all(e.contacts.all() for e in E)


def test_walk_gait_three_feet_down(go1):
    """The walk gait (one foot swinging at a time), vx 0.2, vy 0.05, rough sensors: velocity error
    ≈ 0.009 m/s rms, drift ≈ 8 mm."""
    walk = walk_truth(go1, 6.0, DT, lambda t: BaseCommand(0.2, 0.05, 0.0, gait="walk") if t > 0.2 else BaseCommand())
    P, V, _ = run_estimator(BaseEstimator(go1, SYNTHETIC), walk,
                            measurements(walk, NOISY, np.random.default_rng(4)), FlatTerrain())
    ev, ep = errors(walk, P, V)
    assert rms(ev).max() < 0.025
    assert np.linalg.norm(ep[:, :2], axis=1).max() < 0.04


def test_trusting_swing_feet_would_corrupt_the_estimate(go1, trot):
    """Why contact trust matters: told that every foot is always down, the estimator believes the
    swinging feet are anchors and its velocity is off by 0.3 m/s rms (the planned one: 3e-5)."""
    est = BaseEstimator(go1, SYNTHETIC)
    meas = measurements(trot)
    V = np.array([est.update(m, DT, [True] * 4, None, FlatTerrain()).linear_velocity for m in meas])
    assert rms(V - trot.v).max() > 0.1


def test_slope_with_and_without_the_terrain(go1):
    """A 10° slope climbed at 0.3 m/s (the plan pitches the base with the ground): with the terrain
    the height error stays within 1.3 mm, without it (touch-down heights) within 1.5 mm; told the ground
    is flat the estimator pulls the feet to z = 0 and the height is off by 0.25 m — the terrain matters."""
    slope = SlopeTerrain(gx=math.tan(math.radians(10)))
    climb = walk_truth(go1, 5.0, DT, lambda t: BaseCommand(0.3) if t > 0.2 else BaseCommand(), terrain=slope)
    meas = measurements(climb, NOISY, np.random.default_rng(5))
    results = {}
    for name, terrain in (("slope", slope), ("none", None), ("flat", FlatTerrain())):
        P, V, _ = run_estimator(BaseEstimator(go1, SYNTHETIC), climb, meas, terrain)
        ev, ep = errors(climb, P, V)
        results[name] = np.abs(ep[:, 2]).max()
        assert rms(ev).max() < 0.025
    assert results["slope"] < 0.005 and results["none"] < 0.006
    assert results["flat"] > 0.1


def test_no_terrain_holds_the_touch_down_height(go1, trot):
    """Without a terrain the stance feet keep their touch-down height: vertical drift 1.7 mm over 6 s
    (rough sensors), a random walk across steps rather than an anchor."""
    P, V, _ = run_estimator(BaseEstimator(go1, SYNTHETIC), trot,
                            measurements(trot, NOISY, np.random.default_rng(1)), None)
    _, ep = errors(trot, P, V)
    assert np.abs(ep[:, 2]).max() < 0.006


def test_missing_joint_velocities_are_differentiated(go1, trot):
    """No joint velocities: (q_k − q_{k−1})/dt. With 0.2 mrad encoders the velocity error is ≈ 0.007
    m/s rms; noise-free 6e-4 (the backward difference lags the truth's central one by dt/2)."""
    est = BaseEstimator(go1, SYNTHETIC)
    P, V, E = run_estimator(est, trot, measurements(trot, joint_velocities=False), FlatTerrain())
    assert E[-1].joint_velocity_source == "differentiated"
    assert rms(V - trot.v).max() < 0.003
    fine = SensorNoise(joint_position=2e-4, gyro=0.02, accel=0.3,
                       gyro_bias=(0.01, -0.01, 0.005), accel_bias=(0.2, -0.1, 0.1))
    P, V, _ = run_estimator(BaseEstimator(go1, SYNTHETIC), trot,
                            measurements(trot, fine, np.random.default_rng(6), joint_velocities=False), FlatTerrain())
    assert rms(V - trot.v).max() < 0.03


def test_missing_gyro_or_accelerometer(go1, trot):
    """No gyro: ω = log(R_{k−1}ᵀ R_k)/dt from the quaternion (noise-free: 3e-5 m/s rms, as with it);
    no accelerometer: a constant-velocity model with a larger process noise (rough sensors: ≈ 0.02
    m/s rms instead of 0.009). Both are reported in the estimate."""
    est = BaseEstimator(go1, SYNTHETIC)
    P, V, E = run_estimator(est, trot, measurements(trot, gyro=False), FlatTerrain())
    assert E[-1].angular_velocity_source == "differentiated"
    assert rms(V - trot.v).max() < 1e-3
    np.testing.assert_allclose(E[100].angular_velocity, trot.omega[100], atol=0.02)
    est = BaseEstimator(go1, SYNTHETIC)
    P, V, E = run_estimator(est, trot, measurements(trot, NOISY, np.random.default_rng(1), accel=False), FlatTerrain())
    assert not E[-1].acceleration_used
    assert rms(V - trot.v).max() < 0.05


def test_missing_attitude_is_a_clear_error_or_a_documented_fallback(go1, trot):
    meas = measurements(trot, quaternion=False)
    # nothing to start from: a clear error
    with pytest.raises(MissingMeasurementError, match="no attitude"):
        BaseEstimator(go1, SYNTHETIC).update(meas[0], DT, trot.contacts[0])
    # an external orientation (motion capture, a simulator) stands in for the IMU's
    m0 = meas[0]
    m0.base_quat_xyzw = trot.quat[0]
    est = BaseEstimator(go1, SYNTHETIC)
    e = est.update(m0, DT, trot.contacts[0], trot.progress[0], FlatTerrain())
    assert e.orientation_source == "external"
    # once started, a tick without a quaternion integrates the gyro (dead reckoning), flagged
    for k in range(1, 200):
        e = est.update(meas[k], DT, trot.contacts[k], trot.progress[k], FlatTerrain())
    assert e.orientation_source == "gyro"
    R_err = pin.log3(e.rotation.T @ trot.R[199])
    assert np.linalg.norm(R_err) < 1e-3
    # no gyro either: nothing to integrate
    bare = Measurement(time=1.0, joint_positions=trot.joints[200])
    with pytest.raises(MissingMeasurementError):
        est.update(bare, DT, trot.contacts[200])


def test_external_position_and_velocity_remove_the_drift(go1, trot):
    """With an external base position and velocity (motion capture) fused, the rough robot's drift
    (≈ 9 mm) drops to the capture's own accuracy (≈ 1 mm), the velocity error to ≈ 0.007 m/s rms."""
    meas = measurements(trot, NOISY, np.random.default_rng(1))
    rng = np.random.default_rng(7)
    for k, m in enumerate(meas):
        m.base_position = trot.p[k] + 0.001 * rng.standard_normal(3)
        m.base_linear_velocity = trot.v[k] + 0.01 * rng.standard_normal(3)
    P, V, E = run_estimator(BaseEstimator(go1, SYNTHETIC), trot, meas, FlatTerrain())
    assert np.linalg.norm(P - trot.p, axis=1).max() < 0.004
    assert rms(V - trot.v).max() < 0.015
    assert E[-1].position_std.max() < 0.003
    # ... and ignored when the options say so: the start is then the estimator's own (0, 0)
    P2, _, _ = run_estimator(
        BaseEstimator(
            go1,
            EstimatorOptions(
                foot_height_offset=go1.foot_radius, use_external_position=False, use_external_velocity=False
            ),
        ),
        trot,
        meas,
        FlatTerrain(),
    )
    assert np.linalg.norm(P2[0, :2]) < 1e-9


def test_horizontal_position_is_unobservable_and_the_covariance_says_so(go1, trot):
    """The xy standard deviation grows over the walk (a random walk), the height's and the velocity's do not."""
    _, _, E = run_estimator(BaseEstimator(go1, SYNTHETIC), trot, measurements(trot), FlatTerrain())
    sxy = np.array([e.position_std[0] for e in E])
    assert sxy[-1] > 1.3 * sxy[0]
    assert np.all(np.diff(sxy[::250]) > 0)
    assert E[-1].position_std[2] < 0.003 and E[-1].velocity_std.max() < 0.05


def test_contact_trust_ramps():
    ct = ContactTrust(2, touchdown_ramp=0.02, liftoff_share=0.1)
    # feet down at the start count as down for ever: full trust at once
    np.testing.assert_allclose(ct.update(0.002, [True, True], None, [0.5, None]), [1.0, 1.0])
    # lift-off ramp over the last 10 % of stance, zero in the air
    np.testing.assert_allclose(ct.update(0.002, [True, False], None, [0.95, None]), [0.5, 0.0])
    # touch-down: linear over 20 ms from the last tick the foot was up (it landed within that dt)
    c = [ct.update(0.002, [True, True], None, [0.5, 0.01])[1] for _ in range(12)]
    np.testing.assert_allclose(c[:3], [0.1, 0.2, 0.3], atol=1e-12)
    assert c[-1] == 1.0
    # a contact sensor that disagrees with the plan wins (no contact → no trust)
    np.testing.assert_allclose(ct.update(0.002, [True, True], [False, True], None), [0.0, 1.0])
    with pytest.raises(ValueError):
        ct.update(0.002, None, None)


def test_stance_progress_from_the_gait():
    trot = gait_named("trot")
    assert stance_progress(trot, 0.25) == pytest.approx(0.5)
    assert stance_progress(trot, 0.75) is None
    assert stance_progress(gait_named("stand"), 0.0) is None
    assert planned_progress("walk", [0.0, 0.375, 0.9, 0.5],
                            [True, True, False, True]) == [0.0, 0.5, None, pytest.approx(2 / 3)]


def test_bad_measurements_fail_loudly(go1, trot):
    est = BaseEstimator(go1, SYNTHETIC)
    m = measurements(trot)[0]
    with pytest.raises(ValueError, match="dt"):
        est.update(m, 0.0, trot.contacts[0])
    bad = Measurement(time=0.0, joint_positions=np.full(12, np.nan), imu_quat_xyzw=m.imu_quat_xyzw)
    with pytest.raises(ValueError, match="not finite"):
        est.update(bad, DT, trot.contacts[0])
    short = Measurement(time=0.0, joint_positions=np.zeros(11), imu_quat_xyzw=m.imu_quat_xyzw)
    with pytest.raises(ValueError, match="11 values"):
        est.update(short, DT, trot.contacts[0])
    with pytest.raises(ValueError, match="contact"):
        est.update(m, DT)
    with pytest.raises(ValueError):
        BaseEstimator(load_robot("planar2"))


def test_a_loop_faster_than_its_measurements_holds_the_differentiated_velocities(go1, trot):
    """Measurements at 250 Hz into a 500 Hz loop, without joint velocities or a gyro: every
    measurement comes to two ticks. The repeat holds the velocities differentiated over the 4 ms
    between measurements (on the robot's clock) instead of differentiating to zero; the base
    velocity is then as good as with a measurement per tick (noise-free: ≈ 1e-3 m/s rms, the
    backward difference now lagging by 2 ms)."""
    meas = measurements(trot, joint_velocities=False, gyro=False)
    est = BaseEstimator(go1, SYNTHETIC)
    V, W = [], []
    for k in range(len(meas)):
        e = est.update(meas[k - k % 2], trot.dt, trot.contacts[k], trot.progress[k], FlatTerrain())
        V.append(e.linear_velocity)
        W.append(e.angular_velocity)
    assert e.joint_velocity_source == "differentiated" and e.angular_velocity_source == "differentiated"
    half = slice(0, None, 2)  # the ticks whose measurement is new, against the truth of its time
    assert rms(np.array(V)[half] - trot.v[half]).max() < 0.01
    assert rms(np.array(V)[1::2] - trot.v[0:-1:2][: len(V[1::2])]).max() < 0.01  # the repeats hold it
    assert rms(np.array(W)[half] - trot.omega[half]).max() < 0.005


def test_a_propagated_estimate_moves_on_at_its_velocities():
    """BaseEstimate.propagated(τ): p + v·τ, R·exp(ω τ) (ω in base axes), everything else as it was."""
    R0 = pin.rpy.rpyToMatrix(0.1, -0.2, 0.7)
    est = BaseEstimate(time=3.0, position=np.array([1.0, 2.0, 0.3]),
                       quat_xyzw=pin.Quaternion(R0).coeffs().copy(), linear_velocity=np.array([0.5, -0.1, 0.02]),
                       angular_velocity=np.array([0.3, 0.0, 1.2]), contact_trust=np.ones(4),
                       feet_positions=np.zeros((4, 3)), feet_kinematic=np.ones((4, 3)),
                       position_std=np.full(3, 0.01), velocity_std=np.full(3, 0.02))
    tau = 0.02
    p = est.propagated(tau)
    np.testing.assert_allclose(p.position, est.position + tau * est.linear_velocity, atol=1e-15)
    np.testing.assert_allclose(p.rotation, R0 @ pin.exp3(tau * est.angular_velocity), atol=1e-14)
    assert p.time == pytest.approx(3.02)
    np.testing.assert_array_equal(p.feet_kinematic, est.feet_kinematic)
    assert est.propagated(0.0) is est and est.propagated(-1.0) is est


def test_each_measurement_is_fused_at_its_own_instant_whatever_the_loop_rate():
    """Δt comes from the robot's clock: the loop's dt does not change what a measurement does (a 4 ms
    measurement fused by a loop of 2 ms gives the estimate of a loop of 4 ms). In the controller a
    measurement handed again is not fused again: the estimate at the tick is it propagated by its age."""
    robot = load_robot("go1")
    cmd = lambda t: BaseCommand(0.3, 0.0, 0.2) if t > 0.1 else BaseCommand()  # noqa: E731
    truth = walk_truth(robot, 1.6, 0.004, cmd)
    meas = measurements(truth, SensorNoise(0.002, 0.1, 0.02, 0.3, 0.003), np.random.default_rng(1))
    a, b = BaseEstimator(robot), BaseEstimator(robot)
    for k, m in enumerate(meas[:400]):
        c, progress = truth.contacts[k], truth.progress[k]
        ea, eb = a.update(m, 0.004, c, progress), b.update(m, 0.002, c, progress)
        if k:
            np.testing.assert_array_equal(ea.position, eb.position)
            np.testing.assert_array_equal(ea.linear_velocity, eb.linear_velocity)
    ctl = WalkingController(robot)
    for k, m in enumerate(meas[:100]):
        s1 = ctl.tick(0.002, cmd(k * 0.004), m, 0.0)
        fused = ctl.feedback.fused
        s2 = ctl.tick(0.002, cmd(k * 0.004 + 0.002), m, 0.002)
        assert s1.measurement_fused and not s2.measurement_fused and ctl.feedback.fused is fused
        np.testing.assert_allclose(s2.estimate.position, fused.position + 0.002 * fused.linear_velocity, atol=1e-15)
