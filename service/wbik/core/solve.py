"""A whole solve: iterate IK steps from the seed until converged, stalled or out of iterations.

The convergence contract. A solve ends in exactly one of

* ``CONVERGED`` — every tracked task (feet, base, CoM; hard ones included) has a residual
  ‖e_i‖ ≤ ``tolerance``;
* ``MAX_ITERATIONS`` — ``max_iterations`` steps were taken and the cost was still going down;
* ``UNREACHABLE`` — progress stalled above tolerance: the weighted cost
  f(q) = ½ Σ_tracked ‖W_i e_i(q)‖² improved on its best value by less than ``STALL_RATIO`` (relative)
  for ``STALL_PATIENCE`` steps in a row, or no step along the method's direction lowered it, or
  the step itself failed (QP infeasible, a numerical error). The best configuration found is
  returned with its residuals.

It never raises for a target, reachable or not. The weighted cost (not the largest residual) is
what is watched: it is what every method decreases, so a step that trades a little of one foot
for a lot of another counts as progress, and a target out of reach shows as a plateau of f > 0.

Step control: a full step that raises f is halved up to ``MAX_HALVINGS`` times (the QP step is a
descent direction of f, so a small enough step lowers f unless q is stationary). Near the end the
regularisation (posture) is switched off for a final pass: a regulariser only biases the tracked
tasks (a stretched leg gives way to the posture's pull by ~1e-4 m).

Multistart (``options.restarts`` > 0): while the best run is not CONVERGED, and within
``options.time_budget_s`` of the start (0 = no time limit), restart from the best configuration
with the joints of each leg whose foot is off target redrawn uniformly within limits (all joints
when no single leg is to blame) and the base back at the seed's pose. The draws come from
``numpy.random.default_rng(options.random_seed)``: the same request gives the same answer, as
long as the time budget does not cut the restarts short (bit for bit with daqp; to ~1e-12 with
the iterative backends, whose last bits vary between solver objects).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .diagnostics import leg_diagnostics
from .limits import ComSupportPolygonLimit, JointPositionLimit, JointVelocityLimit, Limit
from .problem import IKOptions, IKProblem, IKResult, SolveStatus
from .qp import QPError
from .robot import Robot
from .solver import IKSolver
from .tasks import BasePoseTask, FramePositionTask, PostureTask, Task

STALL_RATIO = 1e-3     # a step must lower the best cost by this fraction to count as progress
STALL_PATIENCE = 8     # steps without progress, in a row, before UNREACHABLE
MAX_HALVINGS = 6       # backtracking of a step that raised the cost
RESTART_DRAWS = 32     # random leg configurations drawn per restart; each leg keeps its best draw

_STEP_ERRORS = (QPError, np.linalg.LinAlgError, ValueError, RuntimeError, ArithmeticError)


# -- problems → tasks ---------------------------------------------------------------------------
@dataclass
class LoadedProblem:
    """What :func:`load_problem` put into a solver: the layout it was built for, and the tasks whose
    targets a problem of the same layout moves in place."""

    key: tuple[object, ...]
    feet: list[FramePositionTask]
    base: BasePoseTask | None


def _target_tasks(robot: Robot, problem: IKProblem) -> tuple[list[FramePositionTask], BasePoseTask | None]:
    feet = [FramePositionTask(t.frame, t.position, t.weight) for t in problem.feet]
    b = problem.base
    base = None if b is None else BasePoseTask.from_xyzquat(robot.base_frame, b.position, b.quat_xyzw, b.weight)
    return feet, base


def _tasks(robot: Robot, problem: IKProblem, feet: list[FramePositionTask], base: BasePoseTask | None) -> list[Task]:
    tasks: list[Task] = [*feet]
    if base is not None:
        tasks.append(base)
    if problem.options.posture_weight > 0:
        tasks.append(PostureTask(robot, robot.q_stand, problem.options.posture_weight))
    return tasks


def build_tasks(robot: Robot, problem: IKProblem) -> list[Task]:
    """The feet targets, the base target (if any) and the posture pull (if weighted), in this order."""
    return _tasks(robot, problem, *_target_tasks(robot, problem))


def build_limits(robot: Robot, problem: IKProblem) -> list[Limit]:
    """Joint position limits always; joint velocity limits over ``options.dt`` when it is set; the
    CoM-in-support-polygon rows (the polygon of the feet targets) when ``options.com_in_support``."""
    opts = problem.options
    limits: list[Limit] = [JointPositionLimit(robot)]
    if opts.dt > 0:
        limits.append(JointVelocityLimit(robot, opts.dt))
    if opts.com_in_support:
        limits.append(ComSupportPolygonLimit(robot, [t.position for t in problem.feet], opts.support_margin))
    return limits


def _layout_key(problem: IKProblem) -> tuple[object, ...]:
    """What fixes a problem's tasks and limits apart from its targets."""
    o = problem.options
    base = None if problem.base is None else float(problem.base.weight)
    return (float(o.posture_weight), float(o.dt), bool(o.com_in_support), float(o.support_margin), float(o.damping),
            tuple((t.frame, float(t.weight)) for t in problem.feet), base)


def load_problem(solver: IKSolver, problem: IKProblem) -> None:
    """Put ``problem``'s tasks, limits and options into ``solver``. A problem shaped like the last one
    (same frames, weights and options) moves the targets of the solver's tasks in place."""
    robot, o = solver.robot, problem.options
    key = _layout_key(problem)
    loaded = solver.loaded_problem
    if loaded is not None and key == loaded.key and not o.com_in_support:
        for task, t in zip(loaded.feet, problem.feet):
            task.target = t.position
        if loaded.base is not None and problem.base is not None:
            b = problem.base
            q = np.asarray(b.quat_xyzw, dtype=float)
            rotation = pin.Quaternion(q[3], q[0], q[1], q[2]).normalized().matrix()
            loaded.base.target = pin.SE3(rotation, np.asarray(b.position, dtype=float))
    else:
        feet, base = _target_tasks(robot, problem)
        solver.set_tasks(_tasks(robot, problem, feet, base), build_limits(robot, problem))
        solver.damping = o.damping
        solver.loaded_problem = LoadedProblem(key, feet, base)
    if solver.backend != o.backend:
        solver.backend = o.backend
    solver.method = o.method
    solver.reset()  # no warm start carried across requests: the same request gives the same answer


# -- the loop -----------------------------------------------------------------------------------
class _Run:
    __slots__ = ("q", "res", "cost", "status", "iterations", "message")

    def __init__(self, q: np.ndarray, res: np.ndarray, cost: float, status: SolveStatus, iterations: int,
                 message: str = "") -> None:
        self.q, self.res, self.cost = q, res, cost
        self.status, self.iterations, self.message = status, iterations, message

    def better_than(self, other: _Run | None) -> bool:
        if other is None:
            return True
        mine, theirs = self.status is SolveStatus.CONVERGED, other.status is SolveStatus.CONVERGED
        if mine != theirs:
            return mine
        return self.cost < other.cost


def _evaluate(solver: IKSolver, q: np.ndarray) -> tuple[np.ndarray, float]:
    b = solver.fill(q)
    return b.residuals(), b.cost()


def _local(solver: IKSolver, q: np.ndarray, max_iterations: int, tol: float, deadline: float) -> _Run:
    """One local solve from q: steps with backtracking until converged, stalled or out of budget."""
    regularisers = [t for t in solver.tasks if not t.tracked and not t.hard]
    b = solver.builder
    try:
        return _iterate(solver, regularisers, q, max_iterations, tol, deadline)
    finally:
        for t in regularisers:
            b.set_enabled(t, True)


def _iterate(solver: IKSolver, regularisers: list[Task], q: np.ndarray,
             max_iterations: int, tol: float, deadline: float) -> _Run:
    robot, b = solver.robot, solver.builder
    res, cost = _evaluate(solver, q)
    best = (q, res, cost)
    stalled = 0
    polishing = not regularisers

    def polish() -> None:
        for t in regularisers:
            b.set_enabled(t, False)

    for it in range(max_iterations + 1):
        if res.max(initial=0.0) <= tol:
            return _Run(q, res, cost, SolveStatus.CONVERGED, it)
        if it == max_iterations or time.perf_counter() > deadline:
            break
        try:
            dq = solver.direction()  # at the last fill, which is at q
            if not math.isfinite(np.add.reduce(dq)):  # a NaN or an infinity anywhere (as IKSolver.step)
                raise ArithmeticError("the step is not finite")
        except _STEP_ERRORS as exc:
            q, res, cost = best
            return _Run(q, res, cost, SolveStatus.UNREACHABLE, it, f"step failed ({type(exc).__name__}: {exc})")
        alpha, f0 = 1.0, cost
        for _ in range(MAX_HALVINGS + 1):
            q_new = robot.clip(pin.integrate(robot.model, q, alpha * dq))
            res_new, cost_new = _evaluate(solver, q_new)
            if cost_new < f0 or res_new.max(initial=0.0) <= tol:
                break
            alpha *= 0.5
        else:
            # no step along dq lowers the cost: q is stationary for this method (a local minimum,
            # or a target held off by the limits)
            if not polishing:
                polishing, stalled = True, 0
                polish()
                q = best[0]
                res, cost = _evaluate(solver, q)
                continue
            q, res, cost = best
            return _Run(q, res, cost, SolveStatus.UNREACHABLE, it + 1, "no descent along the step")
        q, res, cost = q_new, res_new, cost_new
        if cost < best[2] * (1.0 - STALL_RATIO):
            stalled = 0
        else:
            stalled += 1
        if cost < best[2]:
            best = (q, res, cost)
        if stalled >= STALL_PATIENCE:
            q, res, cost = best
            if res.max(initial=0.0) <= tol:
                return _Run(q, res, cost, SolveStatus.CONVERGED, it + 1)
            if not polishing:
                polishing, stalled = True, 0
                polish()
                res, cost = _evaluate(solver, q)
                continue
            return _Run(q, res, cost, SolveStatus.UNREACHABLE, it + 1, "progress stalled")
    q, res, cost = best
    status = SolveStatus.CONVERGED if res.max(initial=0.0) <= tol else SolveStatus.MAX_ITERATIONS
    return _Run(q, res, cost, status, max_iterations)


def _restart_seed(solver: IKSolver, best: _Run, seed_q: np.ndarray, tol: float, rng: np.random.Generator) -> np.ndarray:
    """A new start: the best q, base back at the seed's pose, off-target legs redrawn.

    Every leg whose foot is off target gets RESTART_DRAWS uniform draws of its joints within limits;
    since a leg's foot position depends only on the base and that leg's joints, each leg keeps the
    draw that puts its foot nearest its target (forward kinematics only). When no foot is off
    target but something else is (the base, a CoM), all joints are drawn once, uniformly.
    """
    robot = solver.robot
    tracked = [t for t in solver.tasks if t.tracked]
    q = best.q.copy()
    if robot.floating:
        q[:7] = seed_q[:7]
    off = [t for t, r in zip(tracked, best.res) if r > tol]
    feet = [t for t in off if t.name in robot.legs and len(robot.legs[t.name]) and isinstance(t, FramePositionTask)]
    span = robot.q_max - robot.q_min
    if not feet:
        q[robot.idx_q] = robot.q_min + rng.random(robot.n_joints) * span
        return q
    idx = np.unique(np.concatenate([robot.legs[t.name] for t in feet]))
    draws = robot.q_min[idx] + rng.random((RESTART_DRAWS, len(idx))) * span[idx]
    model, data = robot.model, solver.config.data
    fids = [robot.frame_id(t.frame) for t in feet]
    err = np.empty((RESTART_DRAWS, len(feet)))
    trial = q.copy()
    for k in range(RESTART_DRAWS):
        trial[robot.idx_q[idx]] = draws[k]
        pin.framesForwardKinematics(model, data, trial)
        for i, (t, f) in enumerate(zip(feet, fids)):
            err[k, i] = np.linalg.norm(data.oMf[f].translation - t.target)
    pos = {j: n for n, j in enumerate(idx)}
    for i, t in enumerate(feet):
        k = int(np.argmin(err[:, i]))
        for j in robot.legs[t.name]:
            q[robot.idx_q[j]] = draws[k, pos[j]]
    solver.config.update(q)  # the data holds kinematics of a configuration again
    return q


def run(solver: IKSolver, seed: np.ndarray | None = None, options: IKOptions | None = None) -> IKResult:
    """Solve with ``solver``'s tasks and limits from ``seed`` (default: the standing pose)."""
    t0 = time.perf_counter()
    c0 = time.thread_time()  # read inside the wall-clock span, so cpu_time_s ≤ solve_time_s
    opts = options or IKOptions()
    robot = solver.robot
    solver.options = opts
    if solver.method != opts.method:
        solver.method = opts.method
    seed_q = robot.clip(seed if seed is not None else robot.q_stand)
    budget = opts.time_budget_s if opts.time_budget_s > 0 else np.inf
    deadline = t0 + budget
    best = _local(solver, seed_q, opts.max_iterations, opts.tolerance, np.inf)
    iterations, restarts = best.iterations, 0
    if opts.restarts > 0 and best.status is not SolveStatus.CONVERGED:
        rng = np.random.default_rng(opts.random_seed)
        while restarts < opts.restarts and time.perf_counter() < deadline:
            restarts += 1
            run_ = _local(solver, _restart_seed(solver, best, seed_q, opts.tolerance, rng),
                          opts.max_iterations, opts.tolerance, deadline)
            iterations += run_.iterations
            if run_.better_than(best):
                best = run_
            if best.status is SolveStatus.CONVERGED:
                break
    names = [t.name for t in solver.tasks if t.tracked]
    residuals = {n: float(r) for n, r in zip(names, best.res)}
    message = best.message
    if best.status is not SolveStatus.CONVERGED and residuals:
        worst = max(residuals, key=residuals.__getitem__)
        if best.status is SolveStatus.UNREACHABLE:
            message = (
                f"{message or 'progress stalled'}: best effort, largest residual {residuals[worst]:.3g} on {worst}"
            )
        else:
            message = (
                f"max_iterations={opts.max_iterations} reached, largest residual {residuals[worst]:.3g} on {worst}"
            )
        if restarts:
            message += f" (after {restarts} restart{'s' if restarts > 1 else ''})"
    elif restarts:
        message = f"converged after {restarts} restart{'s' if restarts > 1 else ''}"
    # part of the answer, so inside the timed span; from the kinematics at best.q when the last
    # evaluation was there (the usual case), instead of computing them again
    at_best = solver.method == "qp" and solver.config.q is best.q
    diagnostics = leg_diagnostics(robot, best.q, solver.config.data if at_best else None)
    cpu = time.thread_time() - c0
    return IKResult(q=best.q, status=best.status, iterations=iterations, residuals=residuals,
                    solve_time_s=time.perf_counter() - t0, message=message,
                    restarts=restarts, cost=best.cost, diagnostics=diagnostics, cpu_time_s=cpu)


def solve(robot: Robot, problem: IKProblem) -> IKResult:
    """Solve ``problem`` on ``robot`` with a fresh :class:`IKSolver`; never raises for an unreachable
    target (see the module doc). To solve many problems, hold a solver and call its ``solve_problem``."""
    return IKSolver(robot).solve_problem(problem)
