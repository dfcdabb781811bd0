"""wbik.ros2.conversions on real ROS 2 messages: JointState by name ↔ the robot's order, Imu ↔ wbik's Imu,
Twist → BaseCommand, RobotState → Odometry (estimate and plan), and what is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, TransformStamped, Twist
from hypothesis import given, settings, strategies as st
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, JointState

from wbik.ros2 import conversions as conv
from wbik.ros2.conversions import JointOrder, RosInputError
from wbik.v1 import measurement_pb2, stream_pb2

NAMES = ["FL_hip_joint", "FL_thigh_joint", "FL_calf_joint", "FR_hip_joint", "FR_thigh_joint", "FR_calf_joint"]
ORDER = JointOrder(NAMES)
FEET = ["FL_foot", "FR_foot", "RL_foot", "RR_foot"]
finite = st.floats(-1e3, 1e3, allow_nan=False)


def _quat(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return [*(a * math.sin(angle / 2)), math.cos(angle / 2)]


unit_quats = st.builds(_quat,
                       st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1),
                       st.floats(-math.pi, math.pi))


# -- JointState ⇄ the robot's order ------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(perm=st.permutations(range(len(NAMES))), q=st.lists(finite, min_size=6, max_size=6),
       dq=st.lists(finite, min_size=6, max_size=6), with_effort=st.booleans())
def test_joint_state_by_name_lands_in_the_robots_order(perm, q, dq, with_effort):
    js = JointState(name=[NAMES[i] for i in perm], position=[q[i] for i in perm], velocity=[dq[i] for i in perm],
                    effort=[10.0 * q[i] for i in perm] if with_effort else [])
    out = measurement_pb2.RobotMeasurement()
    conv.joint_state_to_measurement(js, ORDER, out)
    assert list(out.joint_names) == NAMES
    assert list(out.joint_positions) == pytest.approx(q, abs=0)
    assert list(out.joint_velocities) == pytest.approx(dq, abs=0)
    assert list(out.joint_torques) == (pytest.approx([10.0 * v for v in q], abs=0) if with_effort else [])


def test_setpoints_become_a_joint_state_and_back_by_name():
    sp = stream_pb2.JointSetpoints(tick=7, joint_names=NAMES, positions=[0.1 * i for i in range(6)],
                                   velocities=[0.01 * i for i in range(6)], torques=[1.0 + i for i in range(6)],
                                   kp=[100.0] * 6, kd=[3.0] * 6)
    sp.stamp.FromNanoseconds(1_766_000_000_123_456_789)
    js = JointState()
    conv.setpoints_to_joint_state(sp, js)
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (1_766_000_000, 123_456_789)
    assert list(js.name) == NAMES
    assert list(js.position) == list(sp.positions) and list(js.velocity) == list(sp.velocities)
    assert list(js.effort) == list(sp.torques)
    out = measurement_pb2.RobotMeasurement()  # a driver echoing it back as joint_states: the same joints
    conv.joint_state_to_measurement(js, ORDER, out)
    assert list(out.joint_positions) == list(sp.positions)


@pytest.mark.parametrize("js, kind", [
    (JointState(name=NAMES[:5] + ["gripper"], position=[0.0] * 6), "unknown_joint"),
    (JointState(name=NAMES[:5] + NAMES[:1], position=[0.0] * 6), "duplicate"),
    (JointState(name=NAMES[:5], position=[0.0] * 5), "missing"),
    (JointState(name=NAMES, position=[0.0] * 5), "length"),
    (JointState(name=NAMES, position=[0.0] * 6, velocity=[0.0] * 3), "length"),
    (JointState(name=NAMES, position=[0.0] * 6, effort=[0.0] * 7), "length"),
    (JointState(name=NAMES, position=[0.0] * 5 + [math.nan]), "non_finite"),
    (JointState(name=NAMES, position=[0.0] * 6, velocity=[math.inf] + [0.0] * 5), "non_finite"),
])
def test_a_joint_state_wbik_cannot_use_is_refused_with_its_kind(js, kind):
    with pytest.raises(RosInputError) as err:
        conv.joint_state_to_measurement(js, ORDER, measurement_pb2.RobotMeasurement())
    assert err.value.kind == kind
    assert err.value.kind in conv.KINDS


def test_measurement_takes_the_drivers_stamp_or_the_fallback_when_it_does_not_stamp():
    js = JointState(name=NAMES, position=[0.0] * 6)
    js.header.stamp.sec, js.header.stamp.nanosec = 12, 500
    m = conv.measurement(js, ORDER, None, 3, fallback_stamp_ns=99)
    assert (m.stamp.seconds, m.stamp.nanos, m.sequence, m.HasField("imu")) == (12, 500, 3, False)
    js.header.stamp.sec = js.header.stamp.nanosec = 0
    assert conv.measurement(js, ORDER, None, 4, fallback_stamp_ns=99).stamp.nanos == 99


# -- Imu ------------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(q=unit_quats, scale=st.floats(0.01, 100), gyro=st.lists(finite, min_size=3, max_size=3),
       acc=st.lists(finite, min_size=3, max_size=3))
def test_imu_orientation_is_normalised_and_the_rates_pass_unchanged(q, scale, gyro, acc):
    imu = Imu()
    imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = (scale * v for v in q)
    imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = gyro
    imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = acc
    out = measurement_pb2.Imu()
    conv.imu_to_proto(imu, out)
    o = out.orientation
    assert [o.x, o.y, o.z, o.w] == pytest.approx(q, abs=1e-12)
    assert [out.angular_velocity.x, out.angular_velocity.y, out.angular_velocity.z] == gyro
    assert [out.linear_acceleration.x, out.linear_acceleration.y, out.linear_acceleration.z] == acc


def test_imu_quantities_marked_not_measured_are_left_unset():
    imu = Imu()
    imu.orientation_covariance[0] = -1.0  # sensor_msgs: no orientation estimate
    imu.linear_acceleration_covariance[0] = -1.0
    imu.angular_velocity.z = 0.5
    out = measurement_pb2.Imu()
    conv.imu_to_proto(imu, out)
    assert not out.HasField("orientation") and not out.HasField("linear_acceleration")
    assert out.angular_velocity.z == 0.5


@pytest.mark.parametrize("field, value, kind", [
    ("orientation", (0.0, 0.0, 0.0, 0.0), "quaternion"),
    ("orientation", (math.nan, 0.0, 0.0, 1.0), "non_finite"),
    ("angular_velocity", (0.0, math.inf, 0.0), "non_finite"),
    ("linear_acceleration", (0.0, 0.0, math.nan), "non_finite"),
])
def test_a_bad_imu_is_refused(field, value, kind):
    imu = Imu()
    imu.orientation.w = 1.0
    target = getattr(imu, field)
    for name, v in zip("xyzw", value):
        setattr(target, name, v)
    with pytest.raises(RosInputError) as err:
        conv.imu_to_proto(imu, measurement_pb2.Imu())
    assert err.value.kind == kind


# -- commands -----------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(v=st.lists(finite, min_size=6, max_size=6), seq=st.integers(1, 2**40))
def test_twist_becomes_a_base_command(v, seq):
    t = Twist()
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = v
    cmd = conv.twist_to_base_command(t, seq, 1_500_000_000)
    assert (cmd.vx, cmd.vy, cmd.wz, cmd.sequence) == (v[0], v[1], v[5], seq)
    assert (cmd.client_stamp.seconds, cmd.client_stamp.nanos, cmd.resume) == (1, 500_000_000, False)


@pytest.mark.parametrize("field, axis", [("linear", "x"), ("linear", "z"), ("angular", "y"), ("angular", "z")])
def test_a_twist_with_a_nan_anywhere_is_refused(field, axis):
    t = Twist()
    setattr(getattr(t, field), axis, math.nan)
    with pytest.raises(RosInputError) as err:
        conv.twist_to_base_command(t, 1, 0)
    assert err.value.kind == "non_finite"


def test_resume_is_a_still_base_command_with_resume():
    cmd = conv.resume_command(9, 0)
    assert (cmd.resume, cmd.vx, cmd.vy, cmd.wz, cmd.sequence) == (True, 0.0, 0.0, 0.0, 9)


def test_foot_targets_in_odom_become_one_feet_command_in_the_robots_order():
    p = PointStamped()
    p.header.frame_id = "odom"
    p.point.x, p.point.y, p.point.z = 0.25, 0.13, 0.08
    foot, xyz = conv.point_to_foot_target(p, "RR_foot", "odom")
    cmd = conv.feet_command({foot: xyz, "FL_foot": [0.2, 0.1, 0.05]}, FEET, 5, 0)
    assert [t.frame for t in cmd.feet] == ["FL_foot", "RR_foot"]
    assert [cmd.feet[1].position.x, cmd.feet[1].position.y, cmd.feet[1].position.z] == [0.25, 0.13, 0.08]
    assert list(conv.feet_command({}, FEET, 6, 0).feet) == []  # no target: every foot down
    p.header.frame_id = "base"
    with pytest.raises(RosInputError) as err:
        conv.point_to_foot_target(p, "RR_foot", "odom")
    assert err.value.kind == "frame"
    with pytest.raises(RosInputError) as err:
        conv.feet_command({"tail": [0.0, 0.0, 0.0]}, FEET, 7, 0)
    assert err.value.kind == "unknown_foot"


# -- RobotState → Odometry and /tf ----------------------------------------------------------------
def _pose(msg, p, q):
    msg.position.x, msg.position.y, msg.position.z = p
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q


@settings(max_examples=60, deadline=None)
@given(p=st.lists(finite, min_size=3, max_size=3), q=unit_quats, v=st.lists(finite, min_size=3, max_size=3),
       w=st.lists(finite, min_size=3, max_size=3))
def test_odometry_of_the_estimate_has_its_twist_in_the_base_frame(p, q, v, w):
    s = stream_pb2.RobotState(mode=stream_pb2.LOOP_MODE_CLOSED)
    _pose(s.base_estimate, p, q)
    s.base_velocity_estimate.linear.x, s.base_velocity_estimate.linear.y, s.base_velocity_estimate.linear.z = v
    s.base_velocity_estimate.angular.x, s.base_velocity_estimate.angular.y, s.base_velocity_estimate.angular.z = w
    odom = Odometry()
    assert conv.state_to_odometry(s, odom, "odom", "base") is True
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base")
    pp, oo = odom.pose.pose.position, odom.pose.pose.orientation
    assert [pp.x, pp.y, pp.z] == p and [oo.x, oo.y, oo.z, oo.w] == pytest.approx(q, abs=1e-12)
    lin = odom.twist.twist.linear
    r = conv.rotation_matrix(q)
    assert r @ [lin.x, lin.y, lin.z] == pytest.approx(v, abs=1e-9 * (1 + np.abs(v).max()))  # back in world axes
    ang = odom.twist.twist.angular
    assert [ang.x, ang.y, ang.z] == w
    assert list(odom.pose.covariance) == [0.0] * 36


@settings(max_examples=60, deadline=None)
@given(yaw=st.floats(-math.pi, math.pi), vx=finite, vy=finite, wz=finite)
def test_odometry_of_the_plan_turns_the_heading_frame_velocity_into_the_base_frame(yaw, vx, vy, wz):
    s = stream_pb2.RobotState(mode=stream_pb2.LOOP_MODE_OPEN)
    _pose(s.base, [1.0, 2.0, 0.26], _quat([0, 0, 1], yaw))
    s.base_velocity.x, s.base_velocity.y, s.base_velocity.z = vx, vy, wz
    odom = Odometry()
    assert conv.state_to_odometry(s, odom, "odom", "trunk") is False
    lin, ang = odom.twist.twist.linear, odom.twist.twist.angular
    # a flat base: its frame is the heading frame
    assert [lin.x, lin.y, lin.z] == pytest.approx([vx, vy, 0.0], abs=1e-9 * (1 + abs(vx) + abs(vy)))
    assert [ang.x, ang.y, ang.z] == pytest.approx([0.0, 0.0, wz], abs=1e-9 * (1 + abs(wz)))
    cov = np.array(odom.pose.covariance).reshape(6, 6)
    assert (np.diag(cov) == -1.0).all() and (cov - np.diag(np.diag(cov)) == 0).all()


def test_a_tilted_plan_keeps_its_velocity_horizontal_in_the_world():
    q = np.array(_quat([0, 0, 1], 0.7))
    tilt = np.array(_quat([0, 1, 0], 0.2))  # pitched 0.2 rad after the heading
    x1, y1, z1, w1 = q
    x2, y2, z2, w2 = tilt
    qt = [w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
          w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2]
    s = stream_pb2.RobotState()
    _pose(s.base, [0.0, 0.0, 0.26], qt)
    s.base_velocity.x = 0.5
    odom = Odometry()
    conv.state_to_odometry(s, odom, "odom", "base")
    lin = odom.twist.twist.linear
    v_world = conv.rotation_matrix(qt) @ [lin.x, lin.y, lin.z]
    assert v_world == pytest.approx([0.5 * math.cos(0.7), 0.5 * math.sin(0.7), 0.0], abs=1e-12)


def test_the_transform_of_an_odometry_is_odom_to_base():
    s = stream_pb2.RobotState()
    _pose(s.base, [0.3, -0.1, 0.27], _quat([0, 0, 1], 0.4))
    s.stamp.FromNanoseconds(5_000_000_007)
    odom, t = Odometry(), TransformStamped()
    conv.state_to_odometry(s, odom, "odom", "base")
    conv.odometry_to_transform(odom, t)
    assert (t.header.frame_id, t.child_frame_id, t.header.stamp.sec, t.header.stamp.nanosec) == ("odom", "base", 5, 7)
    assert [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z] == [0.3, -0.1, 0.27]
    assert t.transform.rotation.w == pytest.approx(math.cos(0.2))


# -- the loop's diagnostic ----------------------------------------------------------------------
def test_the_loop_diagnostic_is_an_error_with_the_reason_once_fallen():
    assert conv.loop_status(None)[0] == conv.STALE
    s = stream_pb2.RobotState(mode=stream_pb2.LOOP_MODE_CLOSED, gait="trot")
    level, message, values = conv.loop_status(s)
    assert (level, message, dict(values)["mode"]) == (conv.OK, "closed loop", "closed")
    s.mode, s.fall_reason = stream_pb2.LOOP_MODE_FALLEN, "roll 0.93 rad beyond 0.8"
    level, message, values = conv.loop_status(s)
    assert level == conv.ERROR and "roll 0.93 rad beyond 0.8" in message and "resume" in message
    assert dict(values)["fall reason"] == "roll 0.93 rad beyond 0.8"
