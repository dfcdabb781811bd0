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
descent direction of f, so a small enough step lowers f unless q is stationary).

Multistart (``options.restarts`` > 0): while the best run is not CONVERGED, and within
``options.time_budget_s`` of the start (0 = no time limit), restart from the best configuration
with the joints of each leg whose foot is off target redrawn uniformly within limits (all joints
when no single leg is to blame) and the base back at the seed's pose. The draws come from
``numpy.random.default_rng(options.random_seed)``: the same request gives the same answer, as
long as the time budget does not cut the restarts short (bit for bit with the daqp backend; with
proxqp to ~1e-12, as proxsuite's last bits vary between solver objects).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin

from .configuration import Configuration
from .diagnostics import leg_diagnostics
from .limits import ComSupportPolygonLimit, JointPositionLimit, JointVelocityLimit, Limit
from .problem import IKProblem, IKResult, SolveStatus
from .robot import Robot
from .solve_ik import QPError, StepQP, solve_ik, thread_data
from .tasks import BasePoseTask, FramePositionTask, PostureTask, Task

STALL_RATIO = 1e-3     # a step must lower the best cost by this fraction to count as progress
STALL_PATIENCE = 8     # steps without progress, in a row, before UNREACHABLE
MAX_HALVINGS = 6       # backtracking of a step that raised the cost

_STEP_ERRORS = (QPError, np.linalg.LinAlgError, ValueError, RuntimeError, ArithmeticError)


def build_tasks(robot: Robot, problem: IKProblem) -> list[Task]:
    tasks: list[Task] = [FramePositionTask(t.frame, t.position, t.weight) for t in problem.feet]
    if problem.base is not None:
        b = problem.base
        tasks.append(BasePoseTask.from_xyzquat(robot.base_frame, b.position, b.quat_xyzw, b.weight))
    if problem.options.posture_weight > 0:
        tasks.append(PostureTask(robot, robot.q_stand, problem.options.posture_weight))
    return tasks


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


class _Evaluator:
    """Residuals and weighted cost at a configuration, and the step there.

    With method ``qp`` both come from one :class:`StepQP` fill (the residuals are norms of rows of
    the stacked e it needs anyway); other methods use the tasks' own ``error``/``jacobian`` and
    ``METHODS[method].step``.
    """

    def __init__(self, robot: Robot, tasks: list[Task], limits: list[Limit], options):
        self.robot = robot
        self.tasks = tasks
        self.limits = limits
        self.options = options
        self.tracked = [t for t in tasks if t.tracked]
        self.names = [t.name for t in self.tracked]
        self.data = thread_data(robot, "solve")
        self.last_q = None
        self.fast = options.method == "qp"
        self._cost = None
        self.has_regularisation = any(isinstance(t, PostureTask) for t in tasks)
        if self.fast:
            self.stepper = StepQP(robot, tasks, limits, options.damping, options.backend)
            s = self.stepper
            frames = [t for t in s._frames if t.tracked]
            self._frame_order = [self.tracked.index(t) for t in frames]
            self._frame_idx = np.array([s._frames.index(t) for t in frames], dtype=int)
            self._others = [(self.tracked.index(t), t) for t in self.tracked if t not in frames]
            rows = []
            for t in frames:
                i = s._frames.index(t)
                rows.extend(range(6 * i, 6 * i + 6))
            for t, start, stop in s._gen_rows:
                if t.tracked:
                    rows.extend(range(start, stop))
            self._cost_rows = np.array(rows, dtype=int)
            self._hard_tracked = [(self.tracked.index(t), t) for t in s._hard if t.tracked]
            k = len(frames)
            # the common layout: the tracked tasks are exactly the frame tasks, in order
            self._simple = (k > 0 and k == len(self.tracked) and k == len(s._frames) and list(self._frame_order) == list(range(k))
                            and not self._others and not self._hard_tracked)
            self._we = s.WJe[: 6 * k, s.nv]

    def polish(self, on: bool) -> None:
        """Turn the regularisation (posture) off (on=True) or back on.

        Near the end a regulariser only biases the tracked tasks (a stretched leg gives way to the
        posture's pull by ~1e-4 m); without it the last steps are plain damped Gauss-Newton.
        """
        if getattr(self, "_polished", False) == on:
            return
        self._polished = on
        if self.fast:
            s = self.stepper
            for t, col in s._post:
                start = s._post_rows[id(t)]
                s.w[start:start + len(col)] = 0.0 if on else np.broadcast_to(t.weight, (len(col),))
        else:
            self._polish = on

    def active_tasks(self) -> list[Task]:
        if not self.fast and getattr(self, "_polish", False):
            return [t for t in self.tasks if not isinstance(t, PostureTask)]
        return self.tasks

    def rebind(self, tasks: list[Task], limits: list[Limit]) -> None:
        """Reuse this evaluator (same :meth:`StepQP.signature`) for new task objects."""
        self.tasks, self.limits = tasks, limits
        self.tracked = [t for t in tasks if t.tracked]
        self._cost = None
        if self.fast:
            self.stepper.rebind(tasks, limits)
            self._others = [(k, self.tracked[k]) for k, _ in self._others]
            self._hard_tracked = [(k, self.tracked[k]) for k, _ in self._hard_tracked]

    def cost_fn(self):
        """cost(q) for methods with a line search: ½ Σ ‖W e‖² over every task (registry semantics)."""
        if self._cost is None:
            from .methods import make_cost

            self._cost = make_cost(self.robot, self.tasks)
        return self._cost

    def evaluate(self, q: np.ndarray) -> tuple[Configuration, np.ndarray, float]:
        """(config, residual per tracked task, weighted tracked cost) at q."""
        config = Configuration(self.robot, q, self.data)
        self.last_q = q  # self.data holds the kinematics at this q until the next evaluate
        if self.fast:
            s = self.stepper
            s._fill(config)
            if self._simple:
                EF = s._EF
                we = self._we
                return config, np.sqrt(np.add.reduce(EF * EF, axis=1)), 0.5 * float(we @ we)
            res = np.empty(len(self.tracked))
            if len(self._frame_idx):
                EF = s._EF[self._frame_idx]
                res[self._frame_order] = np.sqrt((EF * EF).sum(axis=1))
            hard = {id(t) for _, t in self._hard_tracked}
            we = s.WJe[self._cost_rows, s.nv]
            cost = 0.5 * float(we @ we)   # the soft rows, as stacked (frames, generic tracked tasks)
            for k, t in self._others:
                e = np.asarray(t.error(config))
                res[k] = float(np.linalg.norm(e))
                if id(t) in hard:         # hard tasks are constraints, not rows: add their ½‖W e‖²
                    w = e * np.broadcast_to(t.weight, e.shape)
                    cost += 0.5 * float(w @ w)
            return config, res, cost
        res = np.empty(len(self.tracked))
        cost = 0.0
        for k, t in enumerate(self.tracked):
            e = np.asarray(t.error(config))
            res[k] = float(np.linalg.norm(e))
            we = e * np.broadcast_to(t.weight, e.shape)
            cost += 0.5 * float(we @ we)
        return config, res, cost

    def step(self, config: Configuration) -> np.ndarray:
        """Δq at ``config`` (for the fast path, ``evaluate`` at the same q must come first)."""
        if self.fast:
            try:
                return self.stepper.solve_filled(config)
            except QPError:
                # the generic path on the same QP, once, before giving up
                return solve_ik(config, self.tasks, self.limits, self.options.damping, self.options.backend)
        from .methods import METHODS

        self.last_q = None  # a method may compute kinematics elsewhere in self.data
        return METHODS[self.options.method].step(config, self.active_tasks(), self.limits, self.options, self.cost_fn())


class _Run:
    __slots__ = ("q", "res", "cost", "status", "iterations", "message")

    def __init__(self, q, res, cost, status, iterations, message=""):
        self.q, self.res, self.cost, self.status, self.iterations, self.message = q, res, cost, status, iterations, message

    def better_than(self, other: "_Run | None") -> bool:
        if other is None:
            return True
        mine, theirs = self.status is SolveStatus.CONVERGED, other.status is SolveStatus.CONVERGED
        if mine != theirs:
            return mine
        return self.cost < other.cost


def _local(ev: _Evaluator, q: np.ndarray, max_iterations: int, tol: float, deadline: float) -> _Run:
    """One local solve from q: steps with backtracking until converged, stalled or out of budget."""
    robot = ev.robot
    ev.polish(False)
    try:
        return _iterate(ev, q, max_iterations, tol, deadline)
    finally:
        ev.polish(False)


def _iterate(ev: _Evaluator, q: np.ndarray, max_iterations: int, tol: float, deadline: float) -> _Run:
    robot = ev.robot
    config, res, cost = ev.evaluate(q)
    best = (q, res, cost)
    stalled = 0
    polishing = not ev.has_regularisation
    for it in range(max_iterations + 1):
        if res.max(initial=0.0) <= tol:
            return _Run(q, res, cost, SolveStatus.CONVERGED, it)
        if it == max_iterations or time.perf_counter() > deadline:
            break
        try:
            dq = ev.step(config)
            if not np.all(np.isfinite(dq)):
                raise ArithmeticError("the step is not finite")
        except _STEP_ERRORS as exc:
            q, res, cost = best
            return _Run(q, res, cost, SolveStatus.UNREACHABLE, it, f"step failed ({type(exc).__name__}: {exc})")
        alpha, f0 = 1.0, cost
        for _ in range(MAX_HALVINGS + 1):
            q_new = robot.clip(config.integrate(alpha * dq))
            config_new, res_new, cost_new = ev.evaluate(q_new)
            if cost_new < f0 or res_new.max(initial=0.0) <= tol:
                break
            alpha *= 0.5
        else:
            # no step along dq lowers the cost: q is stationary for this method (a local minimum,
            # or a target held off by the limits)
            if not polishing:
                polishing, stalled = True, 0
                ev.polish(True)
                q, res, cost = best
                config, res, cost = ev.evaluate(q)
                continue
            q, res, cost = best
            return _Run(q, res, cost, SolveStatus.UNREACHABLE, it + 1, "no descent along the step")
        q, config, res, cost = q_new, config_new, res_new, cost_new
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
                ev.polish(True)
                config, res, cost = ev.evaluate(q)
                continue
            return _Run(q, res, cost, SolveStatus.UNREACHABLE, it + 1, "progress stalled")
    q, res, cost = best
    status = SolveStatus.CONVERGED if res.max(initial=0.0) <= tol else SolveStatus.MAX_ITERATIONS
    return _Run(q, res, cost, status, max_iterations)


RESTART_DRAWS = 32     # random leg configurations drawn per restart; each leg keeps its best draw


def _restart_seed(robot: Robot, ev: _Evaluator, best: _Run, seed_q: np.ndarray, tol: float, rng: np.random.Generator) -> np.ndarray:
    """A new start: the best q, base back at the seed's pose, off-target legs redrawn.

    Every leg whose foot is off target gets RESTART_DRAWS uniform draws of its joints within limits;
    since a leg's foot position depends only on the base and that leg's joints, each leg keeps the
    draw that puts its foot nearest its target (forward kinematics only). When no foot is off
    target but something else is (the base, a CoM), all joints are drawn once, uniformly.
    """
    q = best.q.copy()
    if robot.floating:
        q[:7] = seed_q[:7]
    off = [t for t, r in zip(ev.tracked, best.res) if r > tol]
    feet = [t for t in off if t.name in robot.legs and len(robot.legs[t.name]) and isinstance(t, FramePositionTask)]
    span = robot.q_max - robot.q_min
    if not feet:
        q[robot.idx_q] = robot.q_min + rng.random(robot.n_joints) * span
        return q
    idx = np.unique(np.concatenate([robot.legs[t.name] for t in feet]))
    draws = robot.q_min[idx] + rng.random((RESTART_DRAWS, len(idx))) * span[idx]
    model, data = robot.model, thread_data(robot, "restart")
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
    return q


_CACHE = threading.local()
_CACHE_SIZE = 8


def evaluator(robot: Robot, tasks: list[Task], limits: list[Limit], options) -> _Evaluator:
    """An evaluator for these tasks, reused per thread when a recent solve had the same layout
    (the buffers, index maps and the proxsuite object are then set up once, not per request)."""
    if options.method != "qp":
        return _Evaluator(robot, tasks, limits, options)
    cache = getattr(_CACHE, "lru", None)
    if cache is None:
        cache = _CACHE.lru = {}
    key = (id(robot), options.backend, float(options.damping), StepQP.signature(tasks, limits))
    hit = cache.pop(key, None)
    if hit is not None and hit[0] is robot:
        ev = hit[1]
        ev.options = options
        ev.rebind(tasks, limits)
    else:
        ev = _Evaluator(robot, tasks, limits, options)
    cache[key] = (robot, ev)
    while len(cache) > _CACHE_SIZE:
        cache.pop(next(iter(cache)))
    return ev


def _problem_key(robot: Robot, problem: IKProblem):
    """What fixes the tasks and limits of a problem apart from its targets (None: not cacheable)."""
    o = problem.options
    if o.method != "qp" or o.com_in_support:  # the support polygon moves with the feet targets
        return None
    base = None if problem.base is None else float(problem.base.weight)
    return (id(robot), o.backend, float(o.damping), float(o.posture_weight), float(o.dt),
            tuple((t.frame, float(t.weight)) for t in problem.feet), base)


def _retarget(tasks: list[Task], problem: IKProblem) -> None:
    """Move the targets of tasks built by :func:`build_tasks` for a problem of the same key."""
    for task, t in zip(tasks, problem.feet):
        task.target = np.array(t.position, dtype=float).reshape(3)  # a copy
    if problem.base is not None:
        b = problem.base
        q = np.asarray(b.quat_xyzw, dtype=float)
        R = pin.Quaternion(q[3], q[0], q[1], q[2]).normalized().matrix()
        tasks[len(problem.feet)].target = pin.SE3(R, np.asarray(b.position, dtype=float).copy())


def prepared(robot: Robot, problem: IKProblem) -> tuple[list[Task], list[Limit], _Evaluator]:
    """Tasks, limits and evaluator for ``problem``. A request shaped like a recent one on this
    thread (same frames, weights and options) reuses that one's objects with the new targets:
    no task construction, no buffer set-up."""
    key = _problem_key(robot, problem)
    cache = getattr(_CACHE, "problems", None)
    if cache is None:
        cache = _CACHE.problems = {}
    hit = cache.pop(key, None) if key is not None else None
    if hit is not None and hit[0] is robot:
        _, tasks, limits, ev = hit
        _retarget(tasks, problem)
        ev.options = problem.options
        ev.stepper.retarget()
    else:
        tasks = build_tasks(robot, problem)
        limits = build_limits(robot, problem)
        ev = evaluator(robot, tasks, limits, problem.options)
    if key is not None:
        cache[key] = (robot, tasks, limits, ev)
        while len(cache) > _CACHE_SIZE:
            cache.pop(next(iter(cache)))
    return tasks, limits, ev


def solve(robot: Robot, problem: IKProblem) -> IKResult:
    """Solve ``problem`` on ``robot``; never raises for an unreachable target (see the module doc)."""
    t0 = time.perf_counter()
    c0 = time.thread_time()  # read inside the wall-clock span, so cpu_time_s ≤ solve_time_s
    opts = problem.options
    seed_q = robot.clip(problem.seed if problem.seed is not None else robot.q_stand)
    tasks, limits, ev = prepared(robot, problem)
    budget = opts.time_budget_s if opts.time_budget_s > 0 else np.inf
    deadline = t0 + budget
    best = _local(ev, seed_q, opts.max_iterations, opts.tolerance, np.inf)
    iterations, restarts = best.iterations, 0
    if opts.restarts > 0 and best.status is not SolveStatus.CONVERGED:
        rng = np.random.default_rng(opts.random_seed)
        while restarts < opts.restarts and time.perf_counter() < deadline:
            restarts += 1
            run = _local(ev, _restart_seed(robot, ev, best, seed_q, opts.tolerance, rng), opts.max_iterations, opts.tolerance, deadline)
            iterations += run.iterations
            if run.better_than(best):
                best = run
            if best.status is SolveStatus.CONVERGED:
                break
    residuals = {n: float(r) for n, r in zip(ev.names, best.res)}
    message = best.message
    if best.status is not SolveStatus.CONVERGED and residuals:
        worst = max(residuals, key=residuals.get)
        if best.status is SolveStatus.UNREACHABLE:
            message = f"{message or 'progress stalled'}: best effort, largest residual {residuals[worst]:.3g} on {worst}"
        else:
            message = f"max_iterations={opts.max_iterations} reached, largest residual {residuals[worst]:.3g} on {worst}"
        if restarts:
            message += f" (after {restarts} restart{'s' if restarts > 1 else ''})"
    elif restarts:
        message = f"converged after {restarts} restart{'s' if restarts > 1 else ''}"
    # part of the answer, so inside the timed span; from the kinematics at best.q when the last
    # evaluation was there (the usual case), instead of computing them again
    diagnostics = leg_diagnostics(robot, best.q, ev.data if ev.fast and ev.last_q is best.q else None)
    cpu = time.thread_time() - c0
    return IKResult(q=best.q, status=best.status, iterations=iterations, residuals=residuals, solve_time_s=time.perf_counter() - t0, message=message, restarts=restarts, cost=best.cost, diagnostics=diagnostics,
                    cpu_time_s=cpu)
