"""core.solve as a loop: every method, the reported cost, failures as values, a solver reused across requests."""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin
import pytest

from wbik.core import Configuration, IKSolver, SolveStatus, load_robot, solve, solver as solver_module
from wbik.core.limits import JointPositionLimit
from wbik.core.methods import METHOD_NAMES
from wbik.core.problem import BaseTarget, FrameTarget, IKOptions, IKProblem
from wbik.core.tasks import FramePositionTask


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


def near_stance(robot, offset=(0.02, -0.01, 0.03), **opts):
    stand = Configuration(robot, robot.q_stand)
    feet = [FrameTarget(f, stand.position(f) + np.asarray(offset)) for f in robot.feet]
    base = BaseTarget(robot.q_stand[:3] - [0.0, 0.0, 0.02], robot.q_stand[3:7])
    return IKProblem(feet=feet, base=base, options=IKOptions(**opts))


def independent_cost(robot, problem, q):
    """½ Σ ‖W e‖² over the feet and the base, from forward kinematics done here."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    total = 0.0
    for t in problem.feet:
        e = t.position - data.oMf[robot.frame_id(t.frame)].translation
        total += 0.5 * t.weight**2 * float(e @ e)
    M = data.oMf[robot.frame_id(robot.base_frame)]
    b = problem.base
    R = pin.Quaternion(b.quat_xyzw[3], *b.quat_xyzw[:3]).normalized().matrix()
    e = np.concatenate([b.position - M.translation, pin.log3(R @ M.rotation.T)])
    return total + 0.5 * b.weight**2 * float(e @ e)


@pytest.mark.parametrize("method", list(METHOD_NAMES))
def test_each_method_through_the_loop(go1, method):
    problem = near_stance(go1, method=method, max_iterations=40 if method == "jacobian_transpose" else 100)
    start = independent_cost(go1, problem, go1.q_stand)
    result = solve(go1, problem)
    assert result.cost == pytest.approx(independent_cost(go1, problem, result.q), rel=1e-9, abs=1e-18)
    if method == "jacobian_transpose":  # first order: slow, but every accepted step went down
        assert result.status in (SolveStatus.MAX_ITERATIONS, SolveStatus.CONVERGED)
        assert result.cost < 0.5 * start
    else:
        assert result.status is SolveStatus.CONVERGED, result.message
        assert result.max_residual <= problem.options.tolerance


def test_best_effort_never_worse_than_the_seed(go1):
    """Whatever the ending, the returned configuration costs no more than the seed."""
    rng = np.random.default_rng(17)
    for _ in range(6):
        c = Configuration(go1, go1.random_q(rng))
        feet = [FrameTarget(f, c.position(f) + rng.normal(0, 0.2, 3)) for f in go1.feet]
        problem = IKProblem(feet=feet, base=BaseTarget(go1.q_stand[:3], go1.q_stand[3:7]),
                            options=IKOptions(max_iterations=50))
        result = solve(go1, problem)
        assert result.cost <= independent_cost(go1, problem, go1.q_stand) + 1e-15
        assert result.status in (SolveStatus.CONVERGED, SolveStatus.MAX_ITERATIONS, SolveStatus.UNREACHABLE)


def test_failed_step_is_a_value(go1):
    """Hard tasks that contradict each other make every QP infeasible: UNREACHABLE, no exception."""
    stand = Configuration(go1, go1.q_stand)
    p = stand.position("FL_foot")
    a = FramePositionTask("FL_foot", p + [0.3, 0, 0], hard=True)
    b = FramePositionTask("FL_foot", p - [0.3, 0, 0], hard=True)
    b.name = "FL_foot (again)"
    for method in ("qp", "pinv"):
        solver = IKSolver(go1, [a, b], [JointPositionLimit(go1)], method=method)
        result = solver.solve(go1.q_stand, IKOptions(method=method, max_iterations=50))
        assert result.status is SolveStatus.UNREACHABLE
        if method == "qp":
            assert "step failed" in result.message


def test_planar_arm(go1):
    """A fixed-base 2-link arm (l1 = l2 = 1): a reachable tip target converges, one at 2.5 m does not."""
    arm = load_robot("planar2")
    q = np.array([0.3, 1.1])
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    target = data.oMf[arm.frame_id("tip")].translation.copy()
    result = solve(arm, IKProblem(feet=[FrameTarget("tip", target)], options=IKOptions(posture_weight=0.0)))
    assert result.status is SolveStatus.CONVERGED, result.message
    pin.framesForwardKinematics(arm.model, data, result.q)
    assert np.linalg.norm(data.oMf[arm.frame_id("tip")].translation - target) <= 1e-6
    far = solve(arm,
                IKProblem(feet=[FrameTarget("tip", np.array([2.5, 0.0, 0.0]))], options=IKOptions(max_iterations=1000)))
    assert far.status is SolveStatus.UNREACHABLE and far.iterations < 200
    # best effort: the arm points at the target, nearly stretched (the stall rule stops the slow
    # approach to the straight, singular pose a few millimetres short)
    assert 0.5 <= far.residuals["tip"] < 0.51


def fresh_solve(robot, p):
    """``p`` solved by a solver made for it alone: its tasks, limits, damping, backend and options."""
    o = p.options
    return IKSolver(robot, p.tasks(robot), p.limits(robot), damping=o.damping, backend=o.backend).solve(p.seed, o)


@pytest.mark.parametrize("backend", ["daqp", "proxqp"])
def test_a_kept_solver_gives_the_answer_of_a_fresh_one(go1, backend):
    """``solve`` keeps a solver per problem layout for every request; a sequence of different requests
    (targets, weights, posture weights, with and without a base) gives what each request solved by
    a fresh solver gives: the same bits with daqp; with proxqp the same to 1e-9 (an iterative
    backend's last bits depend on its warm start)."""
    rng = np.random.default_rng(5)
    problems = []
    for k in range(6):
        c = Configuration(go1, go1.random_q(rng))
        base = BaseTarget(go1.q_stand[:3], go1.q_stand[3:7], 1.0 + k) if k % 3 else None
        problems.append(IKProblem(feet=[FrameTarget(f, c.position(f), 1.0 + 0.5 * (k % 2)) for f in go1.feet],
                                  base=base,
                                  options=IKOptions(tolerance=1e-5, restarts=5, time_budget_s=0.0, backend=backend,
                                                    posture_weight=1e-4 * (1 + k % 2))))
    in_sequence = [solve(go1, p) for p in problems]
    for p, seq in zip(problems, in_sequence):
        fresh = fresh_solve(go1, p)
        assert fresh.status is seq.status and fresh.restarts == seq.restarts
        if backend == "daqp":
            assert fresh.iterations == seq.iterations and np.array_equal(fresh.q, seq.q)
        else:
            assert np.abs(fresh.q - seq.q).max() <= 1e-9


def test_options_validate():
    for bad in ({"restarts": -1}, {"time_budget_s": -1.0}, {"dt": float("nan")},
                {"support_margin": -0.1}, {"random_seed": -3}):
        with pytest.raises(ValueError):
            IKOptions(**bad).validate()
    IKOptions(restarts=3, time_budget_s=0.0, dt=0.01).validate()


def test_cost_and_residuals_with_generic_and_hard_tasks(go1):
    """The builder's residuals and cost equal the tasks' own errors, for a layout with a
    generic tracked task (CoM) and a hard task, vector weights included."""
    from wbik.core.tasks import BasePoseTask, ComTask, PostureTask

    stand = Configuration(go1, go1.q_stand)
    com0 = pin.centerOfMass(go1.model, go1.model.createData(), go1.q_stand)
    tasks = [FramePositionTask(f, stand.position(f) + [0.01, 0.0, 0.0],
                               np.array([1.0, 2.0, 0.5])) for f in go1.feet[:3]]
    tasks.append(FramePositionTask(go1.feet[3], stand.position(go1.feet[3]) + [0.0, 0.01, 0.0],
                                   np.array([1.0, 3.0, 1.0]), hard=True))
    tasks.append(ComTask(com0 + [0.01, 0.0, 0.0], 0.7, axes=(0, 1)))
    tasks.append(BasePoseTask.from_xyzquat(go1.base_frame, go1.q_stand[:3], [0, 0, 0, 1], 2.0))
    tasks.append(PostureTask(go1, go1.q_stand, 1e-4))
    solver = IKSolver(go1, tasks, [JointPositionLimit(go1)])
    rng = np.random.default_rng(9)
    for _ in range(3):
        q = go1.random_q(rng, 0.2)
        builder = solver.fill(q)
        res, cost = builder.residuals(), builder.cost()
        c = Configuration(go1, q)
        tracked = [t for t in tasks if t.tracked]
        assert res == pytest.approx([np.linalg.norm(t.error(c)) for t in tracked], rel=1e-12, abs=1e-15)
        want = sum(0.5 * float(np.sum((np.broadcast_to(t.weight,
                                                       t.error(c).shape) * t.error(c)) ** 2)) for t in tracked)
        assert cost == pytest.approx(want, rel=1e-12)


def test_problem_without_targets_returns_the_seed():
    """Nothing tracked: converged at once on the (clipped) seed, with or without the posture pull."""
    go1 = load_robot("go1")
    for weight in (1e-4, 0.0):
        result = solve(go1, IKProblem(options=IKOptions(posture_weight=weight)))
        assert result.status is SolveStatus.CONVERGED and result.iterations == 0
        assert result.residuals == {}
        np.testing.assert_array_equal(result.q, go1.clip(go1.q_stand))


def _unreachable(robot):
    """Many iterations (a foot 1 m under its hip, restarts on): a solve of several milliseconds."""
    p = near_stance(robot, max_iterations=200, restarts=8, random_seed=3)
    p.feet[0] = FrameTarget(p.feet[0].frame, p.feet[0].position + [0.0, 0.0, -1.0])
    return p


def test_cpu_time_is_within_the_solve_time_and_shows_waiting(go1, monkeypatch):
    """``cpu_time_s`` is the solving thread's CPU time inside ``solve_time_s``: never more, and a
    wait inside the solve shows as wall time that is not CPU time. The wait is made certain, not
    left to the scheduler: the solve's last stage must take a lock that another thread holds for
    50 ms, so ``cpu_time_s ≤ solve_time_s − wait`` whatever the machine's load."""
    problem = _unreachable(go1)
    alone = solve(go1, problem)
    assert 0 < alone.cpu_time_s <= alone.solve_time_s
    assert alone.restarts > 0  # the long solve it was meant to be

    lock, arrived, waited = threading.Lock(), threading.Event(), []
    diagnostics = solver_module.leg_diagnostics

    def blocked_diagnostics(*args, **kwargs):
        arrived.set()
        t0 = time.perf_counter()
        with lock:  # blocks, without using CPU, until the holder lets go
            waited.append(time.perf_counter() - t0)
        return diagnostics(*args, **kwargs)

    def hold():  # holds the lock from before the solve until 50 ms after the solve reached it
        arrived.wait(60)
        time.sleep(0.05)
        lock.release()

    lock.acquire()
    holder = threading.Thread(target=hold)
    holder.start()
    monkeypatch.setattr(solver_module, "leg_diagnostics", blocked_diagnostics)
    try:
        contended = solve(go1, problem)
    finally:
        arrived.set()
        holder.join()
    # the solve did wait for the lock (50 ms, less what ran before its clock started)
    assert len(waited) == 1 and waited[0] >= 0.045
    assert 0 < contended.cpu_time_s <= contended.solve_time_s
    # the wait is in the wall time and not in the CPU time (1 ms for the two clocks' granularity)
    assert contended.cpu_time_s <= contended.solve_time_s - waited[0] + 1e-3
    assert contended.solve_time_s >= waited[0]
