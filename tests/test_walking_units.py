"""Unit and property tests of the walking controller's parts: gait, swing, footholds, terrain,
base command, tracking IK."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings, strategies as st
from PIL import Image

from wbik.core import Configuration, load_robot, solve_ik
from wbik.core.walking import (
    BaseCommand,
    BaseIntegrator,
    BaseLimits,
    FlatTerrain,
    FootholdOptions,
    GaitScheduler,
    HeightField,
    SlopeTerrain,
    StairsTerrain,
    SwingTrajectory,
    TrackingIK,
    TrackingOptions,
    WalkingController,
    foothold,
    gait_named,
    raibert_offset,
    terrain_from_spec,
)
from wbik.core.walking.swing import blend

finite = st.floats(-1.0, 1.0, allow_nan=False)


# -- gait ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["trot", "pace", "bound", "walk"])
def test_gait_duty_factor_and_period(name):
    g = gait_named(name)
    sch = GaitScheduler(4, "stand")
    sch.request(g)
    dt = 0.001
    steps = int(round(10 * g.period / dt))
    contact = np.array([sch.step(dt) and sch.contacts for _ in range(steps)])
    # After the first stride the stance share of every leg equals the duty factor.
    tail = contact[int(g.period / dt):]
    np.testing.assert_allclose(tail.mean(axis=0), g.duty, atol=0.01)
    # Each leg lifts off once per stride, and legs keep their phase offsets.
    lifts = [np.nonzero(tail[1:, i] < tail[:-1, i])[0] for i in range(4)]
    for i in range(4):
        np.testing.assert_allclose(np.diff(lifts[i]) * dt, g.period, atol=2 * dt)
        lag = ((lifts[i][0] - lifts[0][0]) * dt / g.period) % 1.0
        assert min(abs(lag - g.offsets[i] % 1.0), 1 - abs(lag - g.offsets[i] % 1.0)) < 0.02


def test_trot_pairs_are_diagonal():
    sch = GaitScheduler(4, "trot")
    pattern = set()
    for _ in range(2000):
        sch.step(0.001)
        pattern.add(tuple(sch.contacts))
    assert pattern <= {(True, False, False, True), (False, True, True, False), (True, True, True, True)}


def test_gait_switch_waits_for_all_feet_down_and_never_cuts_a_swing():
    sch = GaitScheduler(4, "trot")
    dt = 0.001
    for _ in range(130):
        sch.step(dt)
    swinging = [i for i, c in enumerate(sch.contacts) if not c]
    assert swinging
    durations = {i: sch.legs[i].swing_duration for i in swinging}
    starts = {i: sch.legs[i].swing_start for i in swinging}
    sch.request("walk")
    landed = {}
    for _ in range(1000):
        ev = sch.step(dt)
        for i in ev.touch_down:
            landed.setdefault(i, sch.time)
        if ev.switched:
            assert all(sch.contacts) or ev.lift_off  # switched with all feet down
            break
    assert sch.gait.name == "walk"
    for i in swinging:  # running swings ended on their own clock
        assert math.isclose(landed[i] - starts[i], durations[i], abs_tol=1.5 * dt)


def test_stand_stops_all_swings():
    sch = GaitScheduler(4, "trot")
    for _ in range(100):
        sch.step(0.002)
    sch.request("stand")
    for _ in range(200):
        sch.step(0.002)
    assert sch.gait.is_stand and all(sch.contacts)
    for _ in range(200):
        assert not sch.step(0.002).lift_off


def test_gait_rejects_bad_values():
    with pytest.raises(ValueError):
        gait_named("gallop")
    with pytest.raises(ValueError):
        gait_named("trot", duty=0.0)
    with pytest.raises(ValueError):
        gait_named("trot", period=-1)


# -- swing ---------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.lists(finite, min_size=6, max_size=6), st.floats(0.1, 0.6), st.floats(0.0, 0.1))
def test_swing_boundary_conditions(ends, duration, apex):
    a, b = np.array(ends[:3]), np.array(ends[3:])
    sw = SwingTrajectory(a, b, duration, apex)
    p0, v0 = sw.evaluate(0.0)
    p1, v1 = sw.evaluate(duration)
    np.testing.assert_allclose(p0, a, atol=1e-12)
    np.testing.assert_allclose(p1, b, atol=1e-12)
    np.testing.assert_allclose(v0, 0, atol=1e-12)
    np.testing.assert_allclose(v1, 0, atol=1e-12)
    pm, _ = sw.evaluate(duration / 2)
    assert math.isclose(pm[2], max(a[2], b[2]) + apex, abs_tol=1e-12)
    # The velocity is the derivative of the position (central differences).
    for t in np.linspace(0.05, 0.95, 7) * duration:
        h = 1e-6
        fd = (sw.evaluate(t + h)[0] - sw.evaluate(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(sw.evaluate(t)[1], fd, atol=1e-5 * (1 + np.abs(fd).max()))


def test_swing_clears_the_ground_on_the_way():
    sw = SwingTrajectory([0, 0, 0], [0.2, 0, 0], 0.25, apex=0.05, ground_top=0.08)
    assert math.isclose(sw.evaluate(0.125)[0][2], 0.13, abs_tol=1e-12)


# -- footholds -----------------------------------------------------------------------------------
def test_raibert_terms():
    o = FootholdOptions(feedback_gain=0.05, max_reach=1.0)
    # straight: half the stance length ahead, plus the velocity feedback
    off = raibert_offset([0.5, 0, 0], [0.4, 0, 0], 0.0, 0.25, 0.27, o)
    np.testing.assert_allclose(off, [0.125 * 0.5 + 0.05 * 0.1, 0.0], atol=1e-15)
    # turning left while going forward: v × ω points right (−y), scaled by ½√(h/g)
    off = raibert_offset([0.5, 0, 0], [0.5, 0, 0], 1.0, 0.0, 0.27, o)
    np.testing.assert_allclose(off, [0.0, -0.5 * math.sqrt(0.27 / 9.81) * 0.5], atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3))
def test_foothold_clamped_and_on_terrain(vx, vy, wz):
    terrain = SlopeTerrain(0.1, -0.05)
    o = FootholdOptions(max_reach=0.1)
    p = foothold([1.0, 2.0], [vx, vy], [0, 0], wz, 0.3, 0.27, terrain, o)
    assert np.hypot(p[0] - 1.0, p[1] - 2.0) <= 0.1 + 1e-12
    assert math.isclose(p[2], terrain.height(p[0], p[1]), abs_tol=1e-15)


# -- terrain -------------------------------------------------------------------------------------
def test_terrain_kinds():
    s = SlopeTerrain(0.2)
    assert math.isclose(s.height(1.0, 5.0), 0.2)
    np.testing.assert_allclose(s.normal(0, 0), np.array([-0.2, 0, 1]) / math.sqrt(1.04))
    st_ = StairsTerrain(rise=0.05, run=0.3, start=0.5, n_steps=3)
    assert (
        st_.height(0.4, 0) == 0.0 and math.isclose(st_.height(0.6, 0), 0.05) and math.isclose(st_.height(0.95, 0), 0.10)
    )
    assert math.isclose(st_.height(10, 0), 0.15)
    np.testing.assert_allclose(FlatTerrain(0.3).normal(1, 1), [0, 0, 1])


@settings(max_examples=50, deadline=None)
@given(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4))
def test_heightfield_interpolates_a_plane_exactly(x, y):
    # A bilinear interpolation of a plane is the plane itself, gradient included.
    xs = np.arange(11) * 0.1 - 0.5
    X, Y = np.meshgrid(xs, xs)
    hf = HeightField(0.3 * X - 0.2 * Y + 0.1, resolution=0.1)
    assert math.isclose(hf.height(x, y), 0.3 * x - 0.2 * y + 0.1, abs_tol=1e-12)
    np.testing.assert_allclose(hf.gradient(x, y), (0.3, -0.2), atol=1e-9)


def test_heightfield_from_grayscale_image(tmp_path):
    img = np.zeros((20, 30), dtype=np.uint8)
    img[:10, :] = 255  # top half of the picture white = the high side (+y)
    path = tmp_path / "hf.png"
    Image.fromarray(img).save(path)
    hf = HeightField.from_image(path, resolution=0.1, height_range=(0.0, 0.2))
    assert hf.heights.shape == (20, 30)
    assert math.isclose(hf.height(0.0, 0.8), 0.2) and math.isclose(hf.height(0.0, -0.8), 0.0)
    assert isinstance(terrain_from_spec(f"heightfield:{path},0.1,0.2"), HeightField)


def test_terrain_spec_errors():
    assert isinstance(terrain_from_spec("slope:0.1"), SlopeTerrain)
    with pytest.raises(ValueError):
        terrain_from_spec("lava")
    with pytest.raises(ValueError):
        terrain_from_spec("slope:x")


# -- base command --------------------------------------------------------------------------------
def test_base_command_is_acceleration_limited_and_integrated():
    lim = BaseLimits(max_lin_acc=1.0, max_ang_acc=2.0)
    b = BaseIntegrator(lim, stand_height=0.27)
    dt = 0.01
    vs = []
    for _ in range(100):
        vs.append(b.step(dt, BaseCommand(vx=0.5)).vx)
    dv = np.diff([0.0] + vs)
    assert dv.max() <= 1.0 * dt + 1e-12 and math.isclose(vs[-1], 0.5)
    # distance: ramp (0.25 s up to 0.5 m/s) then constant
    assert math.isclose(b.state.x, 0.5 * 0.5 * 0.5 + 0.5 * 0.5, rel_tol=0.02)
    # A pure turn at constant speed traces a circle of radius v/ω.
    b = BaseIntegrator(BaseLimits(max_lin_acc=1e9, max_ang_acc=1e9))
    for _ in range(int(round(math.pi / 0.001))):
        b.step(0.001, BaseCommand(vx=0.5, wz=1.0))
    assert math.isclose(b.state.y, 1.0, abs_tol=1e-3) and abs(b.state.x) < 1e-3


def test_base_command_clamps_and_sanitises():
    b = BaseIntegrator(BaseLimits(max_vx=1.0, max_attitude=0.3, height_range=(0.2, 0.3)))
    c = b.clamp(BaseCommand(vx=5.0, vy=float("nan"), roll=1.0, height=9.0))
    assert c.vx == 1.0 and c.vy == 0.0 and c.roll == 0.3 and c.height == 0.3


# -- tracking IK ---------------------------------------------------------------------------------
def test_tracking_step_respects_velocity_and_position_limits():
    robot = load_robot("go1")
    ik = TrackingIK(robot, TrackingOptions())
    data = robot.model.createData()
    q = robot.q_stand.copy()
    pin.framesForwardKinematics(robot.model, data, q)
    feet = np.array([data.oMf[robot.frame_id(f)].translation for f in robot.feet])
    base = pin.SE3(np.eye(3), q[:3].copy())
    far = feet.copy()
    far[0] += [0.0, 0.0, 0.5]  # half a metre up in one tick: out of reach and far too fast
    dt = 0.002
    qs = [q]
    for _ in range(300):
        q, info = ik.step(q, dt, far, far, base, base, [False, True, True, True])
        qs.append(q)
    qj = np.array(qs)[:, robot.idx_q]
    v = np.abs(np.diff(qj, axis=0)) / dt
    assert np.all(v <= robot.v_max * (1 + 1e-12))
    assert v.max() > 0.99 * robot.v_max.min()   # the limit was really active
    assert np.all(qj >= robot.q_min - 1e-12) and np.all(qj <= robot.q_max + 1e-12)
    assert np.any(np.isclose(qj, robot.q_min, atol=1e-9) | np.isclose(qj, robot.q_max, atol=1e-9))
    # the other feet did not move (stance weight) beyond a fraction of a millimetre
    pin.framesForwardKinematics(robot.model, data, q)
    for i in (1, 2, 3):
        assert np.linalg.norm(data.oMf[robot.frame_id(robot.feet[i])].translation - feet[i]) < 5e-3


def test_tracking_feedforward_tracks_a_moving_target_exactly():
    robot = load_robot("go1")
    ik = TrackingIK(robot)
    data = robot.model.createData()
    q = robot.q_stand.copy()
    pin.framesForwardKinematics(robot.model, data, q)
    feet = np.array([data.oMf[robot.frame_id(f)].translation for f in robot.feet])
    base = pin.SE3(np.eye(3), q[:3].copy())
    dt, err = 0.002, []
    prev = feet.copy()
    for k in range(1, 200):
        nxt = feet.copy()
        nxt[1, 2] += 0.05 * math.sin(2 * math.pi * k * dt)
        q, _ = ik.step(q, dt, prev, nxt, base, base, [True, False, True, True])
        pin.framesForwardKinematics(robot.model, data, q)
        err.append(np.linalg.norm(data.oMf[robot.frame_id(robot.feet[1])].translation - nxt[1]))
        prev = nxt
    assert max(err) < 1e-4


def test_tracking_step_is_the_core_qp_written_out():
    """The walking controller's step is the discrete closed-loop IK law posed as the core's QP: P and c written out
    here by hand from the Jacobians (feet, base, posture, damping), its minimiser integrated, equals
    TrackingIK's next configuration; and the same tasks through the functional solve_ik agree."""
    robot = load_robot("go1")
    o = TrackingOptions()
    ik = TrackingIK(robot, o)
    q = robot.q_stand.copy()
    q[robot.idx_q] += 0.01
    c = Configuration(robot, q)
    feet_prev = np.array([c.position(f) + [0.002, 0.0, 0.0] for f in robot.feet])
    feet_next = feet_prev + [0.001, -0.0005, 0.0008]
    base_prev = pin.SE3(pin.exp3(np.array([0.0, 0.01, 0.0])), q[:3] + [0.0, 0.0, -0.002])
    base_next = pin.SE3(pin.exp3(np.array([0.0, 0.012, 0.001])), q[:3] + [0.001, 0.0, -0.002])
    dt = 0.002
    stance = [True, False, False, True]
    q_next, info = ik.step(q, dt, feet_prev, feet_next, base_prev, base_next, stance)
    assert not info.bounded and not info.failed
    kdt = min(o.gain * dt, 1.0)
    nv = robot.nv
    P, rhs = o.damping * np.eye(nv), np.zeros(nv)
    for i, f in enumerate(robot.feet):
        J = c.jacobian(f)[:3]
        e = (feet_next[i] - feet_prev[i]) + kdt * (feet_prev[i] - c.position(f))
        w2 = (o.stance_weight if stance[i] else o.swing_weight) ** 2
        P += w2 * J.T @ J
        rhs += w2 * J.T @ e
    Jb, Mb = c.jacobian(robot.base_frame), c.placement(robot.base_frame)
    eb = np.concatenate(
        [
            (base_next.translation - base_prev.translation) + kdt * (base_prev.translation - Mb.translation),
            pin.log3(base_next.rotation @ base_prev.rotation.T) + kdt * pin.log3(base_prev.rotation @ Mb.rotation.T),
        ]
    )
    wb2 = np.array([o.base_position_weight] * 3 + [o.base_orientation_weight] * 3) ** 2
    P += Jb.T @ (wb2[:, None] * Jb)
    rhs += Jb.T @ (wb2 * eb)
    wp2 = o.posture_weight**2
    P[robot.idx_v, robot.idx_v] += wp2
    rhs[robot.idx_v] += wp2 * (robot.q_stand[robot.idx_q] - q[robot.idx_q])
    dq = np.linalg.solve(P, rhs)
    expected = pin.integrate(robot.model, q, dq)
    assert np.abs(q_next - expected).max() <= 1e-10
    # the same tasks and limits through the functional API, with gains and feedforward applied
    dq2 = solve_ik(c, ik.solver.tasks, ik.solver.limits, damping=o.damping)
    assert np.abs(dq2 - dq).max() <= 1e-10


def test_direct_foot_command_lifts_a_paw_and_returns():
    robot = load_robot("go1")
    ctl = WalkingController(robot)
    up = ctl.feet_targets[0] + [0.05, 0.0, 0.08]
    ctl.set_feet({"FL_foot": up})
    for _ in range(500):
        s = ctl.tick(0.002)
    assert not s.contacts[0] and all(s.contacts[1:])
    assert np.linalg.norm(s.feet_positions[0] - up) < 1e-3
    ctl.set_feet(None)
    for _ in range(500):
        s = ctl.tick(0.002)
    assert all(s.contacts)
    assert np.linalg.norm(s.feet_positions[0] - ctl.stance_points[0]) < 1e-3
    with pytest.raises(KeyError):
        ctl.set_feet({"nose": [0, 0, 0]})


def test_controller_on_a_slope_tilts_the_base():
    robot = load_robot("go1")
    ctl = WalkingController(robot, SlopeTerrain(0.15))
    for _ in range(300):
        s = ctl.tick(0.002)
    rpy = pin.rpy.matrixToRpy(ctl.base_target.rotation)
    assert math.isclose(rpy[1], -math.atan(0.15), abs_tol=1e-3)
    # foot frames (the foot spheres' centres) stand one foot radius above the ground
    assert all(abs(p[2] - 0.15 * p[0] - robot.foot_radius) < 1e-3 for p in s.feet_positions)


def test_controller_rejects_bad_dt():
    ctl = WalkingController(load_robot("go1"))
    with pytest.raises(ValueError):
        ctl.tick(float("nan"))


def test_stand_command_stops_before_standing():
    robot = load_robot("go1")
    ctl = WalkingController(robot)
    for _ in range(500):
        ctl.tick(0.002, BaseCommand(vx=0.5))
    assert ctl.scheduler.gait.name == "trot"
    speeds = []
    while ctl.scheduler.gait.name != "stand" and len(speeds) < 2000:
        s = ctl.tick(0.002, BaseCommand(vx=0.5, gait="stand"))  # a stand command's velocity is ignored
        speeds.append(s.base_velocity[0])
        if ctl.scheduler.pending is not None:
            assert abs(s.base_velocity).max() < 1e-6  # standing was only requested once still
    assert ctl.scheduler.gait.name == "stand" and all(s.contacts)
    assert np.all(np.diff(speeds) <= 1e-12) and speeds[-1] == 0.0


def test_stride_duration_and_apex_options():
    from wbik.core.walking import WalkingOptions

    robot = load_robot("go1")
    ctl = WalkingController(robot, options=WalkingOptions(stride_duration=0.7, apex_height=0.09))
    zmax = 0.0
    for _ in range(1000):
        s = ctl.tick(0.002, BaseCommand(vx=0.2))
        zmax = max(zmax, s.feet_targets[:, 2].max())
    assert ctl.scheduler.gait.period == 0.7
    # (1 − β)·T, less at most one tick when the lift-off slot falls between ticks (swings end on the stride clock)
    np.testing.assert_allclose([leg.swing_duration for leg in ctl.scheduler.legs], 0.35, atol=0.002 + 1e-9)
    assert math.isclose(zmax, robot.foot_radius + 0.09, abs_tol=1e-4)  # the apex above the sphere's resting centre


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_a_biped_stands_and_balances_and_refuses_to_walk(name):
    """Bipeds have no walking pattern here: the controller holds the CoM over the middle of the
    soles (flat), follows height commands within its range, and refuses velocity commands."""
    robot = load_robot(name)
    ctl = WalkingController(robot)
    assert not ctl.can_walk
    lo, hi = ctl.base.height_range
    assert lo < ctl.stand_height < hi
    for _ in range(750):  # 1.5 s, the height ramps down 3 cm
        s = ctl.tick(0.002, BaseCommand(height=ctl.stand_height - 0.03))
    assert not s.step.failed
    data = robot.model.createData()
    com = pin.centerOfMass(robot.model, data, s.q)
    assert np.linalg.norm(com[:2] - s.feet_targets[:, :2].mean(axis=0)) < 1e-3
    assert np.abs(s.feet_positions - s.feet_targets).max() < 1e-4
    assert s.base_position[2] == pytest.approx(ctl.stand_height - 0.03, abs=1e-3)
    pin.framesForwardKinematics(robot.model, data, s.q)
    for f in robot.feet:  # soles flat: their standing orientation
        R0 = ctl.ik.sole_rotations[robot.feet.index(f)]
        assert np.linalg.norm(pin.log3(data.oMf[robot.frame_id(f)].rotation @ R0.T)) < 1e-4
    with pytest.raises(ValueError, match="does not walk"):
        ctl.check_command(BaseCommand(vx=0.2))
    with pytest.raises(ValueError, match="does not walk"):
        ctl.set_gait("trot")
    ctl.check_command(BaseCommand(height=0.9 * ctl.stand_height))  # posture commands are fine
    assert all(s.contacts)


def test_a_retargeted_swing_keeps_its_start_and_lands_on_the_new_point():
    """Re-aiming a swing moves its path by (new end − old end)·σ(s): the foot is where it was at
    lift-off (s = 0), lands on the new point (s = 1) with zero velocity, and the clearance follows
    the new end."""
    sw = SwingTrajectory([0.0, 0.0, 0.02], [0.1, 0.0, 0.02], 0.25, apex=0.08)
    before = [sw.evaluate(t)[0] for t in (0.0, 0.1, 0.25)]
    sw.retarget([0.14, 0.03, 0.05])
    p0, v0 = sw.evaluate(0.0)
    p1, v1 = sw.evaluate(0.25)
    np.testing.assert_allclose(p0, before[0], atol=1e-15)
    np.testing.assert_allclose(p1, [0.14, 0.03, 0.05], atol=1e-15)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(v1, 0.0, atol=1e-12)
    sig = blend(0.1 / 0.25)[0]
    mid = sw.evaluate(0.1)[0]
    np.testing.assert_allclose(mid[:2], before[1][:2] + np.array([0.04, 0.03]) * sig, atol=1e-15)
    assert sw.apex_z == pytest.approx(0.05 + 0.08)
    assert sw.evaluate(0.125)[0][2] == pytest.approx(0.13)


def test_the_swing_apex_is_the_option_else_the_robots_own_else_the_default():
    from wbik.core.walking import WalkingOptions
    from wbik.core.walking.controller import DEFAULT_APEX_HEIGHT

    go1, solo = load_robot("go1"), load_robot("anymal_c")
    assert go1.swing_apex is None and solo.swing_apex == 0.06
    assert WalkingController(go1).apex_height == DEFAULT_APEX_HEIGHT == 0.08
    ctl = WalkingController(solo)
    assert ctl.apex_height == 0.06
    ctl.options.apex_height = 0.07  # the option wins, changed in place: the next lift-off uses it
    assert ctl.apex_height == 0.07
    zmax, z0 = 0.0, ctl.feet_targets[:, 2].min()
    for _ in range(600):
        s = ctl.tick(0.002, BaseCommand(vx=0.2))
        zmax = max(zmax, s.feet_targets[:, 2].max())
    assert abs((zmax - z0) - 0.07) < 0.005, zmax - z0
    assert WalkingController(solo, options=WalkingOptions(apex_height=0.09)).apex_height == 0.09
