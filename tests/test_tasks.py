"""Tasks: each Jacobian is minus the derivative of its error (checked by finite differences on the
Lie group), weights scale the cost, hard tasks are met exactly by a QP step, and fixed-base robots
refuse base tasks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbik.core import Configuration, IKSolver, load_robot, solve_ik
from wbik.core.kinematics import fd_jacobian_of
from wbik.core.limits import JointPositionLimit
from wbik.core.robot import planar2
from wbik.core.tasks import (
    BasePoseTask,
    ComTask,
    FrameOrientationTask,
    FramePoseTask,
    FramePositionTask,
    PostureTask,
)

ATOL = 1e-6


def random_q(robot, seed):
    rng = np.random.default_rng(seed)
    q = robot.random_q(rng, margin=0.05)
    if robot.floating:
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
    return q


def assert_jacobian_is_minus_de(robot, task, q):
    """J = −∂e/∂Δq at q (central differences along tangent directions)."""
    data = robot.model.createData()
    J_fd = -fd_jacobian_of(robot, q, lambda x: task.error(Configuration(robot, x, data)))
    J = task.jacobian(Configuration(robot, q))
    assert J.shape == J_fd.shape
    assert np.max(np.abs(J - J_fd)) < ATOL
    assert np.max(np.abs(J)) > 1e-2


def rotation_tasks_at(robot, q, frame):
    """Orientation and pose tasks whose target is the current placement: e = 0, where J = −∂e/∂Δq holds exactly."""
    M = Configuration(robot, q).placement(frame).copy()
    return [FrameOrientationTask(frame, M.rotation), FramePoseTask(frame, M)]


@pytest.mark.parametrize("name", ["go1", "talos", "planar3"])
def test_position_com_posture_jacobians(name):
    robot = load_robot(name)
    q = random_q(robot, 11)
    foot = robot.feet[0]
    tasks = [
        FramePositionTask(foot, np.array([0.3, -0.2, 0.1])),
        ComTask(np.array([0.1, 0.0, 0.4])),
        ComTask(np.array([0.1, 0.0]), axes=(0, 1)),
        PostureTask(robot, robot.q_stand, 1.0),
    ]
    for task in tasks:
        assert_jacobian_is_minus_de(robot, task, q)


@pytest.mark.parametrize("name", ["go1", "g1"])
def test_orientation_pose_and_base_jacobians_at_zero_error(name):
    robot = load_robot(name)
    q = random_q(robot, 12)
    base = Configuration(robot, q).placement(robot.base_frame).copy()
    for task in rotation_tasks_at(robot, q, robot.feet[1]) + [BasePoseTask.for_robot(robot, base)]:
        assert np.allclose(task.error(Configuration(robot, q)), 0.0, atol=1e-12)
        assert_jacobian_is_minus_de(robot, task, q)


def test_orientation_error_is_the_world_rotation_to_target():
    robot = load_robot("go1")
    c = Configuration(robot, robot.q_stand)
    R = c.placement("FL_foot").rotation
    w = np.array([0.1, -0.2, 0.3])
    task = FrameOrientationTask("FL_foot", pin.exp3(w) @ R)
    assert task.error(c) == pytest.approx(w, abs=1e-12)


def test_weight_scales_the_qp_cost():
    robot = load_robot("go1")
    c = Configuration(robot, robot.q_stand)
    t1 = FramePositionTask("FL_foot", np.array([0.2, 0.1, 0.05]), weight=1.0)
    t3 = FramePositionTask("FL_foot", np.array([0.2, 0.1, 0.05]), weight=3.0)
    qp1 = IKSolver(robot, [t1], [], damping=0.0).qp(c.q)
    qp3 = IKSolver(robot, [t3], [], damping=0.0).qp(c.q)
    assert qp3.P == pytest.approx(9 * qp1.P) and qp3.c == pytest.approx(9 * qp1.c)
    rows = FramePositionTask("FL_foot", np.zeros(3), weight=np.array([1.0, 2.0, 0.0]))
    qpr = IKSolver(robot, [rows], [], damping=0.0).qp(c.q)
    J = rows.jacobian(c)
    assert qpr.P == pytest.approx(J.T @ np.diag([1.0, 4.0, 0.0]) @ J)
    with pytest.raises(ValueError):
        FramePositionTask("FL_foot", np.zeros(3), weight=-1.0)
    with pytest.raises(ValueError):
        FramePositionTask("FL_foot", np.zeros(3), weight=float("nan"))


@pytest.mark.parametrize(
    "make",
    [
        lambda r, c: FramePositionTask("FL_foot", c.position("FL_foot") + [0.02, -0.01, 0.03], hard=True),
        lambda r, c: ComTask(
            c.data.oMi[1].translation * 0 + pin.centerOfMass(r.model, r.model.createData(), c.q) + [0.01, 0.01, 0.0],
            hard=True,
        ),
        lambda r, c: FramePoseTask(
            "RR_foot",
            pin.SE3(pin.exp3(np.array([0.0, 0.05, 0.0])), c.position("RR_foot") + [0.0, 0.0, 0.02])
            * pin.SE3(c.placement("RR_foot").rotation, np.zeros(3)),
            hard=True,
        ),
    ],
)
def test_hard_task_is_met_exactly_by_the_qp_step(make):
    """A hard task is the equality J Δq = e: a soft task pulling elsewhere cannot bend it."""
    robot = load_robot("go1")
    c = Configuration(robot, robot.q_stand)
    hard = make(robot, c)
    soft = FramePositionTask("FL_foot", c.position("FL_foot") + [-0.1, 0.1, 0.1], weight=10.0)
    posture = PostureTask(robot, robot.q_stand, 1e-3)
    dq = solve_ik(c, [hard, soft, posture], [JointPositionLimit(robot)], damping=1e-6)
    assert hard.jacobian(c) @ dq == pytest.approx(hard.error(c), abs=1e-7)


def test_com_task_moves_the_com_to_its_target():
    robot = load_robot("go1")
    q = robot.q_stand.copy()
    c = Configuration(robot, q)
    target = pin.centerOfMass(robot.model, robot.model.createData(), q) + np.array([0.03, -0.02, -0.02])
    feet = [FramePositionTask(f, c.position(f), hard=True) for f in robot.feet]
    com = ComTask(target, 1.0)
    for _ in range(20):
        dq = solve_ik(c, feet + [com, PostureTask(robot, robot.q_stand, 1e-4)], [JointPositionLimit(robot)],
                      damping=1e-6)
        c = Configuration(robot, robot.clip(c.integrate(dq)))
    assert np.linalg.norm(com.error(c)) < 1e-6
    assert max(np.linalg.norm(t.error(c)) for t in feet) < 1e-6


def test_fixed_base_robot_refuses_base_tasks():
    with pytest.raises(ValueError, match="fixed base"):
        BasePoseTask.for_robot(planar2(), pin.SE3.Identity())


def test_com_task_validates_axes():
    with pytest.raises(ValueError):
        ComTask(np.zeros(3), axes=(0, 0))
    with pytest.raises(ValueError):
        ComTask(np.zeros(2), axes=(0, 1, 2))
