"""Pose (position and orientation) of a frame in the world."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..configuration import Configuration
from .frame_rows import FrameTask


class FramePoseTask(FrameTask):
    """e = [p_target − p(q); log₃(R_target R(q)ᵀ)] (6,), J = the frame's 6 × nv world-aligned Jacobian.

    ``weight`` may be a 6-vector to weigh position (first three) and orientation rows differently;
    a feedforward may have 6 entries or 3 (the translation's alone). ``target`` is a
    ``pinocchio.SE3`` built from the task's own arrays ``target_translation`` (3,) and
    ``target_rotation`` (3 × 3): assigning an SE3 copies into them, and writing into them moves the
    target in place (the SE3 that ``target`` returns is a copy).
    """

    oriented = True
    dim = 6
    partial_feedforward = (3,)

    def __init__(self, frame: str, target: pin.SE3, weight: float | ArrayLike = 1.0,
                 hard: bool = False, gain: float = 1.0):
        self._translation = np.zeros(3)
        self._rotation = np.eye(3)
        super().__init__(frame, weight, hard, gain)
        self.target = target

    @property
    def target_translation(self) -> np.ndarray:
        return self._translation

    @property
    def target_rotation(self) -> np.ndarray:
        return self._rotation

    @property
    def target(self) -> pin.SE3:
        return pin.SE3(self._rotation, self._translation)

    @target.setter
    def target(self, value: pin.SE3) -> None:
        self._translation[:] = value.translation
        self._rotation[:] = value.rotation

    def error(self, config: Configuration) -> np.ndarray:
        M = config.placement(self.frame)
        return np.concatenate([self._translation - M.translation, pin.log3(self._rotation @ M.rotation.T)])

    def jacobian(self, config: Configuration) -> np.ndarray:
        return config.jacobian(self.frame)
