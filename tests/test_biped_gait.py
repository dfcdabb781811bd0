"""The biped gait: soles, footsteps, the DCM plan, and kinematic walks of the G1 and Talos judged on
their configurations (tests/biped_walk.py): slip, ZMP margins, limits, stopping and starting, refusals."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings, strategies as st

from biped_walk import kinematic_walk, walk_metrics
from helpers import corner_forces
from wbik.core import load_robot
from wbik.core.dynamics import Feedforward
from wbik.core.walking import BaseCommand, WalkingController
from wbik.core.walking.biped_controller import BipedController, biped_options
from wbik.core.walking.dcm import LipmPlan, ZmpPhase, phase_end_dcm, reference, start_zmp
from wbik.core.walking.factory import is_biped, make_controller, walking_envelope
from wbik.core.walking.footsteps import LEFT, RIGHT, first_side, relative
from wbik.core.walking.soles import clamp_into, convex_hull, margin, polygon_inradius, robot_soles, shrink, shrunk


# -- soles ------------------------------------------------------------------------------------------
def test_soles_come_from_the_urdf_or_the_table():
    g1 = robot_soles(load_robot("g1"))
    assert [s.frame for s in g1] == ["left_ankle_roll_link", "right_ankle_roll_link"]
    # the G1 URDF's four 5 mm spheres at z = −0.03 of the ankle-roll link: the sole 0.035 m below the frame
    np.testing.assert_allclose(sorted(map(tuple, g1[0].corners)), [(-0.05, -0.025), (-0.05, 0.025),
                                                                  (0.12, -0.03), (0.12, 0.03)])
    assert g1[0].depth == pytest.approx(0.035)
    talos = robot_soles(load_robot("talos"))
    assert talos[0].box == (-0.10, 0.10, -0.065, 0.065) and talos[0].depth == 0.0
    assert robot_soles(load_robot("go1")) is None
    assert is_biped(load_robot("g1")) and is_biped(load_robot("talos")) and not is_biped(load_robot("go1"))


def test_the_hull_of_two_soles_keeps_its_corners_whatever_the_rounding():
    """Two soles side by side, one turned by 1e-10 rad: their hull is the rectangle around both
    (the monotone chain once lost a corner to points that differed by rounding noise)."""
    sole = robot_soles(load_robot("g1"))[0]
    square = convex_hull(np.vstack([sole.world_corners(0.0108, 0.9339, 0.0), sole.world_corners(0.0108, 0.6945, 0.0)]))
    for yaw in (0.0, -1.6e-10, 1e-10, 3e-12):
        pts = np.vstack([sole.world_corners(0.0108, 0.9339, 0.0), sole.world_corners(0.0108, 0.6945, yaw)])
        hull = convex_hull(pts)
        np.testing.assert_allclose(hull.min(axis=0), [-0.0392, 0.6645], atol=1e-8)
        np.testing.assert_allclose(hull.max(axis=0), [0.1308, 0.9639], atol=1e-8)
        assert len(hull) == len(square) == 4
        assert margin([0.0458, 0.744], hull) == pytest.approx(margin([0.0458, 0.744], square), abs=1e-9)


polygons = st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=3, max_size=9).map(
    convex_hull).filter(lambda p: len(p) >= 3 and polygon_inradius(p) > 0.05)
points = st.tuples(st.floats(-2, 2), st.floats(-2, 2))


@settings(max_examples=60, deadline=None)
@given(polygons, points)
def test_clamp_and_margin_agree(poly, point):
    m = margin(point, poly)
    c = clamp_into(point, poly)
    assert margin(c, poly) >= -1e-9
    if m >= 0:
        np.testing.assert_allclose(c, point)
    else:  # outside: the clamped point is the nearest one, at the distance the margin says
        assert np.linalg.norm(np.asarray(point) - c) == pytest.approx(-m, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(polygons, st.floats(0.001, 0.04))
def test_a_shrunk_polygon_keeps_its_margin(poly, by):
    inner = shrink(poly, by)
    for v in inner:
        assert margin(v, poly) == pytest.approx(by, abs=1e-9)


# -- footsteps --------------------------------------------------------------------------------------
def _planner(robot="g1"):
    ctl = BipedController(load_robot(robot))
    return ctl, ctl.planner


def test_footsteps_alternate_and_move_the_walk_frame_at_the_command():
    ctl, planner = _planner()
    T = ctl.options.timing.step
    support = ctl.stance[RIGHT]
    for cmd in [(0.2, 0.0, 0.0), (0.0, 0.1, 0.0), (0.0, -0.1, 0.0), (0.0, 0.0, 0.3), (0.2, 0.1, 0.3), (-0.15, 0, 0)]:
        steps = planner.plan(support, LEFT, cmd, T, 6)
        assert [s.side for s in steps] == [LEFT, RIGHT] * 3
        # two steps (one of each foot) move the walk frame by the command over 2T
        rel = relative(planner.walk_frame(support), planner.walk_frame(steps[1]))
        assert rel[2] == pytest.approx(2 * cmd[2] * T, abs=1e-9)
        if cmd[2] == 0:
            np.testing.assert_allclose(rel[:2], [2 * cmd[0] * T, 2 * cmd[1] * T], atol=1e-9)
    # sideways: the foot toward the motion opens the step, the other closes it to the nominal width
    steps = planner.plan(support, LEFT, (0.0, 0.1, 0.0), T, 2)
    width = planner.offsets[LEFT][1] - planner.offsets[RIGHT][1]
    assert relative(support.pose, steps[0].pose)[1] == pytest.approx(width + 2 * 0.1 * T)
    assert relative(steps[0].pose, steps[1].pose)[1] == pytest.approx(-width)
    assert first_side(0.1, 0.0) == LEFT and first_side(-0.1, 0.3) == RIGHT and first_side(0, -0.2) == RIGHT


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.2, 0.4), st.floats(-0.15, 0.15), st.floats(-0.5, 0.5))
def test_footsteps_never_bring_the_soles_closer_than_the_clearance(vx, vy, wz):
    ctl, planner = _planner()
    steps = planner.plan(ctl.stance[RIGHT], LEFT, (vx, vy, wz), ctl.options.timing.step, 12)
    prev = ctl.stance[RIGHT]
    for s in steps:
        assert planner._outward(prev.side, s.side, relative(prev.pose, s.pose)) == pytest.approx(0.0, abs=1e-12)
        prev = s


# -- the DCM plan -----------------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(0.05, 0.6), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)), min_size=2, max_size=6))
def test_the_reference_dcm_is_the_pendulum_integrated(segments):
    """ξ from the backward recursion, integrated forward under the planned ZMP (ξ̇ = ω(ξ − p)), reaches
    the recursion's value at the end of the first phase."""
    omega = math.sqrt(9.81 / 0.7)
    pts = [np.zeros(2)] + [np.array([x, y]) for _, x, y in segments]
    phases = [ZmpPhase(T, pts[i], pts[i + 1]) for i, (T, _, _) in enumerate(segments)]
    phases.append(ZmpPhase(math.inf, pts[-1], pts[-1]))
    _, xi = reference(phases, 0.0, omega)
    T = phases[0].duration
    n = 4000
    h = T / n
    for k in range(n):  # RK2 on ξ̇ = ω(ξ − p(t)), p linear over the phase
        t = k * h
        p0 = phases[0].start + (phases[0].end - phases[0].start) * (t / T)
        p1 = phases[0].start + (phases[0].end - phases[0].start) * ((t + h) / T)
        k1 = omega * (xi - p0)
        k2 = omega * (xi + h * k1 - p1)
        xi = xi + 0.5 * h * (k1 + k2)
    np.testing.assert_allclose(xi, phase_end_dcm(phases, omega), atol=1e-6)


def test_a_walk_starts_without_a_dcm_error():
    omega = math.sqrt(9.81 / 0.67)
    xi0, p1, xi_T = np.array([0.03, 0.0]), np.array([0.03, -0.12]), np.array([0.05, -0.06])
    p0 = start_zmp(xi0, p1, xi_T, 0.6, omega)
    phases = [ZmpPhase(0.6, p0, p1), ZmpPhase(math.inf, xi_T, xi_T)]  # ξ_T: the DCM the rest of the plan wants
    _, xi = reference(phases, 0.0, omega)
    np.testing.assert_allclose(xi, xi0, atol=1e-12)
    assert p0[1] > xi0[1]  # the ZMP first goes away from the stance foot


def test_the_pendulum_advances_exactly():
    plan = LipmPlan(np.array([0.0, 0.0]), 0.7, gain=0.0)
    plan.cd = np.array([0.1, -0.05])
    p = np.array([0.02, 0.01])
    c, cd = plan.c.copy(), plan.cd.copy()
    plan.advance(0.002, p)
    n = 10000
    h = 0.002 / n
    w2 = plan.omega ** 2
    for _ in range(n):  # semi-implicit Euler on c̈ = ω²(c − p)
        cd = cd + h * w2 * (c - p)
        c = c + h * cd
    np.testing.assert_allclose(plan.c, c, atol=1e-9)
    np.testing.assert_allclose(plan.cd, cd, atol=1e-6)


@pytest.mark.parametrize("name", ["g1", "talos"])
def test_the_pendulum_carries_the_legs_pivot_of_the_ik(name):
    """The plan's pendulum is h + κ high: κ from the model (the CoM moved by the pelvis over fixed feet)
    is the angular momentum the IK's own configurations carry per unit of linear momentum while the
    opening double support sways the CoM over the stance foot (no swing yet), within 10 %."""
    robot = load_robot(name)
    ctl = BipedController(robot)
    assert 0.05 < ctl.leg_pivot < 0.2
    assert ctl.lipm.omega == pytest.approx(math.sqrt(9.81 / (ctl.com_height + ctl.leg_pivot)), rel=1e-3)
    m, d = robot.model, robot.model.createData()
    qs = []
    while True:
        s = ctl.tick(0.002, BaseCommand(vx=0.1))
        if s.biped.phase != "start" and len(qs) > 10:
            break
        if s.biped.phase == "start":
            qs.append(s.q.copy())
    h = []
    for q0, q1 in zip(qs[:-1], qs[1:]):
        pin.computeCentroidalMomentum(m, d, q0, pin.difference(m, q0, q1) / 0.002)
        h.append(np.array(d.hg.vector))
    h = np.array(h)[5:]
    kappa_y = -np.linalg.lstsq(h[:, 1:2], h[:, 3], rcond=None)[0][0]   # L_x = −κ·(m ċ_y)
    assert np.ptp(h[:, 1]) > 0.5                  # the CoM did sway (kg·m/s)
    assert kappa_y == pytest.approx(ctl.leg_pivot, rel=0.1)


def test_the_controller_plans_on_the_soles_shrunk_by_its_margin():
    """The plan's soles and the feedforward's contact points are the model's soles shrunk by
    ``sole_margin`` (every corner 1 cm inside the model's sole); the footsteps keep the model's soles
    apart; a margin that leaves no sole is refused."""
    robot = load_robot("g1")
    model = robot_soles(robot)
    ctl = BipedController(robot)
    for side in (LEFT, RIGHT):
        full = model[ctl.side_foot[side]]
        sole = ctl.soles[side]
        assert sole.depth == full.depth and sole.frame == full.frame
        assert min(margin(c, full.corners) for c in sole.corners) == pytest.approx(0.01, abs=1e-9)
        points = ctl.feedback.feedforward.points[ctl.side_foot[side]]
        np.testing.assert_allclose(points[:, :2], sole.corners)
    assert ctl.planner.boxes[0] == model[ctl.side_foot[LEFT]].box[:4]
    with pytest.raises(ValueError, match="sole margin"):
        shrunk(model[0], model[0].inradius() + 0.001)
    assert shrunk(model[0], 0.0) is model[0]


# -- kinematic walks ---------------------------------------------------------------------------------
def _script(cmd, until):
    return lambda t: BaseCommand(*cmd) if t < until else BaseCommand()


@pytest.mark.parametrize("robot, cmd, seconds", [("g1", (0.2, 0.1, 0.3), 5.5), ("g1", (0.3, 0.0, 0.0), 5.5),
                                                 ("talos", (0.2, 0.0, 0.2), 7.0)])
def test_a_kinematic_walk_keeps_the_soles_still_the_zmp_inside_and_the_joints_in_limits(robot, cmd, seconds):
    w = kinematic_walk(robot, _script(cmd, 3.0), seconds)
    m = walk_metrics(w)
    o = w.controller.options
    assert m.ik_failed == 0 and m.outside_limits == 0
    assert m.slip < 1e-3
    assert m.planned_zmp_margin >= o.zmp_margin - 1e-9
    assert m.com_zmp_margin >= 0.01
    assert m.distance[0] > 0.3 * cmd[0] and w.states[-1].biped.phase in ("stop", "stand")
    s = w.states[-1]
    assert all(s.contacts) and np.abs(s.feet_positions - s.feet_targets).max() < 1e-4


def test_a_walk_starts_on_the_foot_the_command_leans_to_and_stops_in_double_support():
    ctl = BipedController(load_robot("g1"))
    phases, lifted = [], []
    for k in range(int(4.5 / 0.002)):
        t = k * 0.002
        s = ctl.tick(0.002, BaseCommand(vy=-0.1) if t < 1.2 else BaseCommand())
        phases.append(s.biped.phase)
        if s.biped.phase in ("left", "right") and (not lifted or lifted[-1][1] != s.biped.phase):
            lifted.append((t, s.biped.phase))
    assert phases[0] == "start"
    assert lifted[0][1] == "left"  # moving right: the right foot swings first, the robot on its left sole
    assert phases[-1] == "stand"
    s = ctl.tick(0.002)
    assert all(s.contacts) and s.gait == "stand" and not s.base_velocity.any()
    assert ctl.planner.is_nominal(ctl.stance[LEFT], ctl.stance[RIGHT], tol=0.02, yaw_tol=0.03)
    mid = 0.5 * (ctl._sole_center(ctl.stance[LEFT]) + ctl._sole_center(ctl.stance[RIGHT]))
    assert np.linalg.norm(s.biped.com[:2] - mid) < 0.01 and np.linalg.norm(ctl.lipm.cd) < 0.01
    assert s.base_position[1] < -0.05


def test_a_stand_command_finishes_the_step_in_progress():
    ctl = BipedController(load_robot("g1"))
    for _ in range(int(2.0 / 0.002)):
        s = ctl.tick(0.002, BaseCommand(vx=0.2))
    while s.biped.phase not in ("left", "right"):
        s = ctl.tick(0.002, BaseCommand(vx=0.2))
    swing = ctl.scheduler.swing
    foot = ctl.side_foot[swing]
    lifts = 0
    phases = []
    for _ in range(int(2.0 / 0.002)):
        prev = s
        s = ctl.tick(0.002, BaseCommand(gait="stand"))
        phases.append(s.biped.phase)
        if not prev.contacts[foot] and s.contacts[foot]:
            landed = s.feet_targets[foot]
        lifts += sum(p and not c for p, c in zip(prev.contacts, s.contacts))
    assert lifts == 0  # no new step
    assert "stop" in phases and phases[-1] == "stand"
    assert phases.index("stop") > 0 and set(phases[:phases.index("stop")]) == {"left" if swing == RIGHT else "right"}
    np.testing.assert_allclose(s.feet_targets[foot], landed)


def test_naming_the_walk_at_a_zero_command_steps_in_place_until_the_command_drops_it():
    """``gait walk`` at a zero velocity steps in place (both feet lift, the base stays); the same zero
    command without a gait stops once the feet are side by side; never named, the robot stands."""
    ctl = BipedController(load_robot("g1"))
    start = ctl.base_target.translation[:2].copy()
    lifted = {LEFT: 0, RIGHT: 0}
    for _ in range(int(4.0 / 0.002)):
        s = ctl.tick(0.002, BaseCommand(gait="walk"))
        if s.biped.phase in ("left", "right"):
            lifted[RIGHT if s.biped.phase == "left" else LEFT] += 1
    assert min(lifted.values()) > 0.5 / 0.002   # each foot in the air for over 0.5 s of the 4
    assert s.biped.phase != "stand" and np.linalg.norm(s.base_position[:2] - start) < 0.02
    for _ in range(int(3.0 / 0.002)):
        s = ctl.tick(0.002, BaseCommand())
    assert s.biped.phase == "stand" and all(s.contacts)
    still = BipedController(load_robot("g1"))
    assert {still.tick(0.002, BaseCommand()).biped.phase for _ in range(500)} == {"stand"}


def test_commands_outside_the_envelope_or_for_four_legs_are_refused():
    robot = load_robot("g1")
    ctl = BipedController(robot)
    env = ctl.options.envelope
    ctl.check_command(BaseCommand(vx=env.max_vx, vy=-env.max_vy, wz=env.max_wz, gait="walk"))
    for bad in [BaseCommand(vx=env.max_vx + 0.01), BaseCommand(vx=-env.max_vx_backward - 0.01),
                BaseCommand(vy=env.max_vy * 1.1), BaseCommand(wz=-env.max_wz - 0.1)]:
        with pytest.raises(ValueError, match="outside the walking envelope of robot 'g1'"):
            ctl.check_command(bad)
    with pytest.raises(ValueError, match="for four legs"):
        ctl.check_command(BaseCommand(gait="trot"))
    with pytest.raises(ValueError, match="direct foot targets"):
        ctl.set_feet({"left_ankle_roll_link": np.zeros(3)})
    ctl.set_feet({})
    for _ in range(1500):  # tick() clamps what check_command would refuse
        s = ctl.tick(0.002, BaseCommand(vx=2.0))
    assert s.base_velocity[0] == pytest.approx(env.max_vx)
    assert "vx -0.20 to +0.40 m/s" in walking_envelope(robot) and "trot" in walking_envelope(load_robot("go1"))
    assert walking_envelope(load_robot("go1")).endswith("swing apex 0.08 m")
    assert walking_envelope(load_robot("anymal_c")).endswith("swing apex 0.06 m")


def test_the_stream_gets_the_biped_controller_for_a_biped():
    assert isinstance(make_controller(load_robot("g1")), BipedController)
    assert isinstance(make_controller(load_robot("talos")), BipedController)
    assert isinstance(make_controller(load_robot("go1")), WalkingController)
    talos = biped_options(load_robot("talos"))
    assert talos.timing.single_support > biped_options(load_robot("g1")).timing.single_support


# -- the soles' feedforward -------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["g1", "talos"])
def test_soles_balance_a_biped_and_the_torques_are_the_inverse_dynamics(name):
    """With each sole's corners as contacts the feedforward balances a biped standing on two soles
    (the G1's two point feet cannot: the moment about the line between them), and on one sole in the middle
    of a step with the pendulum's acceleration ω²(c − p) at the planned ZMP p; applied at the
    corners, its forces make pinocchio's inverse dynamics (with that acceleration of the CoM)
    zero on the base and τ on the joints, and no corner pulls."""
    robot = load_robot(name)
    ctl = BipedController(robot)
    ff = ctl.feedback.feedforward
    m, d = robot.model, robot.model.createData()
    weight = pin.computeTotalMass(m) * 9.81
    if name == "g1":  # its CoM stands over the soles' centres, 3.5 cm ahead of the line between the ankle frames
        assert Feedforward(robot).compute(ctl.q, None, [True, True])[4].status == "unbalanced"
    cases = [(ctl.q.copy(), [True, True], np.zeros(6))]
    s = None
    while s is None or s.biped.phase not in ("left", "right") or ctl.scheduler.t < 0.5 * ctl.scheduler.duration():
        s = ctl.tick(0.002, BaseCommand(vx=0.2))
    accel = np.zeros(6)
    accel[:2] = ctl.lipm.omega ** 2 * (pin.centerOfMass(m, d, s.q)[:2] - s.biped.zmp[:2])
    cases.append((s.q.copy(), list(s.contacts), accel))
    for q, contacts, a in cases:
        tau, _, _, forces, info = ff.compute(q, None, contacts, None, None, a)
        assert info.status == "ok" and info.balanced, info
        fext = corner_forces(robot, ff, q, contacts, info.contact_forces)
        # the base's generalised forces of the CoM's acceleration: the ground must supply m·a besides the weight
        extra = ff._extra(q, None, a)
        g = pin.rnea(m, d, q, np.zeros(m.nv), np.zeros(m.nv), fext)
        assert np.abs(g[:6] + extra).max() < 1e-6 * weight
        np.testing.assert_allclose(g[robot.idx_v], tau, atol=1e-5 * weight)
        assert forces[:, 2].sum() == pytest.approx(weight, rel=1e-6)
