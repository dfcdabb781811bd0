"""IK methods: the registry, and each method's contract — a finite step that respects joint limits,
descent on the cost for the line-search methods, convergence on reachable targets, and placo's step
agreeing with the QP's."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import cost_of, method_step
from wbik.core import Configuration, IKSolver, load_robot
from wbik.core.diagnostics import total_manipulability
from wbik.core.kinematics import fd_jacobian_of
from wbik.core.limits import JointPositionLimit, JointVelocityLimit
from wbik.core.methods import METHOD_NAMES, METHODS, Method, make_method
from wbik.core.methods.base import gradient, line_search
from wbik.core.methods.newton import NewtonMethod
from wbik.core.methods.nullspace import manipulability_gradient
from wbik.core.methods.weighted_pinv import metric_diagonal
from wbik.core.problem import IKOptions
from wbik.core.tasks import BasePoseTask, FramePositionTask, PostureTask

ALL = ["qp", "pinv", "weighted_pinv", "dls", "nullspace", "jacobian_transpose", "gauss_newton", "newton", "placo"]
LINE_SEARCH = ["jacobian_transpose", "gauss_newton", "newton"]


def test_registry_has_every_method_with_one_interface():
    assert sorted(METHOD_NAMES) == sorted(ALL) and METHOD_NAMES[0] == "qp"  # the QP is the solver's own step
    for name, kind in METHODS.items():
        assert issubclass(kind, Method) and kind.name == name
        a, b = make_method(name), make_method(name, IKOptions())
        assert isinstance(a, kind) and a is not b  # one instance per solver: its state is its own
    with pytest.raises(ValueError, match="unknown method"):
        make_method("nope")


def test_a_methods_parameters_are_its_own_and_a_solve_sets_them():
    """The method object holds its parameters; a solve's options set them, and they stay set."""
    robot = load_robot("planar3")
    solver = IKSolver(robot, [FramePositionTask("tip", np.array([1.5, 1.0, 0.0]))], method="dls")
    dls = solver.method_object
    assert dls.dls_lambda == IKOptions().dls_lambda
    solver.solve(robot.q_stand, IKOptions(method="dls", dls_lambda=0.3))
    assert solver.method_object is dls and dls.dls_lambda == 0.3
    solver.method = "dls"  # the same method by name: the same object, its parameters kept
    assert solver.method_object is dls
    solver.solve(robot.q_stand)  # no options: the solver's method as it is
    assert solver.method == "dls" and dls.dls_lambda == 0.3
    solver.solve(robot.q_stand, IKOptions())  # options: their method (the QP by default)
    assert solver.method == "qp" and solver.method_object is None


def stance_problem(robot, rng, spread=0.3, posture=1e-3):
    """Feet at FK of a random configuration near the standing pose; base held where it stands."""
    qt = robot.q_stand.copy()
    qt[robot.idx_q] += rng.uniform(-spread, spread, robot.n_joints)
    qt = robot.clip(qt)
    ct = Configuration(robot, qt)
    tasks = [FramePositionTask(f, ct.position(f)) for f in robot.feet]
    if robot.floating:
        tasks.append(BasePoseTask.for_robot(robot, ct.placement(robot.base_frame).copy()))
    if posture:
        tasks.append(PostureTask(robot, robot.q_stand, posture))
    return tasks


def run(robot, method, tasks, limits, opts, q0, steps):
    q = q0.copy()
    for _ in range(steps):
        c = Configuration(robot, q)
        dq = method_step(method, c, tasks, limits, opts)
        assert dq.shape == (robot.nv,) and np.all(np.isfinite(dq))
        q = robot.clip(c.integrate(dq))
    c = Configuration(robot, q)
    return q, max(t.residual(c) for t in tasks if t.tracked)


@pytest.mark.parametrize("method", ALL)
@pytest.mark.parametrize("name", ["go1", "planar3"])
def test_every_method_reaches_a_reachable_target(method, name):
    robot = load_robot(name)
    tasks = stance_problem(robot, np.random.default_rng(5), posture=0.0)
    limits = [JointPositionLimit(robot)]
    c0 = Configuration(robot, robot.q_stand)
    start = max(t.residual(c0) for t in tasks)
    if method == "jacobian_transpose":
        # First order: linear convergence at the rate of the conditioning (slow for the Go1's base
        # + feet stack, about 3000 steps to 1e-7); ask for a twentyfold decrease in 400 steps.
        _, res = run(robot, method, tasks, limits, IKOptions(), robot.q_stand, 400)
        assert res < (1e-6 if name == "planar3" else 0.05 * start)
    else:
        _, res = run(robot, method, tasks, limits, IKOptions(damping=1e-12), robot.q_stand, 60)
        assert res < 1e-6


@pytest.mark.parametrize("method", ALL)
def test_every_method_keeps_joints_in_limits(method):
    """Targets far outside the workspace push joints to their limits; no method crosses them."""
    robot = load_robot("go1")
    c0 = Configuration(robot, robot.q_stand)
    rng = np.random.default_rng(9)
    tasks = [FramePositionTask(f, c0.position(f) + rng.normal(size=3) * 0.5) for f in robot.feet]
    tasks.append(PostureTask(robot, robot.q_stand, 1e-3))
    q, _ = run(robot, method, tasks, [JointPositionLimit(robot)], IKOptions(), robot.q_stand, 8)
    qj = robot.joints_of(q)
    assert np.all(qj >= robot.q_min - 1e-9) and np.all(qj <= robot.q_max + 1e-9)


@pytest.mark.parametrize("method", ["pinv", "dls", "gauss_newton", "newton", "placo"])
def test_velocity_limit_box_is_respected(method):
    robot = load_robot("go1")
    c = Configuration(robot, robot.q_stand)
    tasks = [FramePositionTask(f, c.position(f) * [1.5, 1.5, 1.0]) for f in robot.feet]
    dt = 0.002
    dq = method_step(method, c, tasks, [JointPositionLimit(robot), JointVelocityLimit(robot, dt)], IKOptions())
    assert np.all(np.abs(dq[robot.idx_v]) <= robot.v_max * dt + 1e-9)


@pytest.mark.parametrize("method", LINE_SEARCH)
def test_line_search_methods_decrease_the_cost_every_step(method):
    robot = load_robot("go1")
    tasks = stance_problem(robot, np.random.default_rng(3), spread=0.6)
    cost = cost_of(robot, tasks)
    q = robot.q_stand.copy()
    values = [cost(q)]
    for _ in range(10):
        c = Configuration(robot, q)
        q = robot.clip(c.integrate(method_step(method, c, tasks, [JointPositionLimit(robot)], IKOptions())))
        values.append(cost(q))
    # every accepted step lowers the line search's cost (the builder's); measured here by the tasks'
    # own errors, an accepted step at convergence may differ from the previous cost by rounding
    assert all(b <= a * (1 + 1e-12) for a, b in zip(values, values[1:]))
    assert values[-1] < 0.5 * values[0]


def test_line_search_returns_zero_without_descent():
    robot = load_robot("planar2")
    tasks = [FramePositionTask("tip", [0.5, 1.2, 0.0])]
    solver = IKSolver(robot, tasks)
    g = gradient(solver.fill(robot.q_stand))
    lb, ub = solver.bounds()
    assert np.all(line_search(solver, robot.q_stand, g, g, lb, ub) == 0.0)   # uphill: rejected
    assert np.any(line_search(solver, robot.q_stand, -g, g, lb, ub) != 0.0)


def test_newton_hessian_is_gauss_newton_at_the_solution_and_not_away():
    """At e = 0 the second-order term vanishes: H = JᵀW²J. Away from it, H differs by Σ(∂J/∂q)ᵀW²e."""
    robot = load_robot("planar2")
    c = Configuration(robot, robot.q_stand)
    at = [FramePositionTask("tip", c.position("tip"), weight=2.0)]
    J = at[0].jacobian(c)
    H = NewtonMethod().hessian(IKSolver(robot, at), c.q)
    assert H == pytest.approx(4.0 * J.T @ J, abs=1e-6)
    away = [FramePositionTask("tip", c.position("tip") + [0.3, -0.2, 0.0])]
    H_away = NewtonMethod().hessian(IKSolver(robot, away), c.q)
    assert np.max(np.abs(H_away - J.T @ J)) > 0.1
    # Exact second-order term for the 2-link arm: ∂²x/∂q² contracted with e, by finite differences of J.
    e = away[0].error(c)
    S = fd_jacobian_of(robot, c.q,
                       lambda x: FramePositionTask("tip", np.zeros(3)).jacobian(Configuration(robot, x)).T @ e)
    assert H_away == pytest.approx(J.T @ J - 0.5 * (S + S.T), abs=1e-6)


def test_newton_converges_quadratically_near_the_solution():
    robot = load_robot("planar2")
    q_star = np.array([0.4, 1.1])
    target = Configuration(robot, q_star).position("tip")
    tasks = [FramePositionTask("tip", target)]
    q = q_star + np.array([0.05, -0.04])
    errs = []
    for _ in range(4):
        c = Configuration(robot, q)
        errs.append(tasks[0].residual(c))
        q = robot.clip(c.integrate(method_step("newton", c, tasks, [JointPositionLimit(robot)],
                                               IKOptions(damping=1e-12))))
    assert errs[2] < 10 * errs[1] ** 2 and errs[3] < 1e-9


def test_manipulability_gradient_matches_full_finite_differences():
    robot = load_robot("go1")
    q = robot.random_q(np.random.default_rng(2), margin=0.1)
    g = manipulability_gradient(robot, q)
    g_full = fd_jacobian_of(robot, q, lambda x: np.array([total_manipulability(robot, x)]))[0]
    assert g == pytest.approx(g_full, abs=1e-6)
    assert np.allclose(g[:6], 0.0) and np.linalg.norm(g) > 1e-3


def test_nullspace_motion_raises_manipulability_without_moving_the_foot():
    """planar3 with a tip target met already: the whole step is null-space motion up ∇w."""
    robot = load_robot("planar3")
    q = np.array([0.3, 0.2, 0.25])   # a nearly straight, poorly conditioned arm
    c = Configuration(robot, q)
    tasks = [FramePositionTask("tip", c.position("tip"))]
    opts = IKOptions(nullspace_gain=0.5)
    q1, _ = run(robot, "nullspace", tasks, [JointPositionLimit(robot)], opts, q, 1)
    assert total_manipulability(robot, q1) > total_manipulability(robot, q)
    assert tasks[0].residual(Configuration(robot, q1)) < 1e-3    # first-order: only curvature moves it
    qn, res = run(robot, "nullspace", tasks, [JointPositionLimit(robot)], opts, q, 30)
    assert total_manipulability(robot, qn) > total_manipulability(robot, q) and res < 1e-9
    # It stops at a constrained maximum of w: the gradient projected on the null space vanishes.
    cn = Configuration(robot, qn)
    J = tasks[0].jacobian(cn)[:2]
    g = manipulability_gradient(robot, qn)
    assert np.linalg.norm(g - np.linalg.pinv(J) @ (J @ g)) < 1e-6 < np.linalg.norm(g)


def test_weighted_pinv_metric():
    robot = load_robot("go1")
    m = metric_diagonal(robot)
    assert m.shape == (robot.nv,) and np.all(m[:6] == 1.0)
    calf = robot.idx_v[2]
    assert m[calf] > m[robot.idx_v[1]]   # the slower calf (20 rad/s vs 30) costs more to move
    assert metric_diagonal(robot, tuple(range(1, 19))) == pytest.approx(np.arange(1, 19))
    with pytest.raises(ValueError):
        metric_diagonal(robot, (1.0, 2.0))


def test_placo_step_agrees_with_the_qp_step():
    """placo's KinematicsSolver and our QP solve the same problem: steps agree to placo's own
    regularisation (≈1e-7 here)."""
    robot = load_robot("go1")
    c = Configuration(robot, robot.q_stand)
    tasks = [FramePositionTask(f, c.position(f) + [0.02, 0.01, 0.03]) for f in robot.feet]
    tasks += [BasePoseTask.for_robot(robot, c.placement(robot.base_frame).copy()),
              PostureTask(robot, robot.q_stand, 1e-2)]
    opts = IKOptions(damping=1e-12)
    limits = [JointPositionLimit(robot)]
    a = method_step("qp", c, tasks, limits, opts)
    b = method_step("placo", c, tasks, limits, opts)
    assert np.max(np.abs(a)) > 0.05 and np.max(np.abs(a - b)) < 1e-5
    # Fixed base too (placo's free flyer is masked).
    arm = load_robot("planar2")
    ca = Configuration(arm, arm.q_stand)
    t = [FramePositionTask("tip", ca.position("tip") + [0.01, -0.02, 0.0])]
    assert method_step("placo", ca, t, [], opts) == pytest.approx(method_step("qp", ca, t, [], opts), abs=1e-6)
