"""ROS 2 messages ⇄ wbik's protobuf messages, as plain functions.

Each function reads a ROS 2 message by its fields (``sensor_msgs/msg/JointState``, ``sensor_msgs/msg/Imu``,
``geometry_msgs/msg/Twist``, ``geometry_msgs/msg/PointStamped``) and returns a ``wbik.v1`` message, or fills
a ROS 2 message it is given from a ``wbik.v1`` one (``JointState``, ``nav_msgs/msg/Odometry``,
``geometry_msgs/msg/TransformStamped``). None of them imports rclpy: the node passes the messages in.

Input that wbik cannot use raises :class:`RosInputError` with a ``kind`` (:data:`KINDS`) and a one-line
message; the node counts it per topic and kind, logs it and goes on.

Frames and conventions (REP 103 / 105): wbik's ``world`` is the node's ``odom`` frame (z up); the base
frame is the robot's root link (``RobotInfo.base_frame``, the URDF's root); quaternions are x y z w on both
sides. An ``Imu`` is taken as measured in the base frame (wbik's ``RobotMeasurement.imu``: orientation
world ← base, angular velocity and specific force in base axes); a covariance whose first element is −1
marks that quantity as not measured (sensor_msgs' convention).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from wbik.v1 import measurement_pb2, stream_pb2

KINDS = ("non_finite", "unknown_joint", "duplicate", "missing", "length", "quaternion", "unknown_foot", "frame")
QUAT_MIN_NORM = 1e-6
# Odometry: a pose covariance with −1 on its diagonal says "this is the plan, not an estimate" (open loop)
PLAN_COVARIANCE = tuple(-1.0 if i % 7 == 0 else 0.0 for i in range(36))
ESTIMATE_COVARIANCE = (0.0,) * 36  # closed loop: the estimate; its covariance is not given (all zero)


class RosInputError(ValueError):
    """A ROS 2 message wbik cannot use: ``kind`` (one of :data:`KINDS`) and a message naming the field."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind

    def __str__(self) -> str:
        return f"{self.kind}: {self.args[0]}"


# -- small pieces ---------------------------------------------------------------------------------
def _finite(values: Sequence[float], field: str) -> list[float]:
    out = [float(v) for v in values]
    if not all(map(math.isfinite, out)):
        raise RosInputError("non_finite", f"{field} has a NaN or infinite value")
    return out


def stamp_ns(stamp) -> int:
    """Nanoseconds of a ``builtin_interfaces/msg/Time`` (or a protobuf Timestamp)."""
    if hasattr(stamp, "nanosec"):
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return int(stamp.seconds) * 1_000_000_000 + int(stamp.nanos)


def set_ros_stamp(out, ns: int) -> None:
    """Fill a ``builtin_interfaces/msg/Time`` with ``ns`` nanoseconds (≥ 0)."""
    ns = max(int(ns), 0)
    out.sec, out.nanosec = divmod(ns, 1_000_000_000)


def rotation_matrix(q_xyzw: Sequence[float]) -> np.ndarray:
    """The rotation of a unit quaternion (x y z w), as a 3×3 matrix."""
    x, y, z, w = (float(v) for v in q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def yaw_of(q_xyzw: Sequence[float]) -> float:
    """The heading (rotation about world z) of a quaternion x y z w."""
    x, y, z, w = (float(v) for v in q_xyzw)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _unit_quaternion(q, field: str) -> list[float]:
    a = _finite((q.x, q.y, q.z, q.w), field)
    n = math.sqrt(sum(v * v for v in a))
    if n < QUAT_MIN_NORM:
        raise RosInputError("quaternion", f"{field} has norm {n:.3g}, not a rotation")
    return [v / n for v in a]


# -- in: commands ---------------------------------------------------------------------------------
def twist_to_base_command(twist, sequence: int, stamp_ns_: int) -> stream_pb2.BaseCommand:
    """``geometry_msgs/msg/Twist`` (base frame: x forward, y left) → BaseCommand (vx = linear.x, vy =
    linear.y, wz = angular.z). linear.z, angular.x and angular.y have no meaning for a walking base and
    are ignored, but every one of the six must be finite. The service clamps and times out the command
    as it does any BaseCommand."""
    lin = _finite((twist.linear.x, twist.linear.y, twist.linear.z), "linear")
    ang = _finite((twist.angular.x, twist.angular.y, twist.angular.z), "angular")
    cmd = stream_pb2.BaseCommand(sequence=int(sequence), vx=lin[0], vy=lin[1], wz=ang[2])
    cmd.client_stamp.FromNanoseconds(int(stamp_ns_))
    return cmd


def resume_command(sequence: int, stamp_ns_: int) -> stream_pb2.BaseCommand:
    """The BaseCommand that ends a fall (RobotState mode FALLEN): zero velocity, ``resume``."""
    cmd = stream_pb2.BaseCommand(sequence=int(sequence), resume=True)
    cmd.client_stamp.FromNanoseconds(int(stamp_ns_))
    return cmd


def point_to_foot_target(point_stamped, foot: str, odom_frame: str) -> tuple[str, list[float]]:
    """``geometry_msgs/msg/PointStamped`` on a foot's target topic → (foot, [x, y, z]) in wbik's world.

    The point must be in ``odom_frame`` (``header.frame_id`` equal to it, or empty): wbik holds no TF
    tree to transform it with."""
    frame = point_stamped.header.frame_id
    if frame not in ("", odom_frame):
        raise RosInputError("frame", f"header.frame_id {frame!r}: foot targets are taken in {odom_frame!r} only")
    p = point_stamped.point
    return foot, _finite((p.x, p.y, p.z), "point")


def feet_command(targets: dict[str, Sequence[float]], feet: Sequence[str], sequence: int,
                 stamp_ns_: int) -> stream_pb2.FeetCommand:
    """FeetCommand holding ``targets`` (foot → world position) in the robot's order of ``feet``; an
    empty ``targets`` puts every foot back down."""
    unknown = [f for f in targets if f not in feet]
    if unknown:
        raise RosInputError("unknown_foot", f"{unknown[0]!r} is not a foot of the robot; feet are {list(feet)}")
    cmd = stream_pb2.FeetCommand(sequence=int(sequence))
    cmd.client_stamp.FromNanoseconds(int(stamp_ns_))
    for foot in feet:
        if foot in targets:
            x, y, z = _finite(targets[foot], f"{foot} target")
            t = cmd.feet.add(frame=foot)
            t.position.x, t.position.y, t.position.z = x, y, z
    return cmd


# -- in: what the robot measures -----------------------------------------------------------------
class JointOrder:
    """The robot's joints, in the service's order, with the index of each name."""

    def __init__(self, names: Sequence[str]):
        self.names = list(names)
        self.index = {n: i for i, n in enumerate(self.names)}
        if len(self.index) != len(self.names):
            raise ValueError("the robot names a joint twice")

    def arrange(self, names: Sequence[str]) -> np.ndarray:
        """Indices into the robot's order of ``names``: every joint of the robot, each once, no other."""
        order = np.empty(len(names), dtype=int)
        seen: set[int] = set()
        for i, name in enumerate(names):
            k = self.index.get(name)
            if k is None:
                raise RosInputError("unknown_joint", f"name[{i}] = {name!r} is not a joint of the robot")
            if k in seen:
                raise RosInputError("duplicate", f"name[{i}] = {name!r} is given twice")
            seen.add(k)
            order[i] = k
        if len(seen) != len(self.names):
            missing = [n for n in self.names if self.index[n] not in seen]
            raise RosInputError("missing", f"name lacks {missing}")
        return order


def joint_state_to_measurement(js, joints: JointOrder, out: measurement_pb2.RobotMeasurement) -> None:
    """``sensor_msgs/msg/JointState`` (by name, any order) → the joint fields of ``out`` in the robot's
    order: positions (required), velocities and efforts (each empty or one per name; efforts become
    ``joint_torques``). Every joint of the robot must be named once, and no other joint."""
    names = list(js.name)
    n = len(names)
    if len(js.position) != n:
        raise RosInputError("length", f"{len(js.position)} positions for {n} names")
    for field, values in (("velocity", js.velocity), ("effort", js.effort)):
        if len(values) not in (0, n):
            raise RosInputError("length", f"{len(values)} {field} values for {n} names")
    order = joints.arrange(names)

    def arranged(values, field: str) -> list[float]:
        a = np.empty(len(joints.names))
        a[order] = _finite(values, field)
        return a.tolist()

    positions = arranged(js.position, "position")
    velocities = arranged(js.velocity, "velocity") if len(js.velocity) else []
    efforts = arranged(js.effort, "effort") if len(js.effort) else []
    del out.joint_names[:], out.joint_positions[:], out.joint_velocities[:], out.joint_torques[:]
    out.joint_names.extend(joints.names)
    out.joint_positions.extend(positions)
    out.joint_velocities.extend(velocities)
    out.joint_torques.extend(efforts)


def imu_to_proto(imu, out: measurement_pb2.Imu) -> None:
    """``sensor_msgs/msg/Imu`` (in the base frame) → wbik's Imu. A quantity whose covariance starts
    with −1 is not measured and left unset (an unset orientation is all zero)."""
    out.Clear()
    if imu.orientation_covariance[0] != -1.0:
        x, y, z, w = _unit_quaternion(imu.orientation, "orientation")
        out.orientation.x, out.orientation.y, out.orientation.z, out.orientation.w = x, y, z, w
    if imu.angular_velocity_covariance[0] != -1.0:
        g = imu.angular_velocity
        out.angular_velocity.x, out.angular_velocity.y, out.angular_velocity.z = _finite((g.x, g.y, g.z),
                                                                                        "angular_velocity")
    if imu.linear_acceleration_covariance[0] != -1.0:
        a = imu.linear_acceleration
        out.linear_acceleration.x, out.linear_acceleration.y, out.linear_acceleration.z = _finite(
            (a.x, a.y, a.z), "linear_acceleration")


def measurement(js, joints: JointOrder, imu: measurement_pb2.Imu | None, sequence: int,
                fallback_stamp_ns: int) -> measurement_pb2.RobotMeasurement:
    """One RobotMeasurement: the joints of ``js``, the IMU ``imu`` (already converted; None: none), the
    stamp of ``js``'s header (``fallback_stamp_ns`` when it is zero: a driver that does not stamp)."""
    out = measurement_pb2.RobotMeasurement(sequence=int(sequence))
    joint_state_to_measurement(js, joints, out)
    ns = stamp_ns(js.header.stamp)
    out.stamp.FromNanoseconds(ns if ns > 0 else int(fallback_stamp_ns))
    if imu is not None:
        out.imu.CopyFrom(imu)
    return out


# -- out: setpoints and state ---------------------------------------------------------------------
def setpoints_to_joint_state(sp: stream_pb2.JointSetpoints, out) -> None:
    """JointSetpoints → ``sensor_msgs/msg/JointState``: ``header.stamp`` = the setpoints' stamp (when the
    service's tick finished), name, position, velocity, and effort = the feedforward torque (empty in
    open loop). The suggested gains kp and kd have no field in JointState and are left out."""
    set_ros_stamp(out.header.stamp, stamp_ns(sp.stamp))
    out.name = list(sp.joint_names)
    out.position = list(sp.positions)
    out.velocity = list(sp.velocities)
    out.effort = list(sp.torques)


def base_of(state: stream_pb2.RobotState) -> tuple[bool, list[float], list[float], list[float], list[float]]:
    """(estimated?, position, orientation xyzw, linear velocity, angular velocity) of the base, the last
    two in base axes: the estimate when the state has one (closed loop, or fallen), else the plan."""
    if state.HasField("base_estimate"):
        pose, tw = state.base_estimate, state.base_velocity_estimate
        q = _quat_or_identity(pose.orientation)
        rt = rotation_matrix(q).T
        v_world = np.array([tw.linear.x, tw.linear.y, tw.linear.z])
        lin = (rt @ v_world).tolist()
        ang = [tw.angular.x, tw.angular.y, tw.angular.z]
        return True, [pose.position.x, pose.position.y, pose.position.z], q, lin, ang
    pose, v = state.base, state.base_velocity   # base_velocity: heading frame, x = vx, y = vy, z = yaw rate
    q = _quat_or_identity(pose.orientation)
    r = rotation_matrix(q)
    yaw = yaw_of(q)
    c, s = math.cos(yaw), math.sin(yaw)
    v_world = np.array([c * v.x - s * v.y, s * v.x + c * v.y, 0.0])
    lin = (r.T @ v_world).tolist()
    ang = (r.T @ np.array([0.0, 0.0, v.z])).tolist()
    return False, [pose.position.x, pose.position.y, pose.position.z], q, lin, ang


def _quat_or_identity(q) -> list[float]:
    a = [q.x, q.y, q.z, q.w]
    n = math.sqrt(sum(v * v for v in a))
    return [0.0, 0.0, 0.0, 1.0] if not n > QUAT_MIN_NORM else [v / n for v in a]


def state_to_odometry(state: stream_pb2.RobotState, out, odom_frame: str, base_frame: str) -> bool:
    """RobotState → ``nav_msgs/msg/Odometry`` (``header.frame_id`` = ``odom_frame``, ``child_frame_id`` =
    ``base_frame``; the twist in the child frame, REP 105). The pose is the estimate in closed loop
    (covariance all zero: not given) and the plan in open loop (covariance diagonal −1: not a
    measurement). Returns whether it is the estimate."""
    estimated, p, q, lin, ang = base_of(state)
    set_ros_stamp(out.header.stamp, stamp_ns(state.stamp))
    out.header.frame_id = odom_frame
    out.child_frame_id = base_frame
    pos, ori = out.pose.pose.position, out.pose.pose.orientation
    pos.x, pos.y, pos.z = p
    ori.x, ori.y, ori.z, ori.w = q
    tl, ta = out.twist.twist.linear, out.twist.twist.angular
    tl.x, tl.y, tl.z = lin
    ta.x, ta.y, ta.z = ang
    cov = ESTIMATE_COVARIANCE if estimated else PLAN_COVARIANCE
    out.pose.covariance = list(cov)
    out.twist.covariance = list(cov)
    return estimated


def odometry_to_transform(odom, out) -> None:
    """``nav_msgs/msg/Odometry`` → ``geometry_msgs/msg/TransformStamped`` odom → base (for ``tf``)."""
    out.header.stamp = odom.header.stamp
    out.header.frame_id = odom.header.frame_id
    out.child_frame_id = odom.child_frame_id
    p, o = odom.pose.pose.position, odom.pose.pose.orientation
    out.transform.translation.x, out.transform.translation.y, out.transform.translation.z = p.x, p.y, p.z
    out.transform.rotation.x, out.transform.rotation.y = o.x, o.y
    out.transform.rotation.z, out.transform.rotation.w = o.z, o.w


# -- diagnostics ----------------------------------------------------------------------------------
OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/msg/DiagnosticStatus levels

MODE_NAMES = {stream_pb2.LOOP_MODE_UNSPECIFIED: "unknown", stream_pb2.LOOP_MODE_OPEN: "open",
              stream_pb2.LOOP_MODE_CLOSED: "closed", stream_pb2.LOOP_MODE_FALLEN: "fallen"}


def loop_status(state: stream_pb2.RobotState | None) -> tuple[int, str, list[tuple[str, str]]]:
    """The walking loop's diagnostic (level, message, key/values) from its newest RobotState: OK while it
    runs (open or closed loop), ERROR once the robot has fallen (the message is ``fall_reason``; a
    ``resume`` service call ends it), STALE when no state has come."""
    if state is None:
        return STALE, "no RobotState from the walking stream yet", []
    mode = MODE_NAMES.get(state.mode, str(state.mode))
    m = state.measurement
    values = [("mode", mode), ("gait", state.gait), ("tick", str(state.tick)),
              ("missed ticks", str(state.timing.missed_total)), ("command timed out", str(state.command_timed_out)),
              ("rejected commands", str(state.rejected_commands)), ("last command error", state.last_error),
              ("measurements received", str(m.received)), ("measurements rejected", str(m.rejected)),
              ("last measurement error", m.last_error), ("tick faults", str(state.tick_faults)),
              ("fall reason", state.fall_reason)]
    if state.mode == stream_pb2.LOOP_MODE_FALLEN:
        return ERROR, f"fallen: {state.fall_reason or 'no reason given'} (call the resume service to stand again)", \
            values
    if state.tick_faults or state.ik_failed:
        return WARN, f"{mode} loop; {state.last_fault or state.ik_message}", values
    return OK, f"{mode} loop", values
