"""The task interface, what a user may change on a task, and how tasks put their rows into the QP.

A task linearised at a configuration is an error e (size m, "what should change") and a Jacobian J
(m × nv, "how the step Δq changes it"), with e = target − value, so that J Δq = e reaches the target
to first order. In the QP it contributes

    ½ ‖W (J Δq − e*)‖²            with   e* = gain · e + feedforward        (soft)
    J Δq = e*                                                                 (hard)

W = diag(weight), one weight per row. ``gain`` ∈ (0, 1] asks for that fraction of the error per
step (1: the whole error, a Gauss–Newton step; mink's and pink's task gain), and ``feedforward``
(m entries, or None) adds a change the target itself makes over the step (a moving target:
x_d(t+dt) − x_d(t)). Together they are the discrete closed-loop inverse kinematics law
Δx* = [x_d(t+dt) − x_d(t)] + K·dt·[x_d(t) − x(q)] (Siciliano et al., *Robotics: Modelling,
Planning and Control*, §3.7). Both are the task's own: every step and every solve applies them,
whatever the solver or its builder; with the defaults (gain 1, no feedforward) e* = e.

What a user may change, and when it takes effect (one rule for every task and every property):
a task's target, weight, gain and feedforward live in arrays the task holds for its whole life.
Assigning a property (``task.weight = 10``, ``task.target = p``, ``task.gain = 0.5``) checks the
value and copies it into those arrays; writing into the arrays a property returns
(``task.weight[:] = 10``, ``task.target[2] += 0.01``, ``task.feedforward[0] = 0.0``) changes them in
place, as written, without a check. Either way, every builder that holds the task reads them again
at its next fill: the next step sees the change, nothing is cached, no layout is rebuilt. A
task's structure — its kind, frame, ``dim``, ``hard`` and ``tracked`` — is fixed once a solver has
laid it out (to change it, add a new task).

Rows are written by a :class:`RowFiller`: each task class names the filler of its kind
(``Task.row_filler``), and the QP builder groups tasks by filler, so tasks of one kind fill their
rows together (all frame tasks from one pinocchio pass) while any other task fills its own through
:meth:`Task.error` and :meth:`Task.jacobian`. Fillers read a task through its public properties and
the arrays they return.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from ..configuration import Configuration
from ..robot import Robot

TaskT = TypeVar("TaskT", bound="Task")


class RowFiller(Generic[TaskT]):
    """Writes the rows of a list of tasks of one kind: ``fill(config, J, e)``.

    ``J`` (rows × nv) and ``e`` (rows) are views into the builder's buffers, in the order of the
    tasks, each task taking ``row_count`` rows (``task.dim`` unless a filler lays rows out
    otherwise). ``fill`` writes the plain errors (target − value); :meth:`shape` then turns them
    into e* = gain·e + feedforward, and :meth:`fill_weights` writes the rows' weights.
    ``residuals(e)`` gives each task's ‖error‖ from the shaped ``e`` of the last fill.

    The default fills one task at a time from its :meth:`Task.jacobian` and :meth:`Task.error`.
    """

    #: The compiled kernel fills, shapes and weighs this kind's rows (:meth:`native_segments`).
    native = False

    def __init__(self, tasks: Sequence[TaskT], robot: Robot) -> None:
        self.tasks = list(tasks)
        self.robot = robot
        self.dims = [task.row_count(robot) for task in self.tasks]
        self.starts = [int(s) for s in np.cumsum([0] + self.dims[:-1])]

    @property
    def rows(self) -> int:
        return int(sum(self.dims))

    def task_rows(self, k: int) -> slice:
        """The rows of the k-th task within this filler's block."""
        return slice(self.starts[k], self.starts[k] + self.dims[k])

    def fill(self, config: Configuration, J: np.ndarray, e: np.ndarray) -> None:
        for task, start, dim in zip(self.tasks, self.starts, self.dims):
            J[start:start + dim] = task.jacobian(config)
            e[start:start + dim] = task.error(config)

    def shape(self, e: np.ndarray) -> None:
        """e ← gain·e + feedforward, task by task (a feedforward may cover the first rows only)."""
        for task, start, dim in zip(self.tasks, self.starts, self.dims):
            gain, ff = task.gain, task.feedforward
            if gain != 1.0:
                e[start:start + dim] *= gain
            if ff is not None:
                e[start:start + len(ff)] += ff

    def fill_weights(self, w: np.ndarray, enabled: np.ndarray) -> None:
        """Each row's weight, from its task's ``weight`` times ``enabled[k]`` (1, or 0 for a task switched off)."""
        for k, (task, start, dim) in enumerate(zip(self.tasks, self.starts, self.dims)):
            weight = task.weight
            n = weight.shape[0] if weight.ndim else dim
            np.multiply(weight, enabled[k], out=w[start:start + n])
            w[start + n:start + dim] = 0.0

    def residuals(self, e: np.ndarray) -> np.ndarray:
        """‖error‖ of each task from the shaped ``e`` of the last fill (its plain error: the shaping undone)."""
        out = np.empty(len(self.tasks))
        for k, (task, start, dim) in enumerate(zip(self.tasks, self.starts, self.dims)):
            out[k] = float(np.linalg.norm(unshaped(task, e[start:start + dim])))
        return out

    def native_segments(self, data: Any, J: np.ndarray, e: np.ndarray, w: np.ndarray, enabled: np.ndarray,
                        frames: list[Any], postures: list[Any],
                        ) -> Callable[[Configuration, np.ndarray, np.ndarray], None] | None:
        """For a ``native`` filler: hand its tasks to the compiled kernel (append segments to ``frames``
        or ``postures``, see :mod:`wbik.core.kernel`), which then fills, shapes and weighs their rows
        at every fill, and return what Python still fills first (None: nothing)."""
        raise NotImplementedError(f"{type(self).__name__} has no kernel segments")


def unshaped(task: Task, e: np.ndarray) -> np.ndarray:
    """The plain error (e* − feedforward)/gain from a task's shaped rows ``e`` (``e`` itself when unshaped)."""
    if not task.shaped:
        return e
    gain, ff = task.gain, task.feedforward
    plain = e.copy()
    if ff is not None:
        plain[:len(ff)] -= ff
    if gain != 1.0:
        plain /= gain
    return plain


def checked_gain(value: float) -> float:
    """A task's gain as a float in (0, 1], or ValueError."""
    g = float(value)
    if not 0.0 < g <= 1.0:
        raise ValueError(f"task gain must be in (0, 1], got {value!r}")
    return g


class Task:
    """A kinematic objective linearised at a configuration (see the module docstring).

    Subclasses implement :meth:`error` (e = target − value, size :attr:`dim`) and :meth:`jacobian`
    (m × nv) such that the first-order change of the task value under a step Δq is ``J Δq``, and set
    ``dim`` before calling ``Task.__init__`` when they know it. ``tracked`` tasks count toward
    convergence; regularisation tasks (posture) do not.
    """

    name: str = "task"
    tracked: bool = True
    #: The filler that writes this kind of task's rows; tasks naming the same filler are filled together.
    row_filler: type[RowFiller[Any]] = RowFiller
    dim: int | None = None  # rows; None: found from the error at the standing pose when laid out
    #: the feedforward sizes this kind accepts besides ``dim`` (a pose task's translation alone: 3)
    partial_feedforward: tuple[int, ...] = ()

    def __init__(self, weight: float | ArrayLike = 1.0, hard: bool = False, gain: float = 1.0):
        self._weight: np.ndarray = np.ones(self.dim) if self.dim is not None else np.ones(())
        self._gain = np.ones(1)
        self._feedforward = np.zeros(self.dim if self.dim is not None else 0)
        self._feedforward_rows = np.zeros(1)  # 0: no feedforward (a float: the compiled kernel reads doubles)
        self.weight = weight
        self.hard = bool(hard)
        self.gain = gain

    # -- what a user changes ------------------------------------------------------------------------
    @property
    def weight(self) -> np.ndarray:
        """W, one weight per row (``dim`` of them; a scalar is given to every row). Assigning checks
        (finite, non-negative) and copies; writing into the returned array changes it in place."""
        return self._weight

    @weight.setter
    def weight(self, value: float | ArrayLike) -> None:
        if isinstance(value, (float, int)) and self.dim is not None:  # one weight for every row
            if not 0.0 <= value < math.inf:
                raise ValueError(f"task weight must be finite and non-negative, got {value!r}")
            self._weight.fill(value)
            return
        w = np.asarray(value, dtype=float)
        if w.size and not (float(np.min(w)) >= 0.0 and math.isfinite(float(np.max(w)))):  # NaN fails the first
            raise ValueError(f"task weight must be finite and non-negative, got {value!r}")
        if self.dim is None:  # rows not known yet: kept as given, spread over the rows at each fill
            self._weight = w.copy()
            return
        if w.ndim > 1 or (w.ndim == 1 and w.shape[0] != self.dim):
            raise ValueError(f"weight of {self.name!r} must be a scalar or {self.dim} values, got shape {w.shape}")
        self._weight[:] = w

    @property
    def gain(self) -> float:
        """The fraction of the error asked for per step, in (0, 1]."""
        return float(self._gain[0])

    @gain.setter
    def gain(self, value: float) -> None:
        self._gain[0] = checked_gain(value)

    @property
    def feedforward(self) -> np.ndarray | None:
        """The change the target makes over the step (``dim`` entries, or one of
        ``partial_feedforward`` for the first rows only), or None. Assigning copies it; writing
        into the returned array changes it in place."""
        n = int(self._feedforward_rows[0])
        return self._feedforward[:n] if n else None

    @feedforward.setter
    def feedforward(self, value: ArrayLike | None) -> None:
        if value is None:
            self._feedforward_rows[0] = 0.0
            return
        v = np.asarray(value, dtype=float)
        sizes = (self.dim, *self.partial_feedforward) if self.dim is not None else ()
        if v.ndim != 1 or (sizes and v.shape[0] not in sizes):
            want = " or ".join(str(s) for s in sorted(sizes)) if sizes else "dim"
            raise ValueError(f"feedforward of {self.name!r} must have {want} entries, got shape {v.shape}")
        if self.dim is None and v.shape[0] != self._feedforward.shape[0]:
            self._feedforward = np.zeros(v.shape[0])
        self._feedforward[:v.shape[0]] = v
        self._feedforward_rows[0] = v.shape[0]

    @property
    def shaped(self) -> bool:
        """Whether the task asks for other than its plain error (a gain other than 1, or a feedforward)."""
        return bool(self._gain[0] != 1.0 or self._feedforward_rows[0] != 0.0)

    def shaping_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arrays behind ``gain`` (1 entry), ``feedforward`` (``dim``) and its row count (1 entry,
        0 for none): what the compiled kernel reads at each fill."""
        return self._gain, self._feedforward, self._feedforward_rows

    # -- the linearisation --------------------------------------------------------------------------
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


class TargetTask(Task):
    """A task whose target is one array it holds, ``target``: assigning checks the value
    (:meth:`checked_target`) and copies it in; writing into it moves the target in place."""

    _target: np.ndarray

    @property
    def target(self) -> np.ndarray:
        return self._target

    @target.setter
    def target(self, value: ArrayLike) -> None:
        self._target[:] = self.checked_target(value)

    def checked_target(self, value: ArrayLike) -> np.ndarray:
        """``value`` as this task's target (the shape of ``_target``), or ValueError."""
        return np.asarray(value, dtype=float).reshape(self._target.shape)
