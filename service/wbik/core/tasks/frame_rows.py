"""The rows of frame tasks (positions and poses), filled together from one pinocchio pass.

Every frame task takes six rows, linear then angular, whose Jacobian is the frame's 6 × nv
LOCAL_WORLD_ALIGNED Jacobian: all of them are copied from pinocchio's data in one concatenation,
all translation errors p_target − p(q) come from one subtraction, and each oriented task adds
log₃(R_target R(q)ᵀ). A position task's angular rows keep zero error and zero weight, so they add
nothing to the cost.

The filler reads each task's own arrays (target translation and rotation, weight, gain,
feedforward) at every fill, as the compiled kernel does when it fills these rows: what a user
writes into a task is in the next step (see :mod:`wbik.core.tasks.task`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..configuration import Configuration
from ..kernel import FrameSegment, PostureSegment, support_columns
from ..robot import Robot
from .task import RowFiller, Task, checked_gain, unshaped

if TYPE_CHECKING:
    from .frame_position import FramePositionTask

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class FrameRows(RowFiller["FrameTask"]):
    """The rows of frame tasks, six per task (see the module docstring)."""

    native = True

    def __init__(self, tasks: Sequence[FrameTask], robot: Robot) -> None:
        super().__init__(tasks, robot)
        k = len(self.tasks)
        self.dims = [6] * k
        self.starts = list(range(0, 6 * k, 6))
        self.model = robot.model
        self.fids = [robot.frame_id(t.frame) for t in self.tasks]
        self._targets = [t.target_translation for t in self.tasks]  # the tasks' own arrays
        self._oriented = [(i, t.target_rotation) for i, t in enumerate(self.tasks) if t.oriented]
        self._data: pin.Data | None = None
        self._rot = np.zeros((3, 3))

    def _bind(self, data: pin.Data) -> None:
        """Views into ``data.oMf`` (pinocchio updates them in place)."""
        self._data = data
        self._trans = [data.oMf[f].translation for f in self.fids]
        self._rots = [(i, target, data.oMf[self.fids[i]].rotation.T) for i, target in self._oriented]  # Rᵀ views

    def fill(self, config: Configuration, J: np.ndarray, e: np.ndarray) -> None:
        self._rotations(config, J, e)
        np.concatenate([pin.getFrameJacobian(self.model, config.data, f, _LWA) for f in self.fids], out=J)
        E = e.reshape(len(self.fids), 6)
        np.subtract(self._targets, self._trans, out=E[:, :3])

    def _rotations(self, config: Configuration, J: np.ndarray, e: np.ndarray) -> None:
        """The orientation errors log₃(R_target R(q)ᵀ) of the oriented tasks."""
        if config.data is not self._data:
            self._bind(config.data)
        E = e.reshape(len(self.fids), 6)
        rot = self._rot
        for i, target, Rt in self._rots:
            E[i, 3:] = pin.log3(np.dot(target, Rt, out=rot))

    def native_segments(self, data: pin.Data, J: np.ndarray, e: np.ndarray, w: np.ndarray, enabled: np.ndarray,
                        frames: list[FrameSegment], postures: list[PostureSegment],
                        ) -> Callable[[Configuration, np.ndarray, np.ndarray], None] | None:
        """One kernel segment per task (its Jacobian, translation error, shaping and weights); what
        is left for Python (the orientation errors, when a task is oriented) is returned."""
        for i, (task, f) in enumerate(zip(self.tasks, self.fids)):
            rows = slice(6 * i, 6 * i + 6)
            frames.append((data.oMf[f].translation, task.target_translation, support_columns(self.model, f),
                           J[rows], e[rows], w[rows], task.weight, enabled[i:i + 1], *task.shaping_arrays()))
        return self._rotations if self._oriented else None

    def residuals(self, e: np.ndarray) -> np.ndarray:
        E = e.reshape(len(self.fids), 6)
        if any(t.shaped for t in self.tasks):
            E = np.array([unshaped(t, E[i]) for i, t in enumerate(self.tasks)])
        norms: np.ndarray = np.sqrt(np.add.reduce(E * E, axis=1))
        return norms


class FrameTask(Task):
    """A task on one frame whose rows :class:`FrameRows` fills: six rows (linear, angular) and a target
    translation; an ``oriented`` one (a :class:`~wbik.core.tasks.frame_pose.FramePoseTask`) also has
    a target rotation."""

    row_filler = FrameRows
    oriented = False
    dim: int

    def __init__(self, frame: str, weight: float | ArrayLike = 1.0, hard: bool = False, gain: float = 1.0):
        self.frame = frame
        self.name = frame
        super().__init__(weight, hard, gain)

    @property
    def target_translation(self) -> np.ndarray:
        """The target's position (3,), the task's own array: written in place, it moves the target."""
        raise NotImplementedError

    @property
    def target_rotation(self) -> np.ndarray:
        """The target's rotation (3 × 3) of an oriented task, the task's own array."""
        raise NotImplementedError


class FrameTargets:
    """The targets, feedforward and gain of several frame position tasks, set in one call (a walking
    tick moves every foot): row i of each array goes to task i through its setters."""

    def __init__(self, tasks: Sequence[FramePositionTask]):
        self.tasks = list(tasks)

    def set(self, targets: ArrayLike, feedforward: ArrayLike | None, gain: float) -> None:
        """Row i of ``targets`` (k × 3) and of ``feedforward`` (k × 3, or None) to task i; ``gain`` to all."""
        k = len(self.tasks)
        T = np.asarray(targets, dtype=float)
        F = None if feedforward is None else np.asarray(feedforward, dtype=float)
        if T.shape != (k, 3) or (F is not None and F.shape != (k, 3)):
            raise ValueError(f"targets and feedforward must be {k} × 3 arrays")
        g = checked_gain(gain)
        for i, task in enumerate(self.tasks):
            task.target = T[i]
            task.feedforward = None if F is None else F[i]
            task.gain = g
