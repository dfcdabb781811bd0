"""The compiled kernel of the IK step against the numpy path it replaces, on every robot.

The kernel (wbik/core/kernel/step.c) fills the frame and posture rows with their shaping and
weights, forms the Gram matrix of the weighted rows (P and −c), computes the joint-limit box and
solves the unconstrained step; ``refine_box`` refines an iterative backend's answer on a box-only
QP. Each is compared here with the numpy form that a builder made with ``native=False`` (and
refine's ``native=False``) runs: the rows and the box to the bit, the Gram matrix and the step to
rounding. These tests are of the kernel itself: they skip where it is switched off
(``WBIK_KERNEL=0``, the suite's second pass), and the first one fails where it should be built and
is not.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings, strategies as st

from wbik.core import Configuration, IKSolver, QPBuilder, kernel, load_robot
from wbik.core.backends.daqp_backend import DaqpBackend
from wbik.core.backends.refine import refine
from wbik.core.kernel import _signature
from wbik.core.limits import JointPositionLimit, JointVelocityLimit
from wbik.core.qp import QP, QPError
from wbik.core.robot import robot_names
from wbik.core.tasks import BasePoseTask, ComTask, FramePoseTask, FramePositionTask, PostureTask

needs_kernel = pytest.mark.skipif(not kernel.AVAILABLE, reason=f"no compiled kernel: {kernel.WHY_NOT}")


@pytest.mark.skipif(kernel.SWITCHED_OFF, reason="the compiled kernel is switched off (WBIK_KERNEL=0)")
def test_the_kernel_is_built():
    """`make test` runs on the built package: a kernel that failed to compile must not pass unseen."""
    assert kernel.AVAILABLE, kernel.WHY_NOT
    assert kernel.WHY_NOT == ""


def test_available_and_why_not_agree():
    """WHY_NOT is empty exactly when the kernel is available; switched off, it says so."""
    assert kernel.AVAILABLE == (kernel.WHY_NOT == "")
    if kernel.SWITCHED_OFF:
        assert not kernel.AVAILABLE and "WBIK_KERNEL=0" in kernel.WHY_NOT


def test_lapack_signature_check_reads_cythons_names_for_double():
    """The dposv capsule's name is its C signature with Cython's name for scipy's ``double``:
    read as double, whatever module path Cython mangled into it; any other signature is refused."""
    want = "void (char *, int *, int *, double *, int *, double *, int *, int *)"
    for mangled in ("__pyx_t_5scipy_6linalg_13cython_lapack_d", "__pyx_t_5scipy_6linalg_14_cython_lapack_d",
                    "double"):
        name = f"void (char *, int *, int *, {mangled} *, int *, {mangled} *, int *, int *)"
        assert _signature(name.encode()) == want
    assert _signature(b"void (char *, int *, int *, float *, int *, float *, int *, int *)") != want
    assert _signature(b"void (char *, int *, int *, __pyx_t_5scipy_6linalg_13cython_lapack_s *, int *, "
                      b"__pyx_t_5scipy_6linalg_13cython_lapack_s *, int *, int *)") != want


def _tasks(robot, rng):
    """Position tasks on the feet (or the last frame), a pose task on one of them, the base pose when
    the robot floats, and posture: every kind of row the kernel fills, and a CoM task it does not."""
    stand = Configuration(robot, robot.q_stand)
    feet = list(robot.feet) or [robot.model.frames[-1].name]
    tasks = [FramePositionTask(f, stand.position(f) + rng.normal(0, 0.02, 3), 1.0 + rng.random()) for f in feet]
    R = pin.exp3(rng.normal(0, 0.3, 3))
    tasks.append(FramePoseTask(feet[0], pin.SE3(R, stand.position(feet[0])), 0.5))
    if robot.floating:
        tasks.append(BasePoseTask.from_xyzquat(robot.base_frame, robot.q_stand[:3] + [0, 0, -0.03],
                                               pin.Quaternion(pin.exp3(rng.normal(0, 0.1, 3))).coeffs(), 1.0))
        tasks.append(ComTask(pin.centerOfMass(robot.model, robot.model.createData(), robot.q_stand), 0.1))
    tasks.append(PostureTask(robot, robot.q_stand, 1e-3 * rng.random(robot.n_joints)))
    return tasks


def _configs(robot, rng, n):
    out = []
    for _ in range(n):
        q = robot.random_q(rng)
        if robot.floating:
            q[:3] += rng.normal(0, 0.05, 3)
            q[3:7] = pin.Quaternion(pin.exp3(rng.normal(0, 0.3, 3))).coeffs()
        out.append(q)
    return out


def _pair(robot, tasks, limits, damping=1e-6):
    native = QPBuilder(robot, tasks, limits, damping, native=True)
    numpy = QPBuilder(robot, tasks, limits, damping, native=False)
    return native, numpy


def _same_fill(a, b, ca, cb=None):
    """Fill both builders (at one configuration) and compare: rows, weights to the bit, M to rounding."""
    a.fill(ca)
    b.fill(cb or ca)
    np.testing.assert_array_equal(a.stacked, b.stacked)   # Jacobians and shaped errors: to the bit
    np.testing.assert_array_equal(a.w, b.w)
    np.testing.assert_array_equal(a.weighted, b.weighted)
    assert np.abs(a.gram - b.gram).max() <= 1e-14 * np.abs(b.gram).max()  # summed in another order
    np.testing.assert_array_equal(a.gram, a.gram.T)


@needs_kernel
@pytest.mark.parametrize("name", robot_names())
def test_rows_box_and_step_equal_the_numpy_path(name):
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    tasks = _tasks(robot, rng)
    limits = [JointPositionLimit(robot)]
    a, b = _pair(robot, tasks, limits)
    ca, cb = Configuration(robot, robot.q_stand), Configuration(robot, robot.q_stand)
    agree = 0
    for q in [robot.q_stand.copy(), *_configs(robot, rng, 12)]:
        ca.update(q)
        cb.update(q)
        _same_fill(a, b, ca, cb)
        assert a._kernel is not None and b._kernel is None
        a.fill_constraints(ca)
        b.fill_constraints(cb)
        np.testing.assert_array_equal(a.lb, b.lb)
        np.testing.assert_array_equal(a.ub, b.ub)
        xa, xb = a.unconstrained(ca), b.unconstrained(cb)
        assert (xa is None) == (xb is None)
        if xa is not None:
            agree += 1
            assert np.abs(xa - xb).max() <= 1e-10 * (1.0 + np.abs(xb).max())
    assert agree >= 1  # the standing pose's step is admitted: the comparison of steps ran


@needs_kernel
@pytest.mark.parametrize("name", robot_names())
def test_shaped_and_weighted_rows_equal_the_numpy_path(name):
    """Gains on every task (posture included), a 3-row feedforward on position tasks, a 3- and a
    6-row one on pose tasks, none on some, per-row weights, a task switched off: the kernel's rows
    are the numpy path's to the bit, fill after fill, as the tasks change between fills."""
    robot = load_robot(name)
    rng = np.random.default_rng(11)
    tasks = _tasks(robot, rng)
    frames = [t for t in tasks if isinstance(t, (FramePositionTask, FramePoseTask))]
    posture = tasks[-1]
    a, b = _pair(robot, tasks, [JointPositionLimit(robot)])
    ca, cb = Configuration(robot, robot.q_stand), Configuration(robot, robot.q_stand)
    for k, q in enumerate(_configs(robot, rng, 8)):
        for i, t in enumerate(frames):
            t.gain = [1.0, 0.25, 0.5, 1.0][(i + k) % 4]
            rows = [None, 3, t.dim][(i + k) % 3]
            t.feedforward = None if rows is None else rng.normal(0, 0.01, rows)
            t.weight = rng.random(t.dim) if k % 2 else 2.0
        posture.gain = [1.0, 0.5][k % 2]
        posture.feedforward = None if k % 3 else rng.normal(0, 0.01, posture.dim)
        for x in (a, b):
            x.set_enabled(frames[1], k % 4 != 1)
        ca.update(q)
        cb.update(q)
        _same_fill(a, b, ca, cb)
    frames[0].feedforward[0] += 0.5  # written in place: both read it at the next fill
    frames[0].weight[0] = 3.0
    _same_fill(a, b, ca, cb)


@needs_kernel
def test_gains_feedforward_and_weights_change_the_kernels_rows():
    """Each of a task's changeable arrays reaches the kernel's rows at the next fill."""
    robot = load_robot("go1")
    tasks = _tasks(robot, np.random.default_rng(3))
    foot, posture = tasks[0], tasks[-1]
    a = QPBuilder(robot, tasks, [JointPositionLimit(robot)])
    c = Configuration(robot, _configs(robot, np.random.default_rng(4), 1)[0])
    a.fill(c)
    before = a.stacked.copy(), a.w.copy()
    for change in (lambda: setattr(foot, "gain", 0.4), lambda: setattr(foot, "feedforward", [0.01, 0.0, 0.0]),
                   lambda: setattr(posture, "gain", 0.5), lambda: setattr(posture, "feedforward", np.ones(12)),
                   lambda: foot.weight.__setitem__(slice(None), 4.0), lambda: posture.weight.fill(0.5)):
        change()
        a.fill(c)
        assert not (np.array_equal(a.stacked, before[0]) and np.array_equal(a.w, before[1]))
        before = a.stacked.copy(), a.w.copy()


@needs_kernel
def test_targets_and_posture_references_moved_in_place_reach_the_kernel():
    robot = load_robot("go1")
    rng = np.random.default_rng(5)
    tasks = _tasks(robot, rng)
    native = IKSolver(robot, tasks)
    numpy = IKSolver(robot, tasks)
    numpy.builder.native = False
    q = robot.q_stand.copy()
    first = native.step(q).dq
    tasks[0].target[2] += 0.01
    posture = next(t for t in tasks if isinstance(t, PostureTask))
    posture.ref += 0.05
    a, b = native.step(q), numpy.step(q)
    assert np.abs(a.dq - first).max() > 1e-4
    assert np.abs(a.dq - b.dq).max() <= 1e-10 * (1.0 + np.abs(b.dq).max())
    with pytest.raises(ValueError, match="shape"):
        posture.ref = np.zeros(3)


@needs_kernel
def test_a_builder_filled_from_another_configuration_follows_its_data():
    robot = load_robot("go1")
    rng = np.random.default_rng(9)
    tasks = _tasks(robot, rng)
    a, b = _pair(robot, tasks, [JointPositionLimit(robot)])
    for q in _configs(robot, rng, 3):
        c = Configuration(robot, q)  # a new Data each time
        _same_fill(a, b, c)
        assert a._kernel is not None and a._kernel.data is c.data


@needs_kernel
def test_the_velocity_limit_in_the_kernel_bounds_and_checks_the_step_as_numpy_does():
    """The joint velocity limit is a speed segment of the kernel: its box intersected with the
    position limit's, and a step beyond it refused, as on the numpy path; a new dt reaches the kernel."""
    robot = load_robot("go1")
    tasks = _tasks(robot, np.random.default_rng(2))
    vel = JointVelocityLimit(robot, dt=1e-3)
    a, b = _pair(robot, tasks, [JointPositionLimit(robot), vel])
    c = Configuration(robot, robot.q_stand)
    for x in (a, b):
        x.fill(c)
        x.fill_constraints(c)
    assert a._python_limits == [] and b._kernel is None  # the kernel holds both limits
    np.testing.assert_array_equal(a.lb, b.lb)
    np.testing.assert_array_equal(a.ub, b.ub)
    assert np.isfinite(a.lb[robot.idx_v]).all() and (a.ub[robot.idx_v] <= robot.v_max * 1e-3 + 1e-15).all()
    assert a.unconstrained(c) is None and b.unconstrained(c) is None  # 1 ms of travel does not admit the step
    vel.dt = 10.0  # ten seconds of travel: the box is the position limit's again, and the step is admitted
    for x in (a, b):
        x.fill_constraints(c)
    np.testing.assert_array_equal(a.lb, b.lb)
    np.testing.assert_array_equal(a.ub, b.ub)
    xa, xb = a.unconstrained(c), b.unconstrained(c)
    assert xa is not None and xb is not None
    assert np.abs(xa - xb).max() <= 1e-10 * (1.0 + np.abs(xb).max())
    # the kernel's check against its own bound, a joint at a time: just inside admitted, just beyond not
    step = robot.v_max * 10.0
    j = int(np.argmax(np.abs(xa[robot.idx_v]) / step))
    ratio = abs(xa[robot.idx_v][j]) / step[j]
    for scale, admitted in ((ratio * (1 + 1e-9), True), (ratio * (1 - 1e-9), False)):
        vel.scale = scale
        vel.dt = 10.0 * (1 + 1e-12) if admitted else 10.0  # a dt change recomputes the step with the new scale
        for x in (a, b):
            x.fill(c)
            x.fill_constraints(c)
        assert (a.unconstrained(c) is not None) == admitted == (b.unconstrained(c) is not None)


@needs_kernel
def test_a_task_in_two_builders_reads_the_same_arrays_in_both():
    """Tasks are never moved into a builder: one in two builders (native and not) at once gives each the
    rows a builder made afresh gives, before and after its gain, feedforward and target change."""
    robot = load_robot("go1")
    rng = np.random.default_rng(13)
    tasks = _tasks(robot, rng)
    foot = tasks[0]
    foot.gain, foot.feedforward = 0.3, [0.01, -0.02, 0.005]
    first = QPBuilder(robot, tasks, [JointPositionLimit(robot)])
    second = QPBuilder(robot, [foot, tasks[-1]], [JointPositionLimit(robot)])
    c = Configuration(robot, robot.q_stand)
    for change in (lambda: None, lambda: setattr(foot, "feedforward", None),
                   lambda: setattr(foot, "gain", 0.7), lambda: foot.target.__setitem__(0, 0.3)):
        change()
        for built, sub in ((first, tasks), (second, [foot, tasks[-1]])):
            built.fill(c)
            fresh = QPBuilder(robot, sub, [JointPositionLimit(robot)], native=False)
            fresh.fill(c)
            np.testing.assert_array_equal(built.stacked, fresh.stacked)
    assert foot.gain == 0.7 and foot.feedforward is None


@pytest.mark.parametrize("bad", [[0.1, 0.2], np.zeros(5), np.zeros((3, 2)), 0.5])
def test_a_feedforward_of_the_wrong_size_is_refused(bad):
    robot = load_robot("go1")
    t = FramePositionTask(robot.feet[0], np.zeros(3))
    with pytest.raises(ValueError, match="feedforward"):
        t.feedforward = bad
    b = QPBuilder(robot, [t], [JointPositionLimit(robot)])
    b.fill(Configuration(robot, robot.q_stand))  # laid out: refused the same way
    with pytest.raises(ValueError, match="feedforward"):
        t.feedforward = bad
    assert t.feedforward is None


@st.composite
def box_qps(draw):
    """A random strictly convex QP with a box (some sides infinite), conditioned from 1 to ~1e8."""
    n = draw(st.integers(1, 24))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n + 2, n))
    P = A.T @ A + 10 ** draw(st.floats(-8, 0)) * np.eye(n)
    c = rng.normal(size=n) * 10 ** draw(st.floats(-3, 2))
    lb = np.where(rng.random(n) < 0.7, -rng.random(n), -np.inf)
    ub = np.where(rng.random(n) < 0.7, rng.random(n), np.inf)
    return QP(P, c, None, None, lb, ub), rng, draw(st.floats(-12, -5))


@needs_kernel
@settings(max_examples=300, deadline=None)
@given(box_qps())
def test_refine_box_equals_the_numpy_rounds(case):
    qp, rng, noise = case
    try:
        exact = DaqpBackend().solve(qp)
    except QPError:
        return
    x0 = exact + rng.normal(size=qp.n) * 10 ** noise
    a, ok_a = refine(qp, x0)
    b, ok_b = refine(qp, x0, native=False)
    assert ok_a == ok_b
    if ok_a:
        assert np.abs(a - b).max() <= 1e-9 * (1.0 + np.abs(b).max())
        assert np.all(a >= qp.lb) and np.all(a <= qp.ub)
    else:
        np.testing.assert_array_equal(a, x0)


@needs_kernel
def test_the_kernel_refuses_arrays_it_cannot_read():
    x = np.zeros(3)
    P, c, lb, ub = np.eye(3), np.ones(3), -np.ones(3), np.ones(3)
    assert kernel.refine_box(P, c, lb, ub, np.zeros(3), 1e-9, x) == 1
    with pytest.raises(TypeError, match="float64"):
        kernel.refine_box(P.astype(np.float32), c, lb, ub, np.zeros(3), 1e-9, x)
    with pytest.raises(ValueError, match="agree in size"):
        kernel.refine_box(P, c[:2], lb, ub, np.zeros(3), 1e-9, x)
    with pytest.raises(ValueError):  # read-only output
        x.flags.writeable = False
        kernel.refine_box(P, c, lb, ub, np.zeros(3), 1e-9, x)
    robot = load_robot("go1")
    b = QPBuilder(robot, _tasks(robot, np.random.default_rng(1)), [JointPositionLimit(robot)])
    c0 = Configuration(robot, robot.q_stand)
    b.fill(c0)
    with pytest.raises(TypeError, match="q must be a 1-D float64"):
        b._kernel.fill(np.zeros(robot.nq, dtype=np.float32))
    with pytest.raises(ValueError, match="shorter"):
        b._kernel.fill(np.zeros(3))


@needs_kernel
def test_a_kernel_that_never_initialised_or_failed_to_refuses_every_call():
    Kernel = kernel._step.Kernel
    bare = Kernel.__new__(Kernel)
    for call in (lambda: bare.solve(np.zeros(3)), lambda: bare.fill(np.zeros(3)), lambda: bare.bounds(np.zeros(3))):
        with pytest.raises(RuntimeError, match="not initialised"):
            call()
    robot = load_robot("go1")
    b = QPBuilder(robot, _tasks(robot, np.random.default_rng(4)), [JointPositionLimit(robot)])
    b.fill(Configuration(robot, robot.q_stand))
    k = b._kernel._k
    with pytest.raises(ValueError):  # a second __init__ with an M of the wrong shape
        k.__init__(b._kernel._jw, [], [], [], [], b.stacked, b.w, b.weighted, np.zeros((3, 3)), b._kernel.x, b.lb,
                   b.ub, robot.nq)
    with pytest.raises(RuntimeError, match="not initialised"):
        k.fill(robot.q_stand)


@pytest.mark.parametrize("bad", ["nan lower bound", "nan tolerance", "nan in P", "inf in c"])
@needs_kernel
def test_refine_box_confirms_nothing_on_nan_and_agrees_with_numpy(bad):
    """A NaN anywhere confirms nothing; an infinite c (an infinite tolerance) confirms the box's
    corner on both paths alike."""
    n = 4
    P, c = np.eye(n) * 2.0, np.array([1.0, -1.0, 0.5, 3.0])
    lb, ub = -np.ones(n) * 0.2, np.ones(n) * 0.2
    tol = 1e-9
    if bad == "nan lower bound":
        lb[0] = np.nan
    elif bad == "nan tolerance":
        tol = float("nan")
    elif bad == "nan in P":
        P[3, 3] = np.nan
    else:
        c[1] = np.inf
    qp = QP(P, c, None, None, lb, ub)
    x0 = np.clip(-c / 2.0, lb, ub)
    a, ok_a = refine(qp, x0, tol)
    b, ok_b = refine(qp, x0, tol, native=False)
    assert ok_a == ok_b
    np.testing.assert_array_equal(a, b)
    if bad != "inf in c":
        assert not ok_a
        np.testing.assert_array_equal(a, x0)
