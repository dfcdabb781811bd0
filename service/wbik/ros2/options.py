"""The options of ``wbik ros2``'s bridge (:class:`~wbik.ros2.node.RosBridge`), checked where they are made."""

from __future__ import annotations

from dataclasses import dataclass

from . import topics


@dataclass
class BridgeOptions:
    odom_rate: float = 50.0            # Hz of odom (and /tf); 0: every RobotState
    twist_stamped: bool = False        # cmd_vel is geometry_msgs/TwistStamped
    publish_joint_states: bool = False  # publish the setpoints on joint_states (and read no joint_states)
    imu_timeout: float = 0.1           # s: an older Imu is left out of the measurement
    feet_timeout: float = 0.5          # s: a foot target older than this puts the foot back down
    odom_frame: str = topics.ODOM_FRAME

    def __post_init__(self) -> None:
        if not (self.odom_rate >= 0 and self.odom_rate < float("inf")):
            raise ValueError(f"odom rate must be ≥ 0 Hz, got {self.odom_rate!r}")
        for name in ("imu_timeout", "feet_timeout"):
            v = getattr(self, name)
            if not (v > 0 and v < float("inf")):
                raise ValueError(f"{name.replace('_', ' ')} must be a positive number of seconds, got {v!r}")
