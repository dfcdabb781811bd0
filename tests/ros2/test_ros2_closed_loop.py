"""A ROS 2 robot closes wbik's loop through `wbik ros2` with no code of wbik's.

The robot is `wbik sim` behind a ROS 2 driver written here in plain rclpy: the driver takes the
setpoints from ``joint_commands`` (sensor_msgs/JointState) to the simulator's motors, and publishes the
simulator's encoders as ``joint_states`` and its IMU as ``imu``, stamped with its own clock, as a driver
does. wbik sees the robot only through ROS 2: the simulator runs in a namespace of its own, ``relay``.
A teleop publishes ``cmd_vel`` at 20 Hz; the service must close its loop (RobotState.mode CLOSED) and the
simulated robot must walk 1 m.

The service's stream runs in real time; the simulator in lockstep, advancing by the time between two
setpoints' stamps (what the controller itself advanced): on the 2 shared cores of CI, five processes at
500 Hz in real time could not keep up (the simulator, falling behind the wall clock, walked −0.4 to 0.2 m
in 15 s at a load average of 11), while the lockstep robot is exactly as far behind as its messages are.
"""

from __future__ import annotations

import contextlib
import os
import time

import pytest
import zenoh
from geometry_msgs.msg import Twist
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from conftest import WBIK, Proc, RosPeer, start_bridge, start_serve, wait_for, wait_info
from wbik.v1 import measurement_pb2, stream_pb2

from wbik_client import protocol as keyexprs

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
SIM_NS = "relay"
RATE = 250.0  # Hz of the stream (and the simulator): half the default, for a loaded 2-core machine
# 1 m at 0.4 m/s takes 2.5 s and the start; a loaded machine slows the simulator (real time: it keeps up
# with the wall clock only as far as the CPUs let it), so the teleop goes on until 1 m or this long
WALK_FOR_AT_MOST_S = 15.0
# The walking loop's thread real-time (README, Real-time placement), as on a robot's computer: on a machine
# loaded by other work (load average 6–8 on 2 cores) the loop otherwise missed half its ticks and the robot,
# its motors fed late, fell over in 3 runs of 5. As root (CI); without root the loop runs as by default.
PLACED = ("--stream-priority", "50") if os.geteuid() == 0 else ()
# The driver's measurements cross DDS and then Zenoh, through three Python processes: at a load average of
# 7–10 they arrived 50–85 ms old, over the default measurement timeout (0.05 s), the loop ran open most
# ticks and the robot fell; with 0.15 s (README, ROS 2) it walked in most runs at that load, in every one
# below it.
MEASUREMENT_TIMEOUT = "0.15"


class RosDriver:
    """The robot's ROS 2 driver: joint_commands → the simulator's joints; its measured → joint_states + imu."""

    def __init__(self, peer: RosPeer, session: zenoh.Session):
        self.peer, self.session = peer, session
        self.tick = 0
        self.t0_ns: int | None = None  # the driver's clock at the simulator's time 0
        self.truth_x: list[float] = []
        self.truth_pose = None
        self.last_stamp_ns: int | None = None
        # a lockstep simulator answers every setpoint: none may be dropped on the way
        self.to_motors = session.declare_publisher(keyexprs.joints(SIM_NS),
                                                   congestion_control=zenoh.CongestionControl.BLOCK)
        self.pub_js = peer.node.create_publisher(JointState, "joint_states", qos_profile_sensor_data)
        self.pub_imu = peer.node.create_publisher(Imu, "imu", qos_profile_sensor_data)
        self.commands = peer.node.create_subscription(JointState, "joint_commands", self._on_command, RELIABLE)
        self.sub = session.declare_subscriber(keyexprs.measured(SIM_NS), self._on_measured)

    def _on_command(self, js: JointState) -> None:
        self.tick += 1
        stamp = js.header.stamp.sec * 1_000_000_000 + js.header.stamp.nanosec
        dt = 0.0 if self.last_stamp_ns is None else min(max(stamp - self.last_stamp_ns, 0) * 1e-9, 0.1)
        self.last_stamp_ns = stamp
        sp = stream_pb2.JointSetpoints(tick=self.tick, joint_names=list(js.name), positions=list(js.position),
                                       velocities=list(js.velocity), torques=list(js.effort), dt=dt)
        self.to_motors.put(sp.SerializeToString())

    def _on_measured(self, sample) -> None:
        m = measurement_pb2.RobotMeasurement.FromString(sample.payload.to_bytes())
        t_sim = m.stamp.seconds * 1_000_000_000 + m.stamp.nanos
        if self.t0_ns is None:
            self.t0_ns = time.time_ns() - t_sim
        sec, nsec = divmod(self.t0_ns + t_sim, 1_000_000_000)
        js = JointState(name=list(m.joint_names), position=list(m.joint_positions),
                        velocity=list(m.joint_velocities), effort=list(m.joint_torques))
        js.header.stamp.sec, js.header.stamp.nanosec = sec, nsec
        js.header.frame_id = "base"
        imu = Imu()
        imu.header = js.header
        o, g, a = m.imu.orientation, m.imu.angular_velocity, m.imu.linear_acceleration
        imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = o.x, o.y, o.z, o.w
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = g.x, g.y, g.z
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = a.x, a.y, a.z
        self.pub_imu.publish(imu)   # the IMU first: the measurement of these joints carries it
        self.pub_js.publish(js)
        self.truth_x.append(m.base_pose.position.x)  # the simulator's truth (--truth), for the test alone
        self.truth_pose = m.base_pose

    def close(self) -> None:
        self.sub.undeclare()
        self.peer.node.destroy_subscription(self.commands)


@contextlib.contextmanager
def ros_robot(env, tmp_path, *sim_flags: str):
    """`wbik serve`, `wbik sim` in the namespace ``relay`` (with ``sim_flags``) and `wbik ros2`."""
    serve, ep = start_serve(env, tmp_path, "--rate", str(RATE), "--measurement-timeout", MEASUREMENT_TIMEOUT,
                            *PLACED)
    procs = [serve]
    try:
        info = wait_info(ep, "go1")
        sim = Proc([str(WBIK), "sim", "--namespace", SIM_NS, "--connect", ep, "--view", "none", "--truth",
                    "--lockstep", "--rate", str(RATE), "--kp", "100", "--kd", "3", *sim_flags], env, "wbik sim")
        procs.append(sim)
        sim.wait_line("wbik sim:")
        procs.append(start_bridge(env, ep))
        yield ep, info, procs
    finally:
        for p in reversed(procs):
            p.stop()


@pytest.fixture
def robot_in_ros(env, tmp_path):
    with ros_robot(env, tmp_path) as r:
        yield r


def test_a_ros_2_driver_closes_the_loop_and_a_20_hz_teleop_walks_the_simulated_robot_1_m(robot_in_ros, peer):
    ep, _, procs = robot_in_ros
    session = zenoh.open(keyexprs.client_config([ep]))
    payloads: list[bytes] = []  # parsed when read: this process is the driver too
    state_sub = session.declare_subscriber(keyexprs.state("go1"), lambda s: payloads.append(s.payload.to_bytes()))

    def state(k: int = -1) -> stream_pb2.RobotState:
        return stream_pb2.RobotState.FromString(payloads[k])
    driver = RosDriver(peer, session)
    try:
        assert wait_for(lambda: payloads and state().mode == stream_pb2.LOOP_MODE_CLOSED, 30), (
            f"the loop did not close through ROS 2: {state() if payloads else 'no state'}")
        time.sleep(1.0)  # standing in closed loop
        x0 = driver.truth_x[-1]
        n0 = len(payloads)
        pub = peer.node.create_publisher(Twist, "cmd_vel", RELIABLE)
        assert wait_for(lambda: pub.get_subscription_count() > 0, 20)
        cmd = Twist()
        cmd.linear.x = 0.4
        t0, sent = time.monotonic(), 0
        while time.monotonic() - t0 < WALK_FOR_AT_MOST_S and driver.truth_x[-1] - x0 < 1.0:
            pub.publish(cmd)
            sent += 1
            time.sleep(max(0.0, t0 + sent / 20.0 - time.monotonic()))
        walked = [stream_pb2.RobotState.FromString(p) for p in payloads[n0:]]
        time.sleep(1.0)
        x1 = driver.truth_x[-1]
    finally:
        driver.close()
        state_sub.undeclare()
        session.close()
    assert all(p.alive() for p in procs), "\n".join(p.output() for p in procs)
    modes = [s.mode for s in walked]
    closed = modes.count(stream_pb2.LOOP_MODE_CLOSED) / len(modes)
    fell = [s for s in walked if s.mode == stream_pb2.LOOP_MODE_FALLEN]
    assert not fell, (f"fell {fell[0].time - walked[0].time:.2f} s into the walk: {fell[0].fall_reason} (closed "
                      f"{modes.count(stream_pb2.LOOP_MODE_CLOSED)} of {len(modes)} ticks, missed ticks "
                      f"{walked[-1].timing.missed_total - walked[0].timing.missed_total}, measurements "
                      f"{walked[-1].measurement}; the driver relayed {driver.tick} setpoints and "
                      f"{len(driver.truth_x)} measurements)")
    assert closed >= 0.9, f"closed loop for {closed:.0%} of the walk's ticks"
    # in lockstep one measurement answers each setpoint: about one per tick of the walk
    ticks = walked[-1].timing.ticks_total - walked[0].timing.ticks_total
    received = walked[-1].measurement.received - walked[0].measurement.received
    assert received >= 0.8 * ticks > 0
    # and the service took them: a joint_states whose imu was lost on the way (best effort) or came over 0.1 s
    # before it goes without an attitude, which the service refuses; at most 1 % of them
    assert walked[-1].measurement.rejected - walked[0].measurement.rejected <= 0.01 * received
    a, b = walked[0], walked[-1]
    assert x1 - x0 >= 1.0, (
        f"the simulated robot walked {x1 - x0:.2f} m in {WALK_FOR_AT_MOST_S:g} s at 0.4 m/s (the plan "
        f"{b.base.position.x - a.base.position.x:.2f} m, the estimate "
        f"{b.base_estimate.position.x - a.base_estimate.position.x:.2f} m; "
        f"closed {closed:.0%}, stale ticks {b.measurement.stale - a.measurement.stale}, missed ticks "
        f"{b.timing.missed_total - a.timing.missed_total} of {b.timing.ticks_total - a.timing.ticks_total}, "
        f"{len(driver.truth_x)} measurements; the trunk at the end {driver.truth_pose})")


def test_a_fall_is_an_error_in_diagnostics_and_the_resume_service_ends_the_safe_mode(env, tmp_path, peer):
    """The simulated robot pushed over (400 N sideways at 2 s for 0.3 s): `/diagnostics` reports the walking
    loop ERROR with the service's fall reason, and a call of `resume` takes the loop out of the fall's safe
    mode, as the service logs (the robot still lying, it may find it fallen again at once)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    with ros_robot(env, tmp_path, "--push", "2,0,400,0,0.3") as (ep, _, procs):
        session = zenoh.open(keyexprs.client_config([ep]))
        modes: list[int] = []
        def on_state(sample) -> None:
            modes.append(stream_pb2.RobotState.FromString(sample.payload.to_bytes()).mode)

        sub = session.declare_subscriber(keyexprs.state("go1"), on_state)
        driver = RosDriver(peer, session)
        diags = peer.collect(DiagnosticArray, "/diagnostics", RELIABLE,
                             lambda a: [(s.level[0], s.message) for s in a.status if "walking loop" in s.name])
        try:
            assert wait_for(lambda: any(d and d[0][0] == 2 for _, d in diags), 40), (
                f"no ERROR in /diagnostics; modes seen {set(modes)}")
            level, message = next(d[0] for _, d in diags if d and d[0][0] == 2)
            assert message.startswith("fallen: ") and "resume" in message
            assert stream_pb2.LOOP_MODE_FALLEN in modes
            client = peer.node.create_client(Trigger, "resume")
            assert client.wait_for_service(timeout_sec=20)
            future = client.call_async(Trigger.Request())
            assert wait_for(future.done, 20) and future.result().success
            assert wait_for(lambda: any("resumed after the fall" in line for line in procs[0].lines), 10), (
                f"resume did not leave the safe mode: {procs[0].output()}")
        finally:
            driver.close()
            sub.undeclare()
            session.close()
        assert all(p.alive() for p in procs)
