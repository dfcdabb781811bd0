"""What a user may change on a task, and when it takes effect: one rule, tested every way.

The rule (wbik.core.tasks.task): a task's target, weight, gain and feedforward live in arrays the
task holds; assigning a property checks the value and copies it into them, writing into the arrays
a property returns changes them as written; every builder reads them again at its next fill. So
each case below changes one property one way on a solver that has already stepped (its layout made,
its compiled kernel too), then checks that the solver kept its builder, that the next QP's P and c
are those written out from the tasks' current values, that the next step is that QP's minimiser, and
that the change did change the QP — on the compiled path and on the numpy path. The walking
controller writes its targets, gains, feedforward and weights through the same properties; its
shaping survives every change of the solver's set-up.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from helpers import assert_same_qp, written_out_qp
from wbik.core import Configuration, IKSolver, load_robot
from wbik.core.limits import JointPositionLimit, JointVelocityLimit
from wbik.core.problem import IKOptions
from wbik.core.tasks import BasePoseTask, ComTask, FrameOrientationTask, FramePositionTask, PostureTask
from wbik.core.tasks.frame_rows import FrameTargets
from wbik.core.walking import BaseCommand, WalkingController


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


def _tasks(robot):
    """The stance problem (four feet, the base 2 cm down, posture), an orientation task on a foot and a
    planar CoM task: every kind of task, with targets a little off the standing pose."""
    c = Configuration(robot, robot.q_stand)
    feet = [FramePositionTask(f, c.position(f) + [0.005, 0.0, 0.004], 2.0) for f in robot.feet]
    base = BasePoseTask.from_xyzquat(robot.base_frame, robot.q_stand[:3] + [0.0, 0.0, -0.02], [0, 0, 0, 1],
                                     np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5]))
    tilted = pin.exp3(np.array([0.0, 0.02, 0.0])) @ c.placement(robot.feet[0]).rotation
    sole = FrameOrientationTask(robot.feet[0], tilted, 0.1)
    com = ComTask(pin.centerOfMass(robot.model, robot.model.createData(), robot.q_stand) + [0.003, 0.0, 0.0], 0.5,
                  axes=(0, 1))
    ref = robot.q_stand.copy()
    ref[robot.idx_q] += 0.02
    posture = PostureTask(robot, ref, 1e-3)
    return {"foot": feet[0], "feet": feet, "base": base, "sole": sole, "com": com, "posture": posture,
            "all": [*feet, base, sole, com, posture]}


R_SMALL = pin.exp3(np.array([0.01, -0.02, 0.03]))

# (property, way, change(tasks)) — every property a user changes, every way there is to change it
CHANGES = [
    ("foot target", "assignment", lambda t: setattr(t["foot"], "target", t["foot"].target + [0.01, 0.0, 0.0])),
    ("foot target", "in place", lambda t: t["foot"].target.__setitem__(2, t["foot"].target[2] + 0.01)),
    ("foot target", "setter", lambda t: FrameTargets(t["feet"]).set(
        np.array([f.target + [0.0, 0.01, 0.0] for f in t["feet"]]), None, 1.0)),
    ("base target", "assignment",
     lambda t: setattr(t["base"], "target", pin.SE3(R_SMALL, t["base"].target_translation))),
    ("base target", "in place", lambda t: t["base"].target_translation.__setitem__(0, 0.02)),
    ("base target", "in place (rotation)", lambda t: t["base"].target_rotation.__setitem__(slice(None), R_SMALL)),
    ("orientation target", "assignment", lambda t: setattr(t["sole"], "target", R_SMALL @ t["sole"].target)),
    ("orientation target", "in place", lambda t: t["sole"].target.__setitem__(slice(None), R_SMALL @ t["sole"].target)),
    ("com target", "assignment", lambda t: setattr(t["com"], "target", t["com"].target + [0.0, 0.004])),
    ("com target", "in place", lambda t: t["com"].target.__setitem__(1, 0.004)),
    ("posture ref", "assignment", lambda t: setattr(t["posture"], "ref", t["posture"].ref + 0.05)),
    ("posture ref", "in place", lambda t: t["posture"].ref.__setitem__(slice(0, 3), 0.1)),
    ("foot weight", "assignment (scalar)", lambda t: setattr(t["foot"], "weight", 10.0)),
    ("foot weight", "assignment (per row)", lambda t: setattr(t["foot"], "weight", [1.0, 2.0, 3.0])),
    ("foot weight", "in place (slice)", lambda t: t["foot"].weight.__setitem__(slice(None), 10.0)),
    ("foot weight", "in place (a row)", lambda t: t["foot"].weight.__setitem__(1, 0.0)),
    ("base weight", "in place", lambda t: t["base"].weight.__setitem__(slice(3, 6), 4.0)),
    ("com weight", "in place", lambda t: t["com"].weight.__imul__(3.0)),
    ("posture weight", "assignment", lambda t: setattr(t["posture"], "weight", 1e-2)),
    ("posture weight", "in place", lambda t: t["posture"].weight.__setitem__(0, 1.0)),
    ("foot gain", "assignment", lambda t: setattr(t["foot"], "gain", 0.5)),
    ("foot gain", "setter", lambda t: FrameTargets(t["feet"]).set(np.array([f.target for f in t["feet"]]), None, 0.3)),
    ("base gain", "assignment", lambda t: setattr(t["base"], "gain", 0.25)),
    ("com gain", "assignment", lambda t: setattr(t["com"], "gain", 0.5)),
    ("posture gain", "assignment", lambda t: setattr(t["posture"], "gain", 0.5)),
    ("foot feedforward", "assignment", lambda t: setattr(t["foot"], "feedforward", [0.002, 0.0, -0.001])),
    ("foot feedforward", "setter", lambda t: FrameTargets(t["feet"]).set(
        np.array([f.target for f in t["feet"]]), np.full((4, 3), 0.001), 1.0)),
    ("base feedforward", "assignment (6 rows)", lambda t: setattr(t["base"], "feedforward", np.full(6, 0.001))),
    ("base feedforward", "assignment (3 rows)", lambda t: setattr(t["base"], "feedforward", [0.0, 0.0, 0.002])),
    ("com feedforward", "assignment", lambda t: setattr(t["com"], "feedforward", [0.001, 0.0])),
    ("posture feedforward", "assignment", lambda t: setattr(t["posture"], "feedforward", np.full(12, 0.01))),
]


def _in_place_feedforward(t):
    t["foot"].feedforward = [0.001, 0.0, 0.0]
    return lambda: t["foot"].feedforward.__setitem__(1, 0.003)


def _feedforward_removed(t):
    t["base"].feedforward = np.full(6, 0.001)
    return lambda: setattr(t["base"], "feedforward", None)


# changes that need a first value set before the solver steps (then the change proper)
PREPARED = [("foot feedforward", "in place", _in_place_feedforward),
            ("base feedforward", "set to None", _feedforward_removed)]


def _check(robot, tasks, solver, q):
    config = Configuration(robot, q)
    qp = solver.qp(q)
    assert_same_qp(qp, written_out_qp(config, tasks, solver.limits, solver.damping))
    step = solver.step(q)
    assert not step.failed and not step.solver_called  # no bound binds: the step is −P⁻¹c
    assert np.abs(step.dq - np.linalg.solve(qp.P, -qp.c)).max() <= 1e-9
    return qp, step.dq


def _run_case(robot, prepare, native):
    t = _tasks(robot)
    change = prepare(t)
    solver = IKSolver(robot, t["all"])
    solver.builder.native = native
    q = robot.q_stand.copy()
    before, dq_before = _check(robot, t["all"], solver, q)
    builder = solver.builder
    change()
    after, dq_after = _check(robot, t["all"], solver, q)
    assert solver.builder is builder, "a change of a task's values must not lay the QP out again"
    assert not (np.array_equal(before.P, after.P) and np.array_equal(before.c, after.c)), "the change had no effect"
    assert np.abs(dq_after - dq_before).max() > 1e-9


@pytest.mark.parametrize("native", [True, False], ids=["kernel", "numpy"])
@pytest.mark.parametrize(("prop", "way", "change"), CHANGES, ids=[f"{p}, {w}" for p, w, _ in CHANGES])
def test_a_change_reaches_the_next_step(go1, prop, way, change, native):
    _run_case(go1, lambda t: (lambda: change(t)), native)


@pytest.mark.parametrize("native", [True, False], ids=["kernel", "numpy"])
@pytest.mark.parametrize(("prop", "way", "prepare"), PREPARED, ids=[f"{p}, {w}" for p, w, _ in PREPARED])
def test_a_prepared_change_reaches_the_next_step(go1, prop, way, prepare, native):
    _run_case(go1, prepare, native)


def test_the_solvers_damping_changes_without_a_new_layout(go1):
    t = _tasks(go1)
    solver = IKSolver(go1, t["all"])
    before, _ = _check(go1, t["all"], solver, go1.q_stand)
    builder = solver.builder
    solver.damping = 1e-3
    after, _ = _check(go1, t["all"], solver, go1.q_stand)
    assert solver.builder is builder and not np.array_equal(before.P, after.P)
    with pytest.raises(ValueError, match="damping"):
        solver.damping = -1.0
    assert solver.damping == 1e-3


def test_an_assignment_is_checked_an_in_place_write_is_taken_as_written(go1):
    t = _tasks(go1)
    foot = t["foot"]
    for bad in (-1.0, float("nan"), [1.0, 2.0]):
        with pytest.raises(ValueError, match="weight"):
            foot.weight = bad
    with pytest.raises(ValueError, match="gain"):
        foot.gain = 0.0
    with pytest.raises(ValueError, match="feedforward"):
        foot.feedforward = np.zeros(6)
    assert foot.weight.tolist() == [2.0, 2.0, 2.0] and foot.gain == 1.0 and foot.feedforward is None
    foot.weight[0] = np.nan  # not checked: the step it poisons fails, as a value, and moves nothing
    step = IKSolver(go1, t["all"]).step(go1.q_stand)
    assert step.failed and not step.dq.any() and np.array_equal(step.q, go1.q_stand)


def test_a_task_shared_by_two_solvers_is_read_by_both(go1):
    t = _tasks(go1)
    a, b = IKSolver(go1, t["all"]), IKSolver(go1, t["feet"] + [t["posture"]])
    for s in (a, b):
        s.step(go1.q_stand)
    t["foot"].target[0] += 0.01
    t["foot"].gain = 0.5
    _check(go1, t["all"], a, go1.q_stand)
    _check(go1, t["feet"] + [t["posture"]], b, go1.q_stand)


# -- through the walking controller ------------------------------------------------------------------
def _tick_is_the_written_out_qp(ctl, dt, command):
    """One controller tick: the next configuration is the minimiser of the QP written out from the
    tracking tasks' values after the tick (their targets, gains, feedforward and weights), integrated."""
    ik, robot = ctl.ik, ctl.robot
    q_from = ctl.q.copy()
    ctl.tick(dt, command)
    solver = ik.solver
    config = Configuration(robot, q_from)
    qp = written_out_qp(config, solver.tasks, solver.limits, solver.damping)
    from wbik.core.backends import make_backend

    dq = make_backend("daqp").solve(qp)
    expected = robot.clip(pin.integrate(robot.model, q_from, dq))
    assert np.abs(ctl.q - expected).max() <= 1e-9
    gains = {t.gain for t in solver.tasks if t.tracked}
    return gains, any(t.feedforward is not None for t in solver.tasks)


def test_the_walking_controllers_shaping_survives_every_change_of_the_solvers_set_up(go1):
    """The controller asks for gain K·dt < 1 and a feedforward on every foot and the base; each tick's
    step is the QP with them, before and after the solver's damping is set, a task added, a limit
    removed and added back (each of which used to lay the builder out again without them)."""
    ctl = WalkingController(go1)
    dt = 0.002
    walk = BaseCommand(0.3, 0.0, 0.2)
    for _ in range(60):  # into the trot: stance and swing weights alternate
        gains, ff = _tick_is_the_written_out_qp(ctl, dt, walk)
    assert gains == {min(ctl.ik.options.gain * dt, 1.0)} and gains != {1.0} and ff
    solver = ctl.ik.solver
    extra = FramePositionTask(go1.feet[0], np.zeros(3), 0.0)  # weight 0: changes the layout, not the answer
    changes = [lambda: setattr(solver, "damping", 1e-7), lambda: solver.add_task(extra),
               lambda: solver.remove_task(extra), lambda: solver.remove_limit(ctl.ik.velocity),
               lambda: solver.add_limit(ctl.ik.velocity)]
    for change in changes:
        change()
        for _ in range(5):
            gains, ff = _tick_is_the_written_out_qp(ctl, dt, walk)
        assert gains != {1.0} and ff


def test_the_controllers_settle_leaves_its_tasks_shaped_for_the_next_tick(go1):
    """settle() solves with gain 1 and no feedforward (the robot is placed, not moved) and removes and
    adds the velocity limit back: the next tick asks for K·dt and a feedforward again."""
    ctl = WalkingController(go1)
    ctl.ik.settle(ctl.q, ctl.feet_targets, ctl.base_target)
    gains, ff = _tick_is_the_written_out_qp(ctl, 0.002, BaseCommand(0.2, 0.0, 0.0))
    assert gains == {min(ctl.ik.options.gain * 0.002, 1.0)} and ff
    assert isinstance(ctl.ik.solver.limits[-1], JointVelocityLimit)
    assert isinstance(ctl.ik.solver.limits[0], JointPositionLimit)


def test_a_solve_applies_the_tasks_gains_and_reports_their_plain_errors(go1):
    """A whole solve steps with each task's gain too (its steps ask for gain·e) and judges convergence
    on the plain errors e, so a gain of one half still converges, to the same configuration."""
    t = _tasks(go1)
    tasks = t["feet"] + [t["base"], t["posture"]]
    plain = IKSolver(go1, tasks).solve(go1.q_stand, IKOptions(tolerance=1e-9))
    for task in tasks:
        task.gain = 0.5
    halved = IKSolver(go1, tasks).solve(go1.q_stand, IKOptions(tolerance=1e-9))
    assert plain.status.name == halved.status.name == "CONVERGED"
    assert halved.iterations > plain.iterations
    assert halved.max_residual <= 1e-9
    assert np.abs(halved.q - plain.q).max() <= 1e-6
