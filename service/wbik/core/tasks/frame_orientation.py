"""Orientation of a frame in the world."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..configuration import Configuration
from .task import TargetTask


class FrameOrientationTask(TargetTask):
    """e = log₃(R_target R(q)ᵀ) (3,, world axes), J = the angular rows of the world-aligned Jacobian.

    The rotation that takes the frame to its target, R_target R(q)ᵀ = exp([e]×), is applied on the
    left, i.e. about world axes, which is how the world-aligned angular velocity rotates the frame.
    ``target`` is the task's own 3 × 3 array: assigning copies into it, writing into it moves it.
    """

    dim = 3

    def __init__(self, frame: str, target: ArrayLike, weight: float | ArrayLike = 1.0,
                 hard: bool = False, gain: float = 1.0):
        self.frame = frame
        self.name = frame + ":orientation"
        self._target = np.eye(3)
        super().__init__(weight, hard, gain)
        self.target = target

    def error(self, config: Configuration) -> np.ndarray:
        e: np.ndarray = pin.log3(self._target @ config.placement(self.frame).rotation.T)
        return e

    def jacobian(self, config: Configuration) -> np.ndarray:
        return config.jacobian(self.frame)[3:]
