"""`wbik ros2` between a real `wbik serve` and real ROS 2 nodes (rclpy, Fast DDS, a domain of this module's).

The service and the node are processes as a user starts them; the ROS 2 side is plain rclpy in the test:
a teleop publishing ``cmd_vel`` at 20 Hz, subscribers of ``joint_commands``, ``odom``, ``robot_description``
and ``/diagnostics``, a driver publishing bad messages.
"""

from __future__ import annotations

import math
import time

import pytest
import zenoh
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from conftest import RosPeer, start_bridge, start_serve, wait_for, wait_info
from wbik.ros2 import topics
from wbik.v1 import stream_pb2

from wbik_client import protocol as keyexprs

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
RATE = 500.0


@pytest.fixture(scope="module")
def system(env, tmp_path_factory):
    """`wbik serve` (go1, 500 Hz stream) and `wbik ros2` joined to it; yields (endpoint, info, bridge)."""
    tmp = tmp_path_factory.mktemp("ros2")
    serve, ep = start_serve(env, tmp, "--rate", str(RATE))
    bridge = None
    try:
        info = wait_info(ep, "go1")
        bridge = start_bridge(env, ep)
        yield ep, info, bridge
    finally:
        if bridge is not None:
            assert bridge.stop() == 0, bridge.output()
        serve.stop()


class StateWatch:
    """The service's RobotState on Zenoh, and when its setpoints came, beside the ROS side (what the node
    was given)."""

    def __init__(self, ep: str):
        self.session = zenoh.open(keyexprs.client_config([ep]))
        self.states: list[stream_pb2.RobotState] = []
        self.setpoint_times: list[int] = []
        self.sub = self.session.declare_subscriber(keyexprs.state("go1"), self._on)
        self.sub_joints = self.session.declare_subscriber(keyexprs.joints("go1"),
                                                          lambda _: self.setpoint_times.append(time.time_ns()))

    def _on(self, sample):
        self.states.append(stream_pb2.RobotState.FromString(sample.payload.to_bytes()))

    def latest(self):
        return self.states[-1] if self.states else None

    def close(self):
        self.sub.undeclare()
        self.sub_joints.undeclare()
        self.session.close()


def _diagnostic(arrays, name_part: str) -> dict[str, str]:
    for _, arr in reversed(arrays):
        for s in arr.status:
            if name_part in s.name:
                return {"level": s.level[0], "message": s.message, **{kv.key: kv.value for kv in s.values}}
    return {}


def teleop(peer: RosPeer, vx: float, duration: float, rate: float = 20.0, wz: float = 0.0) -> int:
    """Publish ``cmd_vel`` at ``rate`` for ``duration`` seconds, as a teleop node does; the count sent."""
    pub = peer.node.create_publisher(Twist, "cmd_vel", RELIABLE)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 20), "wbik ros2 does not subscribe cmd_vel"
    t = Twist()
    t.linear.x, t.angular.z = vx, wz
    sent, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < duration:
        pub.publish(t)
        sent += 1
        time.sleep(max(0.0, t0 + sent / rate - time.monotonic()))
    return sent


def test_a_teleop_at_20_hz_walks_the_robot_1_m_and_the_setpoints_come_at_the_stream_rate(system, peer):
    ep, info, _ = system
    names = [j.name for j in info.joints]
    setpoints = peer.collect(JointState, "joint_commands", RELIABLE, lambda m: (list(m.name), len(m.position)))
    odoms = peer.collect(Odometry, "odom", RELIABLE,
                         lambda m: (m.pose.pose.position.x, m.pose.pose.position.y, m.pose.covariance[0]))
    watch = StateWatch(ep)
    try:
        assert wait_for(lambda: len(setpoints) > 10 and len(odoms) > 2, 20), "no joint_commands / odom from the node"
        x0 = odoms[-1][1][0]
        teleop(peer, 0.5, 3.5)
        t_end = time.time_ns()
        time.sleep(1.0)  # the robot decelerates and stops 0.5 s after the last cmd_vel
        state = watch.latest()
    finally:
        watch.close()
    # the setpoints, with the robot's joint names, at ≥ 95 % of the stream's rate over the walk (the stream's
    # own rate, as a Zenoh subscriber got it in the same 3 s: a loaded machine makes the loop miss ticks)
    in_window = [t for t, _ in setpoints if t_end - 3.0e9 <= t <= t_end]
    streamed = [t for t in watch.setpoint_times if t_end - 3.0e9 <= t <= t_end]
    assert len(streamed) >= 0.5 * RATE * 3.0, f"the stream itself sent {len(streamed)} setpoints in 3 s"
    assert len(in_window) >= 0.95 * len(streamed), f"{len(in_window)} joint_commands for {len(streamed)} setpoints"
    assert all(n == names and k == len(names) for _, (n, k) in setpoints)
    # odom follows the plan (open loop: covariance −1) and the plan walked 1 m
    x1, y1, cov = odoms[-1][1]
    assert cov == -1.0
    assert x1 - x0 >= 1.0, f"odom moved {x1 - x0:.2f} m"
    assert state is not None and state.mode == stream_pb2.LOOP_MODE_OPEN
    assert math.hypot(x1 - state.base.position.x, y1 - state.base.position.y) < 0.02
    assert state.rejected_commands == 0


def test_a_late_joiner_gets_robot_description(system, peer):
    _, info, bridge = system
    time.sleep(1.0)  # the node published it long before this subscriber exists
    got = peer.collect(String, "robot_description", LATCHED, lambda m: m.data)
    assert wait_for(lambda: got, 20), "no robot_description for a late subscriber (transient local)"
    with open(info.urdf) as f:
        assert got[0][1] == f.read()
    assert "robot_description from" in bridge.wait_line("wbik ros2: node")


def test_bad_ros_input_is_refused_and_counted_and_the_node_goes_on(system, peer):
    ep, info, bridge = system
    names = [j.name for j in info.joints]
    diags = peer.collect(DiagnosticArray, "/diagnostics", RELIABLE)
    pubs = {"cmd_vel": peer.node.create_publisher(Twist, "cmd_vel", RELIABLE),
            "joint_states": peer.node.create_publisher(JointState, "joint_states", RELIABLE),
            "imu": peer.node.create_publisher(Imu, "imu", RELIABLE),
            "foot": peer.node.create_publisher(PointStamped, topics.foot_target("FL_foot"), RELIABLE)}
    assert wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 20)
    watch = StateWatch(ep)
    try:
        assert wait_for(lambda: watch.latest() is not None and _diagnostic(diags, "ROS 2 inputs"), 20)
        rejected_before = watch.latest().rejected_commands
        before = _diagnostic(diags, "ROS 2 inputs")
        bad_twist = Twist()
        bad_twist.linear.x = math.nan
        pubs["cmd_vel"].publish(bad_twist)
        pubs["joint_states"].publish(JointState(name=[*names[:-1], "gripper_joint"], position=[0.0] * len(names)))
        pubs["joint_states"].publish(JointState(name=names, position=[0.0] * (len(names) - 1)))
        bad_imu = Imu()
        bad_imu.orientation.w = 0.0  # an all-zero orientation that is not marked "not measured" (covariance −1)
        pubs["imu"].publish(bad_imu)
        wrong_frame = PointStamped()
        wrong_frame.header.frame_id = "base"
        pubs["foot"].publish(wrong_frame)

        def counted():
            d = _diagnostic(diags, "ROS 2 inputs")
            return (d.get("cmd_vel refused non_finite") == "1" and d.get("joint_states refused unknown_joint") == "1"
                    and d.get("joint_states refused length") == "1" and d.get("imu refused quaternion") == "1"
                    and d.get("feet/FL_foot/target refused frame") == "1")
        assert wait_for(counted, 20), repr(_diagnostic(diags, "ROS 2 inputs"))
        d = _diagnostic(diags, "ROS 2 inputs")
        assert d["level"] == 1 and "refused" in d["message"]  # WARN
        assert d["cmd_vel forwarded"] == before["cmd_vel forwarded"] and d["joint_states forwarded"] == "0"
        # the node goes on: a good command still walks the robot, the service never saw the bad ones
        x0 = watch.latest().base.position.x
        teleop(peer, 0.3, 1.5)
        assert bridge.alive(), bridge.output()
        assert wait_for(lambda: watch.latest().base.position.x - x0 > 0.2, 10)
        assert watch.latest().rejected_commands == rejected_before
        assert watch.latest().measurement.received == 0 and watch.latest().measurement.rejected == 0
    finally:
        watch.close()
    assert any("refused a message on joint_states" in line for line in bridge.lines)


def test_the_loop_diagnostic_and_the_resume_service(system, peer):
    diags = peer.collect(DiagnosticArray, "/diagnostics", RELIABLE)
    assert wait_for(lambda: _diagnostic(diags, "walking loop"), 20)
    d = _diagnostic(diags, "walking loop")
    assert d["level"] == 0 and d["mode"] == "open", d
    client = peer.node.create_client(Trigger, "resume")
    assert client.wait_for_service(timeout_sec=20)
    future = client.call_async(Trigger.Request())
    assert wait_for(future.done, 20)
    assert future.result().success


def test_namespace_remapping_twist_stamped_and_foot_targets(system, peer, env):
    """`--ros-args -r __ns:=/stamped -r __node:=wbik_b`: the second node's topics are under /stamped; with
    `--twist-stamped` its cmd_vel is a TwistStamped; a foot target held at 20 Hz lifts that foot there."""
    from geometry_msgs.msg import TwistStamped

    ep, _, _ = system
    bridge = start_bridge(env, ep, "--twist-stamped", "--ros-args", "-r", "__ns:=/stamped", "-r", "__node:=wbik_b")
    watch = StateWatch(ep)
    try:
        assert "node /stamped/wbik_b" in bridge.wait_line("wbik ros2: node")
        cmd = peer.node.create_publisher(TwistStamped, "/stamped/cmd_vel", RELIABLE)
        foot = peer.node.create_publisher(PointStamped, "/stamped/" + topics.foot_target("FL_foot"), RELIABLE)
        assert wait_for(lambda: cmd.get_subscription_count() > 0 and foot.get_subscription_count() > 0, 20)
        assert wait_for(lambda: watch.latest() is not None, 20)
        seq0 = watch.latest().command_sequence
        t = TwistStamped()
        t.twist.linear.x = 0.0
        cmd.publish(t)
        assert wait_for(lambda: watch.latest().command_sequence != seq0, 10), "the TwistStamped never arrived"
        target = PointStamped()
        target.header.frame_id = "odom"
        s = next(f for f in watch.latest().feet if f.frame == "FL_foot").position  # where the robot stands now
        target.point.x, target.point.y, target.point.z = s.x + 0.03, s.y, s.z + 0.06
        t0 = time.monotonic()

        def lifted():
            fl = next(f for f in watch.latest().feet if f.frame == "FL_foot")
            return abs(fl.position.z - target.point.z) < 0.01 and abs(fl.position.x - target.point.x) < 0.01

        ok = False
        while time.monotonic() - t0 < 15 and not ok:
            foot.publish(target)
            time.sleep(0.05)
            ok = lifted()
        assert ok, next(f for f in watch.latest().feet if f.frame == "FL_foot")
    finally:
        watch.close()
        assert bridge.stop() == 0, bridge.output()
