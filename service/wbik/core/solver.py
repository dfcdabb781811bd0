"""The IK solver object: one robot's tasks, limits, QP buffers and backend, stepped or solved.

    solver = IKSolver(robot, damping=1e-6)
    foot = solver.add_task(FramePositionTask("FL_foot", target))
    solver.add_task(PostureTask(robot, robot.q_stand, 1e-4))
    step = solver.step(q)                 # one QP step: step.dq, step.q (= q ⊕ dq), step.solver_called
    foot.target = new_target              # targets change in place, no rebuild
    result = solver.solve(q)              # steps until converged, stalled or out of iterations

It owns everything a step needs — a pinocchio Data, the :class:`~wbik.core.builder.QPBuilder`
buffers (laid out again only when tasks or limits are added or removed), the QP backend and its
warm start — so a service worker, a control loop or a benchmark holds one per robot and per
thread, and nothing is cached anywhere else. Joint position limits are on unless ``limits`` is
given. ``method`` selects the step: ``qp`` (the QP, shortcut when no constraint binds) or one of
the textbook methods of :mod:`wbik.core.methods` over the same rows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .backends import DEFAULT_BACKEND, make_backend
from .builder import QPBuilder
from .configuration import Configuration
from .limits import JointPositionLimit, JointVelocityLimit, Limit
from .problem import IKOptions
from .qp import QP, QPError
from .robot import Robot
from .tasks import Task

if TYPE_CHECKING:
    from .problem import IKProblem, IKResult
    from .solve import LoadedProblem


@dataclass
class StepResult:
    dq: np.ndarray              # the tangent step (nv); zeros when the step failed
    q: np.ndarray               # q ⊕ dq (nq); the input q when the step failed
    solver_called: bool = False  # a constraint was active: the backend solved the QP
    failed: bool = False        # the QP had no solution (infeasible hard tasks, numerical failure)
    message: str = ""           # why it failed


class IKSolver:
    def __init__(self, robot: Robot, tasks: Sequence[Task] = (), limits: Sequence[Limit] | None = None, *,
                 damping: float = 1e-6, backend: str = DEFAULT_BACKEND, method: str = "qp", shortcut: bool = True):
        self.robot = robot
        self.config = Configuration(robot, robot.q_stand)
        self._tasks = list(tasks)
        self._limits: list[Limit] = list(limits) if limits is not None else [JointPositionLimit(robot)]
        self._builder: QPBuilder | None = None
        self._damping = float(damping)
        self.backend = backend
        self.method = method
        self.shortcut = bool(shortcut)
        self.steps = 0           # steps taken
        self.solver_calls = 0    # steps that needed the backend (the rest took the exact shortcut)
        self._filled_at: np.ndarray | None = None
        self.options = IKOptions(method=method, backend=backend, damping=damping)  # read by the textbook methods
        self.method_data: dict[str, Any] = {}  # per-solver state of a textbook method (placo's robot wrapper)
        self.loaded_problem: LoadedProblem | None = None  # the last IKProblem loaded (solve.load_problem)

    # -- set-up ---------------------------------------------------------------------------------
    @property
    def backend(self) -> str:
        return self._backend.name

    @backend.setter
    def backend(self, name: str) -> None:
        self._backend = make_backend(name)  # ValueError for an unknown name

    @property
    def method(self) -> str:
        return self._method

    @method.setter
    def method(self, name: str) -> None:
        if name != "qp":
            from .methods import METHODS

            if name not in METHODS:
                raise ValueError(f"unknown method {name!r}; available: {['qp', *METHODS]}")
        self._method = name

    @property
    def damping(self) -> float:
        return self._damping

    @damping.setter
    def damping(self, value: float) -> None:
        if self._builder is not None:
            self._builder.damping = value  # validates; the damping rows' weights, no new layout
        self._damping = float(value)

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
        self.loaded_problem = None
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
        :class:`~wbik.core.qp.QPError` when the QP has no solution."""
        if q is not None:
            self.fill(q)
        elif self._filled_at is None:
            raise RuntimeError("direction() needs a configuration: nothing was filled yet")
        self.steps += 1
        b = self.builder
        if self._method != "qp":
            from .methods import METHODS

            return METHODS[self._method].step(self, b)  # reads self.options, may fill elsewhere
        if self.shortcut:
            x = b.unconstrained(self.config)
            if x is not None:
                return x
        b.fill_constraints(self.config)
        self.solver_calls += 1
        return self._backend.solve(b.qp())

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
            if not math.isfinite(np.add.reduce(dq)):  # a NaN or an infinity anywhere
                raise QPError("the step is not finite")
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
        """½ Σ ‖W e‖² over every task at ``q`` (a fill: the line-search objective of the methods)."""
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
        """Steps from ``seed`` until converged, stalled or out of iterations (see :mod:`wbik.core.solve`)."""
        from .solve import run

        return run(self, seed, options)

    def solve_problem(self, problem: IKProblem) -> IKResult:
        """Load an :class:`~wbik.core.problem.IKProblem` (reusing this solver's tasks when only the
        targets differ from the last one) and solve it."""
        from .solve import load_problem, run

        load_problem(self, problem)
        return run(self, problem.seed, problem.options)
