"""The one QP builder against the QP written out from the tasks' own errors and Jacobians, and the
solver's step (shortcut or backend) against the QP's minimiser."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from helpers import assert_same_qp, written_out_qp
from wbik.core import Configuration, IKSolver, QPBuilder, QPError, kkt_residual, load_robot, make_backend, solve_ik
from wbik.core.limits import ComSupportPolygonLimit, JointPositionLimit, JointVelocityLimit
from wbik.core.tasks import BasePoseTask, ComTask, FrameOrientationTask, FramePositionTask, PostureTask

STEP_TOL = 1e-8


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


def stance_tasks(robot, feet_offset=(0.0, 0.0, 0.0), base_dz=-0.03, q_targets=None):
    """Four foot position tasks, the base pose task and posture: the Go1 stance problem."""
    if q_targets is None:
        stand = Configuration(robot, robot.q_stand)
        feet = {f: stand.position(f) + np.asarray(feet_offset) for f in robot.feet}
    else:
        c = Configuration(robot, q_targets)
        feet = {f: c.position(f) for f in robot.feet}
    tasks = [FramePositionTask(f, p, 1.0) for f, p in feet.items()]
    tasks.append(BasePoseTask.from_xyzquat(robot.base_frame, robot.q_stand[:3] + [0, 0, base_dz], [0, 0, 0, 1], 1.0))
    tasks.append(PostureTask(robot, robot.q_stand, 1e-4))
    return tasks


def random_configs(robot, n, seed, margin=0.0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = robot.random_q(rng, margin)
        q[:3] += rng.normal(0, 0.02, 3)
        q[3:7] = pin.Quaternion(pin.exp3(rng.normal(0, 0.1, 3))).coeffs()
        out.append(q)
    return out


def test_builder_equals_the_written_out_qp(go1):
    """P, c, lb, ub of the builder equal the QP written out task by task, at random configurations,
    with an orientation task, a CoM task, velocity limits and a hard task among them."""
    stand = Configuration(go1, go1.q_stand)
    tasks = stance_tasks(go1, (0.02, -0.01, 0.03))
    tasks.insert(2,
                 FrameOrientationTask("FL_foot",
                                      pin.exp3(np.array([0.0, 0.2, 0.0])) @ stand.placement("FL_foot").rotation, 0.1))
    tasks.append(ComTask(pin.centerOfMass(go1.model, go1.model.createData(), go1.q_stand) + [0.01, 0, 0],
                         0.5, axes=(0, 1)))
    tasks[0] = FramePositionTask(tasks[0].frame, tasks[0].target, hard=True)
    limits = [JointPositionLimit(go1), JointVelocityLimit(go1, dt=0.002)]
    builder = QPBuilder(go1, tasks, limits, 1e-6)
    for q in random_configs(go1, 6, seed=1):
        config = Configuration(go1, q)
        builder.fill(config)
        builder.fill_constraints(config)
        assert_same_qp(builder.qp(), written_out_qp(config, tasks, limits, 1e-6))


def test_gain_and_feedforward_shape_the_asked_change(go1):
    """With shaping on, e* = gain·e + feedforward for soft and hard tasks alike."""
    stand = Configuration(go1, go1.q_stand)
    tasks = stance_tasks(go1, (0.02, 0.0, 0.01))
    for k, t in enumerate(tasks[:5]):
        t.gain = 0.3 + 0.1 * k
        t.feedforward = np.linspace(-0.01, 0.01, t.dim)
    tasks[1].hard = True
    limits = [JointPositionLimit(go1)]
    got = IKSolver(go1, tasks, limits, damping=1e-6).qp(stand.q)
    assert_same_qp(got, written_out_qp(stand, tasks, limits, 1e-6))


def test_targets_and_weights_change_in_place(go1):
    """A target moved in place, or a weight changed, is seen at the next fill without a new layout."""
    tasks = stance_tasks(go1)
    limits = [JointPositionLimit(go1)]
    solver = IKSolver(go1, tasks, limits)
    builder = solver.builder
    tasks[0].target = tasks[0].target + [0.0, 0.0, 0.05]
    tasks[4].target = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.1])), tasks[4].target_translation + [0.01, 0, 0])
    tasks[2].weight = 7.0
    config = Configuration(go1, go1.q_stand)
    assert_same_qp(solver.qp(go1.q_stand), written_out_qp(config, tasks, limits, 1e-6))
    assert solver.builder is builder


def test_step_is_the_minimiser_on_stance(go1):
    """On the stance problem no bound is active: the shortcut's step is the exact minimiser −P⁻¹c,
    and the backend called on the same QP (shortcut off) gives it too."""
    tasks = stance_tasks(go1, (0.01, 0.0, 0.01))
    solver = IKSolver(go1, tasks)
    step = solver.step(go1.q_stand)
    assert not step.solver_called and solver.solver_calls == 0
    qp = solver.qp(go1.q_stand)
    exact = np.linalg.solve(qp.P, -qp.c)
    assert np.abs(step.dq - exact).max() <= STEP_TOL
    for backend in ("daqp", "proxqp", "osqp"):
        forced = IKSolver(go1, tasks, backend=backend, shortcut=False).step(go1.q_stand)
        assert forced.solver_called
        assert np.abs(forced.dq - exact).max() <= STEP_TOL * max(1.0, np.abs(exact).max()), backend


@pytest.mark.parametrize("backend", ["daqp", "proxqp", "osqp"])
def test_step_with_active_bounds_solves_the_qp(go1, backend):
    """Far targets from random configurations push joints onto their limits: the backend runs and
    its step satisfies the QP's KKT conditions; the shortcut is taken only when it is feasible."""
    limits = [JointPositionLimit(go1)]
    called = 0
    for q, qt in zip(random_configs(go1, 8, seed=2), random_configs(go1, 8, seed=3)):
        tasks = stance_tasks(go1, q_targets=qt)
        solver = IKSolver(go1, tasks, limits, backend=backend)
        step = solver.step(q)
        qp = solver.qp(q)
        assert kkt_residual(qp, step.dq) <= 1e-9
        assert np.all(step.dq >= qp.lb - 1e-12) and np.all(step.dq <= qp.ub + 1e-12)
        j = step.q[go1.idx_q]
        assert np.all(j >= go1.q_min) and np.all(j <= go1.q_max)
        called += step.solver_called
    assert called > 0, "no case exercised the backend"


def test_inequality_rows(go1):
    """A CoM-in-support-polygon limit adds rows G Δq ≤ h: the step satisfies them and the KKT conditions."""
    stand = Configuration(go1, go1.q_stand)
    feet = np.array([stand.position(f) for f in go1.feet])
    limit = ComSupportPolygonLimit(go1, feet, margin=0.02)
    tasks = stance_tasks(go1, base_dz=0.0)
    tasks[4] = BasePoseTask.from_xyzquat(go1.base_frame, go1.q_stand[:3] + [0.3, 0, 0], [0, 0, 0, 1], 1.0)
    limits = [JointPositionLimit(go1), limit]
    solver = IKSolver(go1, tasks, limits)
    step = solver.step(go1.q_stand)
    assert step.solver_called, "the unconstrained step leaves the polygon: the backend must run"
    G, h = limit.inequality(stand)
    assert np.all(G @ step.dq <= h + 1e-9)
    assert kkt_residual(solver.qp(go1.q_stand), step.dq) <= 1e-9
    free = IKSolver(go1, tasks).step(go1.q_stand)
    assert np.any(G @ free.dq > h + 1e-6), "the test case must make the inequality active"


def test_hard_task(go1):
    """A hard foot task is an equality of the QP: J Δq = e exactly."""
    tasks = stance_tasks(go1, (0.02, 0.0, 0.02))
    tasks[0] = FramePositionTask(tasks[0].frame, tasks[0].target, 1.0, hard=True)
    config = Configuration(go1, go1.q_stand)
    step = IKSolver(go1, tasks).step(go1.q_stand)
    assert step.solver_called
    assert np.abs(tasks[0].jacobian(config) @ step.dq - tasks[0].error(config)).max() <= 1e-9


def test_infeasible_hard_tasks_fail_as_values(go1):
    """Two hard tasks that contradict each other: the step reports the failure and moves nothing;
    the backend called on that QP and the one-step function raise QPError."""
    stand = Configuration(go1, go1.q_stand)
    p = stand.position("FL_foot")
    tasks = [FramePositionTask("FL_foot", p + [0.5, 0, 0], hard=True),
             FramePositionTask("FL_foot", p - [0.5, 0, 0], hard=True)]
    tasks[1].name = "FL_foot_again"
    limits = [JointPositionLimit(go1)]
    for backend in ("daqp", "proxqp"):
        step = IKSolver(go1, tasks, limits, backend=backend).step(go1.q_stand)
        assert step.failed and step.message and np.array_equal(step.q, go1.q_stand) and not step.dq.any()
        with pytest.raises(QPError):
            make_backend(backend).solve(IKSolver(go1, tasks, limits).qp(stand.q))
        with pytest.raises(QPError):
            solve_ik(stand, tasks, limits, backend=backend)


def test_unknown_backend(go1):
    with pytest.raises(ValueError, match="unknown QP backend"):
        IKSolver(go1, stance_tasks(go1), backend="nope")
    with pytest.raises(ValueError, match="unknown method"):
        IKSolver(go1, stance_tasks(go1), method="nope")


def test_solve_ik_is_the_minimiser_of_the_written_out_qp(go1):
    tasks = stance_tasks(go1, (0.01, 0.02, 0.0))
    config = Configuration(go1, go1.q_stand)
    qp = written_out_qp(config, tasks, [JointPositionLimit(go1)], 1e-6)
    exact = np.linalg.solve(qp.P, -qp.c)
    assert np.abs(solve_ik(config, tasks, [JointPositionLimit(go1)], damping=1e-6) - exact).max() <= STEP_TOL
    assert np.abs(solve_ik(config, tasks, damping=1e-6) - exact).max() <= STEP_TOL  # joint limits by default
