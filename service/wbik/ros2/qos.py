"""The QoS profiles of :mod:`wbik.ros2.topics` (``topics.QOS``), as rclpy objects: ``PROFILES[key]``."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .topics import QOS

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient local": DurabilityPolicy.TRANSIENT_LOCAL}

PROFILES: dict[str, QoSProfile] = {
    key: QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=_RELIABILITY[reliability],
                    durability=_DURABILITY[durability])
    for key, (reliability, durability, depth) in QOS.items()
}
