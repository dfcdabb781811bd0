"""The task interface, and how tasks put their rows into the QP.

A task linearised at a configuration is an error e (size m, "what should change") and a Jacobian J
(m × nv, "how the step Δq changes it"), with e = target − value, so that J Δq = e reaches the target
to first order. In the QP it contributes

    ½ ‖W (J Δq − e*)‖²            with   e* = gain · e + feedforward        (soft)
    J Δq = e*                                                                 (hard)

W = diag(weight) (a scalar or one weight per row). ``gain`` ∈ (0, 1] asks for that fraction of the
error per step (1: the whole error, a Gauss–Newton step; mink's and pink's task gain), and
``feedforward`` (size m, or None) adds a change the target itself makes over the step (a moving
target: x_d(t+dt) − x_d(t)). The solve loop uses gain 1 and no feedforward; the walking controller
uses both (seed 001, eq. 25: Δx* = [x_d(t+dt) − x_d(t)] + K·dt·[x_d(t) − x(q)]).

Rows are written by a :class:`RowFiller`: each task class names the filler of its kind
(``Task.row_filler``), and the QP builder groups tasks by filler, so tasks of one kind fill their
rows together (all frame tasks from one pinocchio pass) while any other task fills its own through
:meth:`Task.error` and :meth:`Task.jacobian`. Nobody outside a task reads its private fields.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Generic, TypeVar

import numpy as np

from ..configuration import Configuration
from ..robot import Robot

TaskT = TypeVar("TaskT", bound="Task")


class RowFiller(Generic[TaskT]):
    """Writes the rows of a list of tasks of one kind: ``fill(config, J, e)``.

    ``J`` (rows × nv) and ``e`` (rows) are views into the builder's buffers, in the order of the
    tasks, each task taking ``row_count`` rows (``task.dim`` unless a filler lays rows out
    otherwise). ``e`` receives the plain errors (target − value); the builder applies gains and
    feedforward. ``residuals(e)`` gives each task's ‖error‖ from the filled ``e``.

    The default fills one task at a time from its :meth:`Task.jacobian` and :meth:`Task.error`.
    """

    #: The compiled kernel applies the gains and feedforward of the segments this filler hands it
    #: (:meth:`native_segments`), so the builder does not call :meth:`shape` on its block.
    shaped_by_kernel = False

    def __init__(self, tasks: Sequence[TaskT], robot: Robot) -> None:
        self.tasks = list(tasks)
        self.robot = robot
        self.dims = [task.row_count(robot) for task in self.tasks]
        self.starts = np.cumsum([0] + self.dims[:-1]).astype(int)

    @property
    def rows(self) -> int:
        return int(sum(self.dims))

    def task_rows(self, k: int) -> slice:
        """The rows of the k-th task within this filler's block."""
        return slice(int(self.starts[k]), int(self.starts[k]) + self.dims[k])

    def fill(self, config: Configuration, J: np.ndarray, e: np.ndarray) -> None:
        for task, start, dim in zip(self.tasks, self.starts, self.dims):
            J[start:start + dim] = task.jacobian(config)
            e[start:start + dim] = task.error(config)

    def residuals(self, e: np.ndarray) -> np.ndarray:
        """‖error‖ of each task from the plain errors ``e`` of the last fill."""
        return np.array([float(np.linalg.norm(e[s:s + d])) for s, d in zip(self.starts, self.dims)])

    def row_weights(self) -> np.ndarray:
        """The weight of every row of the block (from each task's ``weight``)."""
        if not self.tasks:
            return np.zeros(0)
        return np.concatenate([np.broadcast_to(t.weight, (d,)) for t, d in zip(self.tasks, self.dims)])

    def native_segments(self, data: Any, J: np.ndarray, e: np.ndarray, frames: list[Any],
                        postures: list[Any]) -> Callable[[Configuration, np.ndarray, np.ndarray], None] | None:
        """Hand what the compiled kernel can fill to it (append to ``frames`` / ``postures``, see
        :mod:`wbik.core.kernel`) and return what Python still fills (None: nothing). By default the
        kernel takes nothing and Python fills every row."""
        return self.fill

    def shape(self, e: np.ndarray) -> None:
        """e ← gain·e + feedforward for the tasks that have a gain or a feedforward."""
        for task, start, dim in zip(self.tasks, self.starts, self.dims):
            ff = task.feedforward
            if task.gain != 1.0 or ff is not None:
                rows = e[start:start + dim]
                if task.gain != 1.0:
                    rows *= task.gain
                if ff is not None:
                    rows += ff


def checked_gain(value: float) -> float:
    """A task's gain as a float in (0, 1], or ValueError."""
    g = float(value)
    if not 0.0 < g <= 1.0:
        raise ValueError(f"task gain must be in (0, 1], got {value!r}")
    return g


class Task:
    """A kinematic objective linearised at a configuration (see the module docstring).

    Subclasses implement :meth:`error` (e = target − value, size :attr:`dim`) and :meth:`jacobian`
    (m × nv) such that the first-order change of the task value under a step Δq is ``J Δq``.
    ``tracked`` tasks count toward convergence; regularisation tasks (posture) do not.
    """

    name: str = "task"
    tracked: bool = True
    #: The filler that writes this kind of task's rows; tasks naming the same filler are filled together.
    row_filler: type[RowFiller[Any]] = RowFiller
    #: Weight changes anywhere bump this counter, so a builder knows to re-read its row weights.
    weights_version: int = 0

    def __init__(self, weight: float | np.ndarray = 1.0, hard: bool = False, gain: float = 1.0):
        self.weight = weight
        self.hard = bool(hard)
        self.gain = gain
        self.feedforward: np.ndarray | None = None

    # -- parameters -------------------------------------------------------------------------------
    @property
    def weight(self) -> np.ndarray:
        return self._weight

    @weight.setter
    def weight(self, value: float | np.ndarray) -> None:
        w = np.asarray(value, dtype=float)
        if np.any(~np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"task weight must be finite and non-negative, got {value!r}")
        self._weight = w
        Task.weights_version += 1

    @property
    def gain(self) -> float:
        return self._gain

    @gain.setter
    def gain(self, value: float) -> None:
        self._gain = checked_gain(value)

    # -- the linearisation --------------------------------------------------------------------------
    dim: int | None = None  # rows; None: found from the error at the standing pose when laid out

    def row_count(self, robot: Robot) -> int:
        """Rows this task takes (its ``dim``; subclasses whose size depends on the robot override it)."""
        if self.dim is not None:
            return int(self.dim)
        return int(np.atleast_1d(self.error(Configuration(robot, robot.q_stand))).shape[0])

    def error(self, config: Configuration) -> np.ndarray:
        raise NotImplementedError

    def jacobian(self, config: Configuration) -> np.ndarray:
        raise NotImplementedError

    def residual(self, config: Configuration) -> float:
        """Norm of the plain error at ``config`` (metres, radians or a mix for poses)."""
        return float(np.linalg.norm(self.error(config)))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, weight={self.weight}, hard={self.hard})"
