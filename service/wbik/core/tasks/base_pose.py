"""Pose of the floating base."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..robot import Robot
from .frame_pose import FramePoseTask


class BasePoseTask(FramePoseTask):
    """A :class:`FramePoseTask` on the robot's root body; its residual is reported as ``base``."""

    def __init__(self, base_frame: str, target: pin.SE3, weight: float | ArrayLike = 1.0,
                 hard: bool = False, gain: float = 1.0):
        super().__init__(base_frame, target, weight, hard, gain)
        self.name = "base"

    @staticmethod
    def for_robot(robot: Robot, target: pin.SE3, weight: float | ArrayLike = 1.0, hard: bool = False) -> BasePoseTask:
        """The base task of ``robot``; a fixed-base robot has no base to move and is refused (ValueError)."""
        robot.require_floating("a base pose task")
        return BasePoseTask(robot.base_frame, target, weight, hard)

    @staticmethod
    def from_xyzquat(base_frame: str, position: ArrayLike, quat_xyzw: ArrayLike, weight: float | ArrayLike = 1.0,
                     hard: bool = False) -> BasePoseTask:
        q = np.asarray(quat_xyzw, dtype=float)
        R = pin.Quaternion(q[3], q[0], q[1], q[2]).normalized().matrix()
        return BasePoseTask(base_frame, pin.SE3(R, np.asarray(position, dtype=float)), weight, hard)
