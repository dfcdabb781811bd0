"""Position of a frame's origin in the world."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..configuration import Configuration
from .frame_rows import FrameTask
from .task import TargetTask


class FramePositionTask(FrameTask, TargetTask):
    """e = p_target − p(q) (3,), J = the linear rows of the frame's world-aligned Jacobian.

    ``target`` is the task's own 3-vector in the world: assigning copies into it, writing into it
    moves the target in place (keep a copy to remember an old target).
    """

    oriented = False
    dim = 3

    def __init__(self, frame: str, target: ArrayLike, weight: float | ArrayLike = 1.0,
                 hard: bool = False, gain: float = 1.0):
        self._target = np.zeros(3)
        super().__init__(frame, weight, hard, gain)
        self.target = target

    @property
    def target_translation(self) -> np.ndarray:
        return self._target

    def error(self, config: Configuration) -> np.ndarray:
        e: np.ndarray = self._target - config.placement(self.frame).translation
        return e

    def jacobian(self, config: Configuration) -> np.ndarray:
        return config.jacobian(self.frame)[:3]
