"""Tasks: each maps a configuration to an error e (what should change) and a Jacobian J (how Δq changes it).

A task contributes ½‖W (J Δq − e)‖² to the QP cost, or the equality J Δq = e when it is hard.
"""

from .base_pose import BasePoseTask
from .com import ComTask
from .frame_orientation import FrameOrientationTask
from .frame_pose import FramePoseTask
from .frame_position import FramePositionTask
from .posture import PostureTask
from .task import TargetTask, Task

__all__ = ["Task", "TargetTask", "FramePositionTask", "FrameOrientationTask",
           "FramePoseTask", "BasePoseTask", "PostureTask", "ComTask"]
