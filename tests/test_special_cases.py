"""The textbook methods are special cases of the one weighted QP (MISSION.md, "The math in one page").

With no active inequality, each closed form equals a QP solved by a real backend, to 1e-8:

* ``pinv``: J⁺e = argmin ½‖Δq‖² s.t. JΔq = e, and the limit λ → 0 of the soft QP ½‖JΔq − e‖² + ½λ‖Δq‖²;
* ``weighted_pinv``: M⁻¹Jᵀ(JM⁻¹Jᵀ)⁻¹e = argmin ½ΔqᵀMΔq s.t. JΔq = e;
* ``nullspace``: J⁺e + (I − J⁺J)q̇₀ = argmin ½‖Δq − q̇₀‖² s.t. JΔq = e;
* ``dls``: Jᵀ(JJᵀ + λ²I)⁻¹e = the soft QP with Λ = λ²I;
* ``jacobian_transpose``: Jᵀe = −∇(½‖e‖²).

The QPs are posed with the project's own tasks (a hard task for the constraint, a constant soft task
for the metric or the secondary objective) and solved by the solver's own QP step, with every backend.
Random Jacobians come from hypothesis (conditioning bounded, so 1e-8 is meaningful); real ones are
foot Jacobians of real robots.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from helpers import cost_of, method_step
from wbik.core import Configuration, IKSolver, load_robot
from wbik.core.kinematics import fd_jacobian_of
from wbik.core.limits import JointPositionLimit
from wbik.core.methods.base import gradient
from wbik.core.methods.nullspace import NullspaceMethod
from wbik.core.problem import IKOptions
from wbik.core.tasks import FramePositionTask, Task

TOL = 1e-8
BACKENDS = ("daqp", "proxqp", "osqp")


class ConstantTask(Task):
    """A task with a fixed J and e (a random Jacobian, or a metric / secondary-objective term)."""

    def __init__(self, J, e, weight=1.0, hard=False, tracked=True):
        super().__init__(weight, hard)
        self.J = np.asarray(J, dtype=float)
        self.e = np.asarray(e, dtype=float)
        self.tracked = tracked
        self.name = "constant"

    def error(self, config):
        return self.e

    def jacobian(self, config):
        return self.J


def qp(config, tasks, damping, backend="daqp"):
    return method_step("qp", config, tasks, [], IKOptions(damping=damping, backend=backend))


def hard(task):
    return ConstantTask(task.jacobian(None) if isinstance(task, ConstantTask) else task.J, task.e, hard=True)


def check_all(config, J, e, rng, limits=()):
    """Every special case at ``config`` for the task (J, e)."""
    robot = config.robot
    n = J.shape[1]
    soft = ConstantTask(J, e)
    hard_task = ConstantTask(J, e, hard=True)
    Jp = np.linalg.pinv(J)
    pinv_step = method_step("pinv", config, [soft], list(limits), IKOptions())
    assert pinv_step == pytest.approx(Jp @ e, abs=TOL)
    # pinv ↔ the least-norm QP (Λ = I, hard task) ...
    assert qp(config, [hard_task], 1.0) == pytest.approx(pinv_step, abs=TOL)
    # ... and the limit λ → 0 of the soft QP, whose solution is the DLS step (checked below):
    # ‖DLS(λ) − J⁺e‖ ≤ λ²‖e‖/σ_min³, so λ = 1e-6 is J⁺e to 1e-8. (A backend cannot be asked for
    # λ → 0 itself: P = JᵀJ + λI is singular in the limit for a fat J.)
    assert method_step("dls", config, [soft], list(limits),
                       IKOptions(dls_lambda=1e-6)) == pytest.approx(pinv_step, abs=TOL)
    # weighted_pinv ↔ QP with cost ½ΔqᵀMΔq (a constant soft task with J = M^½, e = 0) and the hard task.
    M = rng.uniform(0.2, 5.0, n)
    opts = IKOptions(metric=tuple(M))
    wp = method_step("weighted_pinv", config, [soft], list(limits), opts)
    Mi = 1.0 / M
    assert wp == pytest.approx(Mi * (J.T @ np.linalg.solve((J * Mi) @ J.T, e)), abs=TOL)
    metric = ConstantTask(np.diag(np.sqrt(M)), np.zeros(n), tracked=False)
    assert qp(config, [hard_task, metric], 0.0) == pytest.approx(wp, abs=TOL)
    # nullspace ↔ QP with cost ½‖Δq − q̇₀‖² (a constant soft task with J = I, e = q̇₀) and the hard task.
    qd0 = NullspaceMethod(nullspace_gain=0.7).secondary(robot, config.q)
    assert np.linalg.norm(qd0) > 1e-3   # the secondary objective is not trivially zero
    ns_step = method_step("nullspace", config, [soft], list(limits), IKOptions(nullspace_gain=0.7))
    assert ns_step == pytest.approx(Jp @ e + (np.eye(n) - Jp @ J) @ qd0, abs=TOL)
    secondary = ConstantTask(np.eye(n), qd0, tracked=False)
    assert qp(config, [hard_task, secondary], 0.0) == pytest.approx(ns_step, abs=TOL)
    # dls ↔ QP with Λ = λ²I, with every backend (each is exact to its tolerance, also for a tiny λ²)
    for lam, backends in ((1e-3, BACKENDS), (1e-1, BACKENDS), (1.0, BACKENDS)):
        dls = method_step("dls", config, [soft], list(limits), IKOptions(dls_lambda=lam))
        assert dls == pytest.approx(J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(J.shape[0]), e), abs=TOL)
        for backend in backends:
            assert qp(config, [soft], lam * lam, backend) == pytest.approx(dls, abs=TOL)
    return pinv_step


def random_task(seed, n, min_sigma=0.2, max_cond=50.0):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, n + 1))
    J = rng.normal(size=(m, n))
    s = np.linalg.svd(J, compute_uv=False)
    return rng, J, rng.normal(size=m), s[-1] >= min_sigma and s[0] / s[-1] <= max_cond


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), robot=st.sampled_from(["planar3", "go1"]))
def test_special_cases_on_random_jacobians(seed, robot):
    r = load_robot(robot)
    config = Configuration(r, r.random_q(np.random.default_rng(seed), margin=0.1))
    rng, J, e, ok = random_task(seed, r.nv)
    assume(ok)
    check_all(config, J, e, rng)


@pytest.mark.parametrize("name,frames", [
    ("go1", ["FL_foot"]),                  # one foot: 3 × 18, fat
    ("go1", ["FL_foot", "RR_foot"]),       # two feet stacked as one task: 6 × 18
    ("talos", ["left_sole_link"]),         # 3 × 38
    ("planar2", ["tip"]),                  # square 2 × 2: J⁺ = J⁻¹
    ("planar3", ["tip"]),                  # 2 × 3, redundant
])
def test_special_cases_on_real_robots(name, frames):
    r = load_robot(name)
    rng = np.random.default_rng(len(name))
    q = r.q_stand.copy()
    q[r.idx_q] -= 0.1            # off the standing pose (planar2's stance maximises w: ∇w = 0 there)
    config = Configuration(r, r.clip(q))
    axes = list(r.foot_axes)
    J = np.vstack([config.jacobian(f)[:3][axes] for f in frames])
    e = rng.normal(size=J.shape[0]) * 1e-3       # small target offsets: no joint limit is reached
    limits = [JointPositionLimit(r)]
    step = check_all(config, J, e, rng, limits)   # (it also shows the box did not clip: step = J⁺e)
    lb, ub = limits[0].bounds(config)
    moving = step != 0.0
    assert np.all(step[moving] > lb[moving]) and np.all(step[moving] < ub[moving])   # the inequality is inactive
    # And a real FramePositionTask gives the same J and e as the constant task built from it.
    t = FramePositionTask(frames[0], config.position(frames[0]) + np.r_[e[:len(axes)], np.zeros(3 - len(axes))])
    assert t.jacobian(config)[axes] == pytest.approx(J[: len(axes)])


@pytest.mark.parametrize("name", ["go1", "planar2"])
def test_jacobian_transpose_is_the_negative_gradient(name):
    """Jᵀe = −∇(½‖e‖²) (finite differences of the cost), and the method steps along it."""
    r = load_robot(name)
    config = Configuration(r, r.q_stand)
    tasks = [FramePositionTask(f, config.position(f) + np.array([0.03, -0.02, 0.0])) for f in r.feet]
    cost = cost_of(r, tasks)
    J = np.vstack([t.jacobian(config) for t in tasks])
    e = np.concatenate([t.error(config) for t in tasks])
    grad_fd = fd_jacobian_of(r, config.q, lambda q: np.array([cost(q)]))[0]
    assert J.T @ e == pytest.approx(-grad_fd, abs=1e-7)
    assert gradient(IKSolver(r, tasks).fill(config.q)) == pytest.approx(grad_fd, abs=1e-7)
    step = method_step("jacobian_transpose", config, tasks, [JointPositionLimit(r)], IKOptions())
    d = J.T @ e
    alpha = float(step @ d) / float(d @ d)
    assert alpha > 0 and step == pytest.approx(alpha * d, abs=1e-12)
    assert cost(r.clip(config.integrate(step))) < cost(config.q)
