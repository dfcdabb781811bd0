"""The one-shot calls, solve_ik(config, tasks) and solve(robot, problem): the answers of a held solver,
from a solver kept per (robot, task layout) and per thread, with joint limits unless told otherwise."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from wbik.core import Configuration, IKSolver, QPError, load_robot, oneshot, solve, solve_ik
from wbik.core.limits import JointPositionLimit, JointVelocityLimit
from wbik.core.problem import BaseTarget, FrameTarget, IKOptions, IKProblem
from wbik.core.tasks import BasePoseTask, FramePositionTask, PostureTask


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


def _feet(robot, offset=(0.0, 0.0, 0.0)):
    c = Configuration(robot, robot.q_stand)
    return [FramePositionTask(f, c.position(f) + np.asarray(offset), 2.0) for f in robot.feet]


def test_solve_ik_in_a_loop_is_a_held_solvers_step_on_one_kept_solver(go1):
    """A loop moving its tasks' targets and gains in place: every call gives the held solver's step
    to the bit, and the calls after the first reuse one solver (no rebuild)."""
    tasks = [*_feet(go1), PostureTask(go1, go1.q_stand, 1e-3)]
    held = IKSolver(go1, tasks)
    q = go1.q_stand.copy()
    kept_before = None
    for k in range(10):
        tasks[k % 4].target[2] += 0.002
        tasks[0].gain = 1.0 if k % 2 else 0.5
        dq = solve_ik(Configuration(go1, q), tasks)
        step = held.step(q)
        np.testing.assert_array_equal(dq, step.dq)
        kept = [s for key, s in oneshot._kept.steps.items() if key[1:5] == tuple(map(id, tasks[:4]))]
        assert len(kept) == 1
        assert kept_before is None or kept[0] is kept_before
        kept_before = kept[0]
        q = step.q


def test_solve_ik_keeps_joint_limits_unless_told_otherwise(go1):
    """``limits=None`` is the joint position limits, as for an IKSolver; ``limits=[]`` is none; the
    two are different solvers. Knees 1 mrad from full flexion, the feet held, the base asked 4 cm
    lower: the free step bends the knees past their limit, the default one stops at it."""
    q = go1.q_stand.copy()
    knees = [k for k, name in enumerate(go1.joint_names) if name.endswith("calf_joint")]
    q[go1.idx_q[knees]] = go1.q_min[knees] + 1e-3
    config = Configuration(go1, q)
    tasks = [FramePositionTask(f, config.position(f)) for f in go1.feet]
    tasks.append(BasePoseTask.from_xyzquat(go1.base_frame, q[:3] + [0.0, 0.0, -0.04], q[3:7]))
    limited = solve_ik(config, tasks)
    free = solve_ik(config, tasks, [])
    np.testing.assert_array_equal(limited, IKSolver(go1, tasks).step(q).dq)
    np.testing.assert_array_equal(free, IKSolver(go1, tasks, []).step(q).dq)
    q_limited = config.integrate(limited)[go1.idx_q]
    q_free = config.integrate(free)[go1.idx_q]
    assert np.all(q_limited >= go1.q_min - 1e-12) and np.all(q_limited <= go1.q_max + 1e-12)
    assert np.any(q_free[knees] < go1.q_min[knees] - 1e-4)


def test_solve_ik_takes_dt_damping_and_backend_per_call(go1):
    tasks = _feet(go1, (0.02, 0.0, 0.02))
    vel = JointVelocityLimit(go1, 1.0)
    limits = [JointPositionLimit(go1), vel]
    config = Configuration(go1, go1.q_stand)
    for dt, damping, backend in ((1e-3, 1e-6, "daqp"), (1e-3, 1e-2, "proxqp"), (10.0, 1e-6, "daqp")):
        dq = solve_ik(config, tasks, limits, dt=dt, damping=damping, backend=backend)
        ref = IKSolver(go1, tasks, limits, damping=damping, backend=backend).step(go1.q_stand, dt).dq
        assert np.abs(dq - ref).max() <= 1e-9
        assert vel.dt == dt
        assert np.all(np.abs(dq[go1.idx_v]) <= go1.v_max * dt * (1 + 1e-12))


def test_solve_ik_raises_for_a_qp_without_solution(go1):
    c = Configuration(go1, go1.q_stand)
    p = c.position("FL_foot")
    tasks = [FramePositionTask("FL_foot", p + [0.5, 0, 0], hard=True),
             FramePositionTask("FL_foot", p - [0.5, 0, 0], hard=True)]
    with pytest.raises(QPError):
        solve_ik(c, tasks)


def test_each_thread_keeps_its_own_solvers_and_at_most_kept_of_them(go1):
    tasks = _feet(go1)
    config = Configuration(go1, go1.q_stand)
    mine = solve_ik(config, tasks)
    theirs, kept = [], []

    def other():
        theirs.append(solve_ik(config, tasks))
        kept.append(list(oneshot._kept.steps.values()))

    t = threading.Thread(target=other)
    t.start()
    t.join()
    np.testing.assert_array_equal(mine, theirs[0])
    assert not set(map(id, kept[0])) & set(map(id, oneshot._kept.steps.values()))
    for _ in range(oneshot.KEPT + 5):
        solve_ik(config, _feet(go1))  # new task objects each time: a new layout each time
    assert len(oneshot._kept.steps) == oneshot.KEPT


def test_solve_gives_a_fresh_solvers_answer_and_keeps_one_solver_per_layout(go1):
    """Problems of one layout (other targets, weights, posture weight, seed) share one kept solver and
    each gets what a solver made for it alone answers, bit for bit; another layout gets another."""
    rng = np.random.default_rng(2)

    def problem(k, base=True):
        c = Configuration(go1, go1.random_q(rng))
        return IKProblem(feet=[FrameTarget(f, c.position(f), 1.0 + k % 3) for f in go1.feet],
                         base=BaseTarget(go1.q_stand[:3], go1.q_stand[3:7], 2.0 + k) if base else None,
                         seed=go1.q_stand if k % 2 else None,
                         options=IKOptions(tolerance=1e-5, posture_weight=1e-4 * (1 + k)))

    problems = [problem(k) for k in range(4)] + [problem(9, base=False)]
    for p in problems:
        got = solve(go1, p)
        o = p.options
        fresh = IKSolver(go1, p.tasks(go1), p.limits(go1), damping=o.damping, backend=o.backend).solve(p.seed, o)
        assert got.status is fresh.status and got.iterations == fresh.iterations
        np.testing.assert_array_equal(got.q, fresh.q)
        assert got.residuals == fresh.residuals
    layouts = {key[1:] for key in oneshot._kept.problems if key[0] == id(go1)}
    assert problems[0].layout() in layouts and problems[4].layout() in layouts
    assert problems[0].layout() == problems[3].layout() != problems[4].layout()


def test_solve_with_the_com_polygon_takes_each_problems_own_polygon(go1):
    """The CoM-in-support rows come from the problem's feet: a kept solver lays them out anew."""
    c = Configuration(go1, go1.q_stand)
    base = BaseTarget(go1.q_stand[:3] + [0.25, 0.0, 0.0], go1.q_stand[3:7])
    for shift in (0.0, 0.1):
        p = IKProblem(feet=[FrameTarget(f, c.position(f) + [shift, 0.0, 0.0]) for f in go1.feet], base=base,
                      options=IKOptions(com_in_support=True, support_margin=0.01))
        got = solve(go1, p)
        o = p.options
        fresh = IKSolver(go1, p.tasks(go1), p.limits(go1), damping=o.damping).solve(p.seed, o)
        np.testing.assert_array_equal(got.q, fresh.q)
