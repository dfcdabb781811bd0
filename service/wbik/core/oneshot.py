"""The one-shot calls: one IK step, or one whole solve of an :class:`~wbik.core.problem.IKProblem`,
as a function — on a solver kept for the call's robot and task layout, so a loop pays no rebuild.

    dq = solve_ik(config, tasks)                 # one step at config.q (mink's solve_ik, as Δq)
    result = solve(robot, IKProblem(feet=...))   # a whole solve, as the service answers a request

``solve_ik(config, tasks, limits)`` keeps an :class:`~wbik.core.solver.IKSolver` per robot, list of
task objects and list of limit objects: called again with the same tasks (their targets, weights,
gains moved in place or assigned, as the rule of :mod:`wbik.core.tasks.task` allows) it steps the
same solver, buffers and compiled kernel. ``limits=None`` means the joint position limits, as for
an ``IKSolver``. ``solve(robot, problem)`` keeps a solver per robot and problem layout
(:meth:`~wbik.core.problem.IKProblem.layout`) with the tasks it built, and moves the problem's
targets and weights into them; it drops the backend's warm start first, so the same problem gives
the same answer whatever came before (bit for bit with daqp).

Each thread keeps its own solvers (a solver is not shared between threads), at most ``KEPT`` of
each call, the least recently used dropped first. What a cached solver answers is what a fresh one
answers; holding an ``IKSolver`` yourself saves only the look-up.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

from .backends import DEFAULT_BACKEND
from .configuration import Configuration
from .limits import ComSupportPolygonLimit, Limit
from .problem import IKProblem, IKResult
from .qp import QPError
from .robot import Robot
from .solver import IKSolver
from .tasks import Task

KEPT = 16  # solvers per thread and per call (steps; problems)

T = TypeVar("T")


class _Kept(threading.local):
    def __init__(self) -> None:
        self.steps: OrderedDict[tuple[object, ...], IKSolver] = OrderedDict()
        self.problems: OrderedDict[tuple[object, ...], _ProblemSolver] = OrderedDict()


_kept = _Kept()


def _get(kept: OrderedDict[tuple[object, ...], T], key: tuple[object, ...], make: Callable[[], T]) -> T:
    hit = kept.get(key)
    if hit is None:
        hit = kept[key] = make()
        if len(kept) > KEPT:
            kept.popitem(last=False)
    else:
        kept.move_to_end(key)
    return hit


def solve_ik(config: Configuration, tasks: Sequence[Task], limits: Sequence[Limit] | None = None, *,
             dt: float | None = None, damping: float = 1e-6, backend: str = DEFAULT_BACKEND) -> np.ndarray:
    """The step Δq (size nv) of one IK iteration at ``config.q``: the QP of ``tasks`` and ``limits``
    (default: the joint position limits), its exact minimiser. ``dt`` sets the velocity limits'
    period, as :meth:`IKSolver.step` does. Raises :class:`~wbik.core.qp.QPError` when the QP has no
    solution (infeasible hard tasks)."""
    robot = config.robot
    # the ids stay unique while the kept solver holds the objects they name
    key = (id(robot), *map(id, tasks), "default") if limits is None else (id(robot), *map(id, tasks), "limits",
                                                                            *map(id, limits))
    solver = _get(_kept.steps, key, lambda: IKSolver(robot, tasks, limits, damping=damping, backend=backend))
    if solver.damping != damping:
        solver.damping = damping
    if solver.backend != backend:
        solver.backend = backend
    step = solver.step(config.q, dt)
    if step.failed:
        raise QPError(step.message)
    return step.dq


class _ProblemSolver:
    """A solver with the tasks and limits of one problem layout, and the problem's values moved in."""

    def __init__(self, robot: Robot, problem: IKProblem):
        o = problem.options
        self.tasks, self.limits = problem.tasks(robot), problem.limits(robot)
        self.solver = IKSolver(robot, self.tasks, self.limits, damping=o.damping, backend=o.backend)

    def solve(self, problem: IKProblem) -> IKResult:
        o, s = problem.options, self.solver
        problem.move(self.tasks, self.limits)
        if o.com_in_support:  # the polygon of these feet: new rows, a new layout
            self.limits = [lim for lim in self.limits if not isinstance(lim, ComSupportPolygonLimit)]
            self.limits += [lim for lim in problem.limits(s.robot) if isinstance(lim, ComSupportPolygonLimit)]
            s.set_tasks(self.tasks, self.limits)
        if s.damping != o.damping:
            s.damping = o.damping
        s.reset()  # no warm start carried across problems: the same problem gives the same answer
        return s.solve(problem.seed, o)


def solve(robot: Robot, problem: IKProblem) -> IKResult:
    """Solve ``problem`` on ``robot`` (see the module docstring); never raises for an unreachable
    target (see :mod:`wbik.core.solver`)."""
    key = (id(robot), *problem.layout())
    return _get(_kept.problems, key, lambda: _ProblemSolver(robot, problem)).solve(problem)
