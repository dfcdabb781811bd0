"""Limits: joint positions are never crossed, velocities are bounded by v_max·dt, and the CoM stays
inside the support polygon shrunk by its margin."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings, strategies as st

from wbik.core import Configuration, load_robot, solve_ik
from wbik.core.limits import ComSupportPolygonLimit, JointPositionLimit, JointVelocityLimit, Limit
from wbik.core.tasks import ComTask, FramePositionTask, PostureTask


def test_limit_base_has_no_inequality_and_a_free_box():
    c = Configuration(load_robot("planar2"), np.array([0.1, 0.2]))
    lb, ub = Limit().bounds(c)
    assert np.all(lb == -np.inf) and np.all(ub == np.inf)
    assert Limit().inequality(c) is None
    assert JointPositionLimit(c.robot).inequality(c) is None


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), reach=st.floats(0.05, 1.0))
def test_joint_position_limits_hold_after_a_step(seed, reach):
    """Targets far out pull joints past their limits; the step stops exactly at them."""
    robot = load_robot("go1")
    rng = np.random.default_rng(seed)
    c = Configuration(robot, robot.random_q(rng))
    tasks = [FramePositionTask(f, c.position(f) + rng.normal(size=3) * reach) for f in robot.feet]
    dq = solve_ik(c, tasks, [JointPositionLimit(robot)], damping=1e-6)
    qj = robot.joints_of(c.integrate(dq))
    assert np.all(qj >= robot.q_min - 1e-8) and np.all(qj <= robot.q_max + 1e-8)


def test_joint_position_limit_never_pushes_further_out():
    robot = load_robot("go1")
    q = robot.q_stand.copy()
    q[robot.idx_q[2]] = robot.q_max[2] + 0.1     # outside its limit
    lb, ub = JointPositionLimit(robot).bounds(Configuration(robot, q))
    assert ub[robot.idx_v[2]] == 0.0 and lb[robot.idx_v[2]] == pytest.approx(robot.q_min[2] - q[robot.idx_q[2]])
    assert np.all(lb[:6] == -np.inf) and np.all(ub[:6] == np.inf)   # the base is free


@pytest.mark.parametrize("dt", [0.001, 0.005])
def test_joint_velocity_limit_bounds_the_step(dt):
    robot = load_robot("go1")
    c = Configuration(robot, robot.q_stand)
    # Feet spread outward: the base alone cannot do that, the joints must move.
    tasks = [FramePositionTask(f, c.position(f) * [1.5, 1.5, 1.0]) for f in robot.feet]
    free = solve_ik(c, tasks, [JointPositionLimit(robot)], damping=1e-6)
    assert np.any(np.abs(free[robot.idx_v]) > robot.v_max * dt)   # without the limit the step is too fast
    dq = solve_ik(c, tasks, [JointPositionLimit(robot), JointVelocityLimit(robot, dt)], damping=1e-6)
    step = np.abs(dq[robot.idx_v])
    assert np.all(step <= robot.v_max * dt + 1e-9)
    assert np.any(step >= robot.v_max * dt * 0.999)   # some joint runs at its limit: the bound is active
    with pytest.raises(ValueError):
        JointVelocityLimit(robot, 0.0)


def test_joint_velocity_limit_follows_its_period_and_scale_however_they_are_set_again():
    robot = load_robot("go1")
    c = Configuration(robot, robot.q_stand)
    lim = JointVelocityLimit(robot, 0.002)
    v = robot.idx_v
    assert np.array_equal(lim.bounds(c)[1][v], robot.v_max * 0.002)
    lim.dt = 0.002  # the same period again (every walking tick): the same bounds
    assert np.array_equal(lim.bounds(c)[1][v], robot.v_max * 0.002)
    lim.scale = 0.5
    lim.dt = 0.002  # the same period, another scale: bounds for the new scale
    assert np.array_equal(lim.bounds(c)[1][v], robot.v_max * 0.002 * 0.5)
    lim.dt = 0.004
    assert np.array_equal(lim.bounds(c)[1][v], robot.v_max * 0.004 * 0.5) and lim.dt == 0.004
    for bad in (0.0, -0.002, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt must be positive and finite"):
            lim.dt = bad
    assert lim.dt == 0.004  # a refused period changes nothing


def test_fixed_base_limits():
    robot = load_robot("planar2")
    c = Configuration(robot, np.array([3.0, -3.0]))
    lb, ub = JointPositionLimit(robot).bounds(c)
    assert ub == pytest.approx([np.pi - 3.0, np.pi + 3.0]) and lb == pytest.approx([-np.pi - 3.0, -np.pi + 3.0])


# --- centre of mass in the support polygon ---------------------------------------------------------


def stance(robot, q):
    c = Configuration(robot, q)
    return np.array([c.position(f) for f in robot.feet])


def com_xy(robot, q):
    return pin.centerOfMass(robot.model, robot.model.createData(), q)[:2]


def test_support_polygon_geometry():
    robot = load_robot("go1")
    lim = ComSupportPolygonLimit(robot, [[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], margin=0.1)
    assert len(lim.vertices) == 4                        # the interior point is not a vertex
    assert lim.signed_distance([0.5, 0.5]) == pytest.approx(0.5)
    assert lim.signed_distance([1.5, 0.5]) == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="collinear"):
        ComSupportPolygonLimit(robot, [[0, 0], [1, 0], [2, 0]])
    with pytest.raises(ValueError):
        ComSupportPolygonLimit(robot, [[0, 0], [1, 0]])
    with pytest.raises(ValueError):
        ComSupportPolygonLimit(robot, [[0, 0], [1, 0], [0, 1]], margin=-0.1)


def test_support_polygon_rows_are_the_linearised_distances():
    """h − G Δq = signed distance − margin of the linearised CoM, for any step."""
    robot = load_robot("go1")
    q = robot.q_stand
    lim = ComSupportPolygonLimit(robot, stance(robot, q), margin=0.02)
    G, h = lim.inequality(Configuration(robot, q))
    rng = np.random.default_rng(0)
    J = pin.jacobianCenterOfMass(robot.model, robot.model.createData(), q)[:2]
    for _ in range(10):
        dq = rng.normal(size=robot.nv) * 1e-2
        predicted = com_xy(robot, q) + J @ dq
        assert np.min(h - G @ dq) == pytest.approx(lim.signed_distance(predicted) - 0.02, abs=1e-12)


def test_com_is_held_inside_the_shrunk_polygon():
    """A CoM task pulls the CoM far outside the polygon; the limit stops it at the margin."""
    robot = load_robot("go1")
    q = robot.q_stand.copy()
    margin = 0.03
    feet_p = stance(robot, q)
    lim = ComSupportPolygonLimit(robot, feet_p, margin=margin)
    assert lim.signed_distance(com_xy(robot, q)) > margin
    feet = [FramePositionTask(f, p, hard=True) for f, p in zip(robot.feet, feet_p)]
    pull = ComTask(np.array([0.6, 0.0]), weight=1.0, axes=(0, 1))   # far in front of the front feet
    limits = [JointPositionLimit(robot), lim]
    c = Configuration(robot, q)
    for _ in range(30):
        dq = solve_ik(c, feet + [pull, PostureTask(robot, robot.q_stand, 1e-3)], limits, damping=1e-6)
        c = Configuration(robot, robot.clip(c.integrate(dq)))
        assert lim.signed_distance(com_xy(robot, c.q)) > margin - 5e-3   # linearisation error of a big first step only
    d = lim.signed_distance(com_xy(robot, c.q))
    assert d == pytest.approx(margin, abs=1e-4)   # it went as far as allowed, and stopped there
    assert com_xy(robot, c.q)[0] > com_xy(robot, q)[0] + 0.05
