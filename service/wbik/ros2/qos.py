"""The QoS profiles of :mod:`wbik.ros2.topics`, as rclpy objects.

=========  ==================================================  =====================================================
key        profile                                             used for
=========  ==================================================  =====================================================
command    reliable, volatile, keep last 10                    ``cmd_vel``, foot targets (ROS 2's default profile)
sensor     best effort, volatile, keep last 5                  ``joint_states``, ``imu`` read from the driver
                                                               (rclpy's ``qos_profile_sensor_data``)
stream     reliable, volatile, keep last 10                    ``joint_commands``, ``odom``, ``/diagnostics``
latched    reliable, transient local, keep last 1              ``robot_description`` (as robot_state_publisher)
tf         reliable, volatile, keep last 100                   ``/tf`` (tf2's broadcaster)
=========  ==================================================  =====================================================
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _profile(reliability: ReliabilityPolicy, depth: int,
             durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)


PROFILES: dict[str, QoSProfile] = {
    "command": _profile(ReliabilityPolicy.RELIABLE, 10),
    "sensor": _profile(ReliabilityPolicy.BEST_EFFORT, 5),
    "stream": _profile(ReliabilityPolicy.RELIABLE, 10),
    "latched": _profile(ReliabilityPolicy.RELIABLE, 1, DurabilityPolicy.TRANSIENT_LOCAL),
    "tf": _profile(ReliabilityPolicy.RELIABLE, 100),
}


def describe(key: str) -> str:
    """The profile ``key`` in words, for the README's topic table."""
    p = PROFILES[key]
    rel = "reliable" if p.reliability == ReliabilityPolicy.RELIABLE else "best effort"
    dur = "transient local" if p.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
    return f"{rel}, {dur}, keep last {p.depth}"
