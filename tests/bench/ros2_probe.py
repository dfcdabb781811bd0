"""A subscriber of the walking stream's setpoints for ``bench_ros2``: how long each took from the service's
publication (``JointSetpoints.stamp``, the service's clock when its tick finished) to this process.

    ros2_probe.py ros   --duration S [--warmup S]            # sensor_msgs/JointState on joint_commands (rclpy)
    ros2_probe.py zenoh --duration S [--warmup S] --connect EP  # JointSetpoints on wbik/go1/joints (the anchor)

The ``ros`` mode runs in .venv-ros2 (rclpy); both print ``READY`` once subscribed and, at the end, ``RESULT
<json>`` with the latencies in µs and the count of messages. The ROS domain and discovery range come from
the environment (the bench sets them).
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def run_ros(args) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("wbik_bench_probe")
    lat: list[float] = []
    t_start = [0]

    def on(m: JointState) -> None:
        now = time.time_ns()
        if now >= t_start[0]:
            lat.append((now - (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)) / 1e3)

    node.create_subscription(JointState, "joint_commands", on, QoSProfile(depth=10,
                                                                          reliability=ReliabilityPolicy.RELIABLE))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    print("READY {}", flush=True)
    t_start[0] = time.time_ns() + int(args.warmup * 1e9)
    t_end = time.monotonic() + args.warmup + args.duration
    while time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return {"latency_us": lat, "count": len(lat)}


def run_zenoh(args) -> dict:
    import zenoh

    from wbik.v1 import stream_pb2

    from wbik_client import protocol

    lat: list[float] = []
    t_start = [0]

    def on(sample) -> None:
        now = time.time_ns()
        if now >= t_start[0]:
            sp = stream_pb2.JointSetpoints.FromString(sample.payload.to_bytes())
            lat.append((now - (sp.stamp.seconds * 1_000_000_000 + sp.stamp.nanos)) / 1e3)

    with zenoh.open(protocol.client_config([args.connect])) as session:
        sub = session.declare_subscriber(protocol.joints("go1"), on)
        print("READY {}", flush=True)
        t_start[0] = time.time_ns() + int(args.warmup * 1e9)
        time.sleep(args.warmup + args.duration)
        sub.undeclare()
    return {"latency_us": lat, "count": len(lat)}


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=["ros", "zenoh"])
    p.add_argument("--duration", type=float, required=True)
    p.add_argument("--warmup", type=float, default=1.0)
    p.add_argument("--connect", default="")
    args = p.parse_args()
    result = run_ros(args) if args.mode == "ros" else run_zenoh(args)
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
