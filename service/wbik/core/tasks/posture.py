"""Posture: a pull of the actuated joints toward a reference configuration."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..configuration import Configuration
from ..kernel import FrameSegment, PostureSegment
from ..robot import Robot
from .task import RowFiller, Task


class PostureRows(RowFiller["PostureTask"]):
    """Posture rows: their Jacobian is a constant selection (written once), only e = q_ref − q changes."""

    native = True

    def prepare(self, J: np.ndarray) -> None:
        for task, start, dim in zip(self.tasks, self.starts, self.dims):
            J[start:start + dim] = task.selection

    def fill(self, config: Configuration, J: np.ndarray, e: np.ndarray) -> None:
        q_j = config.q[self.robot.q_sel]
        for task, start, dim in zip(self.tasks, self.starts, self.dims):
            np.subtract(task.ref, q_j, out=e[start:start + dim])

    def native_segments(self, data: pin.Data, J: np.ndarray, e: np.ndarray, w: np.ndarray, enabled: np.ndarray,
                        frames: list[FrameSegment], postures: list[PostureSegment],
                        ) -> Callable[[Configuration, np.ndarray, np.ndarray], None] | None:
        """Every task's e = q_ref − q, shaping and weights to the compiled kernel: nothing is left for Python."""
        idx = [int(i) for i in self.robot.idx_q]
        for k, (task, start, dim) in enumerate(zip(self.tasks, self.starts, self.dims)):
            rows = slice(start, start + dim)
            postures.append((idx, task.ref, e[rows], w[rows], task.weight, enabled[k:k + 1], *task.shaping_arrays()))
        return None


class PostureTask(Task):
    """e = q_ref,j − q_j over the actuated joints (n_joints,), J = the selection of their tangent columns.

    Used as regularisation with a small weight: it resolves redundancy and keeps the solution
    near a nominal pose. It does not count toward convergence. As a hard task it freezes the
    joints at q_ref (J Δq = e exactly), which is only useful with few joints. ``ref`` is the
    task's own array: assigning copies into it, writing into it moves it.
    """

    tracked = False
    row_filler = PostureRows

    def __init__(self, robot: Robot, q_ref: ArrayLike, weight: float | ArrayLike = 1e-4,
                 hard: bool = False, gain: float = 1.0):
        self.name = "posture"
        self.dim = robot.n_joints
        self._ref = np.asarray(q_ref, dtype=float)[robot.idx_q].copy()
        self.selection = np.zeros((robot.n_joints, robot.nv))
        self.selection[np.arange(robot.n_joints), robot.idx_v] = 1.0
        super().__init__(weight, hard, gain)

    @property
    def ref(self) -> np.ndarray:
        """The reference of the actuated joints (n_joints,)."""
        ref: np.ndarray = self._ref
        return ref

    @ref.setter
    def ref(self, value: ArrayLike) -> None:
        v = np.asarray(value, dtype=float)
        if v.shape != self._ref.shape:
            raise ValueError(f"posture reference must have shape {self._ref.shape}, got {v.shape}")
        self._ref[:] = v

    def error(self, config: Configuration) -> np.ndarray:
        e: np.ndarray = self._ref - config.q[config.robot.idx_q]
        return e

    def jacobian(self, config: Configuration) -> np.ndarray:
        return self.selection
