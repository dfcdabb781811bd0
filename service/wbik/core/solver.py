"""The IK solver: one robot's tasks, limits, QP buffers and backend; one step, or a whole solve.

    solver = IKSolver(robot, damping=1e-6)
    foot = solver.add_task(FramePositionTask("FL_foot", target))
    solver.add_task(PostureTask(robot, robot.q_stand, 1e-4))
    step = solver.step(q)                 # one QP step: step.dq, step.q (= q ⊕ dq), step.solver_called
    foot.target[2] += 0.01                # tasks change in place (the rule: wbik.core.tasks.task)
    result = solver.solve(q)              # steps until converged, stalled or out of iterations

The solver owns what a step needs and nothing else: a pinocchio Data (in ``config``), the
:class:`~wbik.core.builder.QPBuilder` buffers (laid out again only when a task or a limit is added
or removed), the QP backend and its warm start, and the step method. A service worker, a control
loop or a benchmark holds one per robot and per thread. Joint position limits are on unless
``limits`` is given. ``method`` selects the step: ``qp`` (the QP, shortcut when no constraint
binds) or one of the textbook methods of :mod:`wbik.core.methods` over the same rows.

What a user may change, and when it takes effect: a task's values (targets, weights, gains,
feedforward) in place at any time, read at the next step; the solver's ``damping``, ``backend``,
``method`` and ``shortcut`` by assignment, at the next step; the task and limit lists through
``add_task``, ``remove_task``, ``add_limit``, ``remove_limit`` and ``set_tasks`` (a new layout).
None of these loses anything else: gains and feedforward belong to the tasks.

The whole solve (:meth:`IKSolver.solve`) ends in exactly one of

* ``CONVERGED`` — every tracked task (feet, base, CoM; hard ones included) has a residual
  ‖e_i‖ ≤ ``tolerance`` (its plain error, whatever its gain and feedforward);
* ``MAX_ITERATIONS`` — ``max_iterations`` steps were taken and the cost was still going down;
* ``UNREACHABLE`` — progress stalled above tolerance: the weighted cost
  f(q) = ½ Σ_tracked ‖W_i e*_i(q)‖² improved on its best value by less than ``STALL_RATIO`` (relative)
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
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .backends import DEFAULT_BACKEND, make_backend
from .builder import QPBuilder, checked_damping
from .configuration import Configuration
from .diagnostics import leg_diagnostics
from .limits import JointPositionLimit, JointVelocityLimit, Limit
from .methods import Method, make_method
from .problem import IKOptions, IKResult, SolveStatus
from .qp import QP, QPError
from .robot import Robot
from .tasks import FramePositionTask, Task

STALL_RATIO = 1e-3     # a step must lower the best cost by this fraction to count as progress
STALL_PATIENCE = 8     # steps without progress, in a row, before UNREACHABLE
MAX_HALVINGS = 6       # backtracking of a step that raised the cost
RESTART_DRAWS = 32     # random leg configurations drawn per restart; each leg keeps its best draw

_STEP_ERRORS = (QPError, np.linalg.LinAlgError, ValueError, RuntimeError, ArithmeticError)


@dataclass
class StepResult:
    dq: np.ndarray              # the tangent step (nv); zeros when the step failed
    q: np.ndarray               # q ⊕ dq (nq); the input q when the step failed
    solver_called: bool = False  # a constraint was active: the backend solved the QP
    failed: bool = False        # the QP had no solution (infeasible hard tasks, numerical failure)
    message: str = ""           # why it failed


class IKSolver:
    def __init__(self, robot: Robot, tasks: Sequence[Task] = (), limits: Sequence[Limit] | None = None, *,
                 damping: float = 1e-6, backend: str = DEFAULT_BACKEND, method: str | Method = "qp",
                 shortcut: bool = True):
        self.robot = robot
        self.config = Configuration(robot, robot.q_stand)
        self._tasks = list(tasks)
        self._limits: list[Limit] = list(limits) if limits is not None else [JointPositionLimit(robot)]
        self._builder: QPBuilder | None = None
        self._damping = checked_damping(damping)
        self.backend = backend
        self._method: Method | None = None
        self.method = method
        self.shortcut = bool(shortcut)
        self.steps = 0           # steps taken
        self.solver_calls = 0    # steps that needed the backend (the rest took the exact shortcut)
        self._filled_at: np.ndarray | None = None

    # -- set-up ---------------------------------------------------------------------------------
    @property
    def backend(self) -> str:
        return self._backend.name

    @backend.setter
    def backend(self, name: str) -> None:
        self._backend = make_backend(name)  # ValueError for an unknown name

    @property
    def method(self) -> str:
        """The step's method by name (``qp`` or one of :data:`wbik.core.methods.METHOD_NAMES`). Assign a
        name (a new instance of that method, unless it is the one running) or a method object."""
        return "qp" if self._method is None else self._method.name

    @method.setter
    def method(self, value: str | Method) -> None:
        if isinstance(value, Method):
            self._method = value
        elif value == "qp":
            self._method = None
        elif self._method is None or self._method.name != value:
            self._method = make_method(value)  # ValueError for an unknown name

    @property
    def method_object(self) -> Method | None:
        """The running textbook method (its parameters are its attributes), or None for the QP."""
        return self._method

    @property
    def damping(self) -> float:
        return self._damping

    @damping.setter
    def damping(self, value: float) -> None:
        self._damping = checked_damping(value)
        if self._builder is not None:
            self._builder.damping = self._damping  # the damping rows' weights: no new layout

    @property
    def tasks(self) -> tuple[Task, ...]:
        return tuple(self._tasks)

    @property
    def limits(self) -> tuple[Limit, ...]:
        return tuple(self._limits)

    def add_task(self, task: Task) -> Task:
        self._tasks.append(task)
        self._builder = None
        return task

    def remove_task(self, task: Task) -> None:
        self._tasks = [t for t in self._tasks if t is not task]
        self._builder = None

    def add_limit(self, limit: Limit) -> Limit:
        self._limits.append(limit)
        self._builder = None
        return limit

    def remove_limit(self, limit: Limit) -> None:
        self._limits = [lim for lim in self._limits if lim is not limit]
        self._builder = None

    def set_tasks(self, tasks: Sequence[Task], limits: Sequence[Limit] | None = None) -> None:
        """Replace every task (and the limits, when given)."""
        self._tasks = list(tasks)
        if limits is not None:
            self._limits = list(limits)
        self._builder = None

    def reset(self) -> None:
        """Drop the backend's warm start (the same request then gives the same answer)."""
        self._backend.reset()

    @property
    def builder(self) -> QPBuilder:
        if self._builder is None:
            self._builder = QPBuilder(self.robot, self._tasks, self._limits, self._damping)
            self._filled_at = None
        return self._builder

    # -- one step -------------------------------------------------------------------------------
    def fill(self, q: np.ndarray) -> QPBuilder:
        """Kinematics and QP rows at ``q`` (the builder then holds them until the next fill)."""
        b = self.builder
        self.config.update(q)
        b.fill(self.config)
        self._filled_at = self.config.q
        return b

    def qp(self, q: np.ndarray) -> QP:
        """The QP of a step at ``q``, as arrays of its own."""
        b = self.fill(q)
        b.fill_constraints(self.config)
        return b.qp().copy()

    def direction(self, q: np.ndarray | None = None) -> np.ndarray:
        """The step Δq at ``q`` (default: where the last fill was) without integrating it; raises
        :class:`~wbik.core.qp.QPError` when the QP has no solution or the step is not finite."""
        if q is not None:
            self.fill(q)
        elif self._filled_at is None:
            raise RuntimeError("direction() needs a configuration: nothing was filled yet")
        self.steps += 1
        b = self.builder
        if self._method is not None:
            dq = self._method.step(self, b)  # may fill elsewhere (line searches)
        elif self.shortcut and (x := b.unconstrained(self.config)) is not None:
            dq = x
        else:
            b.fill_constraints(self.config)
            self.solver_calls += 1
            dq = self._backend.solve(b.qp())
        if not math.isfinite(np.add.reduce(dq)):  # a NaN or an infinity anywhere
            raise QPError("the step is not finite")
        return dq

    def step(self, q: np.ndarray, dt: float | None = None) -> StepResult:
        """One step from ``q``: Δq, and q ⊕ Δq with the joints clipped into their limits.

        ``dt`` (seconds), when given, is the period of the velocity limits (``JointVelocityLimit.dt``).
        A QP without solution is reported (``failed``, ``message``) and the step is zero: the
        caller keeps its configuration, and never gets a step that breaks a limit.
        """
        if dt is not None:
            for lim in self._limits:
                if isinstance(lim, JointVelocityLimit):
                    lim.dt = dt
        calls = self.solver_calls
        try:
            dq = self.direction(q)
        except QPError as exc:
            return StepResult(np.zeros(self.robot.nv), np.array(q, dtype=float),
                              self.solver_calls > calls, True, str(exc))
        r = self.robot
        q_next = pin.integrate(r.model, self.config.q, dq)  # a unit base quaternion
        j = q_next[r.q_sel]
        # the step keeps them inside up to rounding; this makes it exact
        np.minimum(np.maximum(j, r.q_min, out=j), r.q_max, out=j)
        if type(r.q_sel) is not slice:
            q_next[r.q_sel] = j
        return StepResult(dq, q_next, self.solver_calls > calls)

    # -- what a fill says -----------------------------------------------------------------------
    def residuals(self) -> np.ndarray:
        return self.builder.residuals()

    def cost(self) -> float:
        return self.builder.cost()

    def cost_at(self, q: np.ndarray) -> float:
        """½ Σ ‖W e*‖² over every task at ``q`` (a fill: the line-search objective of the methods)."""
        b = self.fill(q)
        we = b.weighted[: b.rows_tasks, b.nv]
        total = 0.5 * float(we @ we)
        _, e = b.weighted_rows()
        hard = e[b.rows_tasks:]
        return total + 0.5 * float(hard @ hard)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The box lb ≤ Δq ≤ ub of the limits at the last fill (copies)."""
        b = self.builder
        b.fill_constraints(self.config)
        return b.lb.copy(), b.ub.copy()

    # -- a whole solve --------------------------------------------------------------------------
    def solve(self, seed: np.ndarray | None = None, options: IKOptions | None = None) -> IKResult:
        """Steps from ``seed`` (default: the standing pose) until converged, stalled or out of
        iterations (see the module docstring), with this solver's tasks, limits, backend and damping.

        From ``options`` it takes the loop's fields (``max_iterations``, ``tolerance``, the restarts')
        and the method with its parameters (``method``, ``dls_lambda``, ``metric``, ``nullspace_gain``,
        ``damping`` for gauss_newton and newton): the method stays set afterwards. Its problem fields
        (``backend``, ``damping`` of the QP, ``posture_weight``, ``dt``, ``com_in_support``) are for
        :func:`wbik.core.solve`, which builds a solver from them. Without ``options``: the defaults,
        and the solver's own method as it is.
        """
        t0 = time.perf_counter()
        c0 = time.thread_time()  # read inside the wall-clock span, so cpu_time_s ≤ solve_time_s
        if options is None:
            opts = IKOptions(method=self.method)
        else:
            opts = options
            self.method = opts.method
            if self._method is not None:
                self._method.configure(opts)
        robot = self.robot
        seed_q = robot.clip(seed if seed is not None else robot.q_stand)
        budget = opts.time_budget_s if opts.time_budget_s > 0 else np.inf
        deadline = t0 + budget
        best = _local(self, seed_q, opts.max_iterations, opts.tolerance, np.inf)
        iterations, restarts = best.iterations, 0
        if opts.restarts > 0 and best.status is not SolveStatus.CONVERGED:
            rng = np.random.default_rng(opts.random_seed)
            while restarts < opts.restarts and time.perf_counter() < deadline:
                restarts += 1
                attempt = _local(self, _restart_seed(self, best, seed_q, opts.tolerance, rng),
                                 opts.max_iterations, opts.tolerance, deadline)
                iterations += attempt.iterations
                if attempt.better_than(best):
                    best = attempt
                if best.status is SolveStatus.CONVERGED:
                    break
        names = [t.name for t in self._tasks if t.tracked]
        residuals = {n: float(r) for n, r in zip(names, best.res)}
        message = _message(best, residuals, opts.max_iterations, restarts)
        # part of the answer, so inside the timed span; from the kinematics at best.q when the last
        # evaluation was there (the usual case), instead of computing them again
        at_best = self._method is None and self.config.q is best.q
        diagnostics = leg_diagnostics(robot, best.q, self.config.data if at_best else None)
        cpu = time.thread_time() - c0
        return IKResult(q=best.q, status=best.status, iterations=iterations, residuals=residuals,
                        solve_time_s=time.perf_counter() - t0, message=message,
                        restarts=restarts, cost=best.cost, diagnostics=diagnostics, cpu_time_s=cpu)


# -- the whole solve, step by step -------------------------------------------------------------------
class _Outcome:
    """Where one local solve ended: its best configuration, residuals, cost, status and count."""

    __slots__ = ("q", "res", "cost", "status", "iterations", "message")

    def __init__(self, q: np.ndarray, res: np.ndarray, cost: float, status: SolveStatus, iterations: int,
                 message: str = "") -> None:
        self.q, self.res, self.cost = q, res, cost
        self.status, self.iterations, self.message = status, iterations, message

    def better_than(self, other: _Outcome | None) -> bool:
        if other is None:
            return True
        mine, theirs = self.status is SolveStatus.CONVERGED, other.status is SolveStatus.CONVERGED
        if mine != theirs:
            return mine
        return self.cost < other.cost


def _message(best: _Outcome, residuals: dict[str, float], max_iterations: int, restarts: int) -> str:
    message = best.message
    if best.status is not SolveStatus.CONVERGED and residuals:
        worst = max(residuals, key=residuals.__getitem__)
        largest = f"largest residual {residuals[worst]:.3g} on {worst}"
        if best.status is SolveStatus.UNREACHABLE:
            message = f"{message or 'progress stalled'}: best effort, {largest}"
        else:
            message = f"max_iterations={max_iterations} reached, {largest}"
        if restarts:
            message += f" (after {restarts} restart{'s' if restarts > 1 else ''})"
    elif restarts:
        message = f"converged after {restarts} restart{'s' if restarts > 1 else ''}"
    return message


def _evaluate(solver: IKSolver, q: np.ndarray) -> tuple[np.ndarray, float]:
    b = solver.fill(q)
    return b.residuals(), b.cost()


def _local(solver: IKSolver, q: np.ndarray, max_iterations: int, tol: float, deadline: float) -> _Outcome:
    """One local solve from q: steps with backtracking until converged, stalled or out of budget."""
    regularisers = [t for t in solver.tasks if not t.tracked and not t.hard]
    b = solver.builder
    try:
        return _iterate(solver, regularisers, q, max_iterations, tol, deadline)
    finally:
        for t in regularisers:
            b.set_enabled(t, True)


def _iterate(solver: IKSolver, regularisers: list[Task], q: np.ndarray,
             max_iterations: int, tol: float, deadline: float) -> _Outcome:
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
            return _Outcome(q, res, cost, SolveStatus.CONVERGED, it)
        if it == max_iterations or time.perf_counter() > deadline:
            break
        try:
            dq = solver.direction()  # at the last fill, which is at q
        except _STEP_ERRORS as exc:
            q, res, cost = best
            return _Outcome(q, res, cost, SolveStatus.UNREACHABLE, it, f"step failed ({type(exc).__name__}: {exc})")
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
            return _Outcome(q, res, cost, SolveStatus.UNREACHABLE, it + 1, "no descent along the step")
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
                return _Outcome(q, res, cost, SolveStatus.CONVERGED, it + 1)
            if not polishing:
                polishing, stalled = True, 0
                polish()
                res, cost = _evaluate(solver, q)
                continue
            return _Outcome(q, res, cost, SolveStatus.UNREACHABLE, it + 1, "progress stalled")
    q, res, cost = best
    status = SolveStatus.CONVERGED if res.max(initial=0.0) <= tol else SolveStatus.MAX_ITERATIONS
    return _Outcome(q, res, cost, status, max_iterations)


def _restart_seed(solver: IKSolver, best: _Outcome, seed_q: np.ndarray, tol: float,
                  rng: np.random.Generator) -> np.ndarray:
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
