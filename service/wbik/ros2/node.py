"""The bridge between one wbik namespace on Zenoh and a ROS 2 node: :class:`RosBridge`.

Zenoh → ROS 2 (on Zenoh's threads, published at once): every JointSetpoints of ``wbik/<ns>/joints`` as a
``JointState`` on ``joint_commands`` (and on ``joint_states`` with ``publish_joint_states``); the
RobotState of ``wbik/<ns>/state`` as ``odom`` (and ``/tf`` where tf2_msgs is importable) at
``odom_rate``, and once a second in ``/diagnostics``.

ROS 2 → Zenoh (on the executor's thread): ``cmd_vel`` → ``cmd/base``; ``feet/<foot>/target`` →
``cmd/feet`` (every foot with a target younger than ``feet_timeout``); ``joint_states`` with the newest
``imu`` → ``measured``; the ``resume`` service → a BaseCommand with ``resume``.

A ROS message wbik cannot use (a NaN, an unknown or missing joint, lengths that disagree, a foot target
in another frame, a quaternion of norm 0) is refused: counted per topic and kind, logged (at most once
a second per topic), reported in ``/diagnostics``; the node goes on. Anything else that raises in a
callback is a bug: it is kept in :attr:`RosBridge.error` and the command stops with exit code 1.

The node subscribes the service's Zenoh keys only while something on the ROS side listens (a subscriber
of ``joint_commands``/``joint_states``, of ``odom``/``/tf``/``/diagnostics``): an idle ROS graph leaves
the walking stream idle too.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import zenoh

from wbik.v1 import info_pb2, measurement_pb2, stream_pb2

from wbik_client import protocol as keyexprs

from . import conversions as conv, topics
from .conversions import RosInputError
from .options import BridgeOptions
from .qos import PROFILES

log = logging.getLogger("wbik.ros2")

INTEREST_PERIOD_S = 0.2   # how often the node looks whether the ROS side listens
DIAGNOSTICS_PERIOD_S = 1.0


@dataclass
class InputCount:
    """What one ROS input brought: messages forwarded, refused (per kind), the last refusal."""
    forwarded: int = 0
    refused: int = 0
    kinds: dict[str, int] = field(default_factory=dict)
    last_error: str = ""
    last_logged: float = -1e9


class RosBridge:
    """One wbik namespace (``info``: its RobotInfo) on the ROS 2 node ``node``, over the Zenoh ``session``."""

    def __init__(self, node, session: zenoh.Session, namespace: str, info: info_pb2.RobotInfo,
                 urdf: str | None, options: BridgeOptions | None = None):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped, Twist, TwistStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        self.node = node
        self.options = options or BridgeOptions()
        self.namespace = keyexprs.check_robot_name(namespace)
        self.joints = conv.JointOrder([j.name for j in info.joints])
        self.feet = [f.frame for f in info.feet]
        self.base_frame = info.base_frame or "base"
        self.error: BaseException | None = None
        self.failed = threading.Event()
        self.counts: dict[str, InputCount] = {}
        self.setpoints_forwarded = 0
        self.odom_published = 0
        self._lock = threading.Lock()
        self._JointState, self._Odometry, self._DiagnosticArray = JointState, Odometry, DiagnosticArray
        self._session = session
        # one sequence per key (cmd/base, cmd/feet, measured: the service counts a gap in one as lost messages),
        # from the wall clock in µs, so that a restarted node goes on above the sequences of the one before
        start = time.time_ns() // 1000
        self._sequences = {"base": start, "feet": start, "measured": start}
        self._imu: tuple[float, measurement_pb2.Imu] | None = None
        self._feet_targets: dict[str, tuple[float, list[float]]] = {}
        self._state_payload: bytes | None = None
        self._next_odom = 0.0
        self._odom_period = 1.0 / self.options.odom_rate if self.options.odom_rate > 0 else 0.0

        # -- Zenoh: what goes to the service, and (on demand) what comes from it
        self._pub_base = session.declare_publisher(keyexprs.cmd_base(self.namespace))
        self._pub_feet = session.declare_publisher(keyexprs.cmd_feet(self.namespace))
        self._pub_measured = session.declare_publisher(keyexprs.measured(self.namespace))
        self._sub_joints = None
        self._sub_state = None

        # -- ROS 2: publishers
        self.pub_joint_commands = node.create_publisher(JointState, topics.JOINT_COMMANDS.name,
                                                        PROFILES[topics.JOINT_COMMANDS.qos])
        self.pub_joint_states = (node.create_publisher(JointState, topics.JOINT_STATES_OUT.name,
                                                       PROFILES[topics.JOINT_STATES_OUT.qos])
                                 if self.options.publish_joint_states else None)
        self.pub_odom = node.create_publisher(Odometry, topics.ODOM.name, PROFILES[topics.ODOM.qos])
        self.pub_diagnostics = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name,
                                                     PROFILES[topics.DIAGNOSTICS.qos])
        self.pub_tf, self._tf_types = self._tf_publisher(node)
        self.pub_description = node.create_publisher(String, topics.ROBOT_DESCRIPTION.name,
                                                     PROFILES[topics.ROBOT_DESCRIPTION.qos])
        self.description_published = urdf is not None
        if urdf is not None:
            self.pub_description.publish(String(data=urdf))

        # -- ROS 2: subscriptions and the service
        twist_type = TwistStamped if self.options.twist_stamped else Twist
        node.create_subscription(twist_type, topics.CMD_VEL.name, self._guarded("cmd_vel", self._on_cmd_vel),
                                 PROFILES[topics.CMD_VEL.qos])
        for foot in self.feet:
            name = topics.foot_target(foot)
            node.create_subscription(PointStamped, name, self._guarded(name, self._foot_callback(foot)),
                                     PROFILES[topics.FOOT_TARGET.qos])
        if not self.options.publish_joint_states:
            node.create_subscription(JointState, topics.JOINT_STATES_IN.name,
                                     self._guarded("joint_states", self._on_joint_states),
                                     PROFILES[topics.JOINT_STATES_IN.qos])
        node.create_subscription(Imu, topics.IMU.name, self._guarded("imu", self._on_imu), PROFILES[topics.IMU.qos])
        self.resume_service = node.create_service(Trigger, topics.RESUME.name, self._on_resume)
        node.create_timer(INTEREST_PERIOD_S, self._callback_of(self._sync_interest))
        node.create_timer(DIAGNOSTICS_PERIOD_S, self._callback_of(self._publish_diagnostics))
        self._sync_interest()

    @staticmethod
    def _tf_publisher(node):
        """A ``/tf`` publisher, or None where tf2_msgs is not installed (the PyPI wheels lack it)."""
        try:
            from geometry_msgs.msg import TransformStamped
            from tf2_msgs.msg import TFMessage
        except ImportError:
            return None, None
        return node.create_publisher(TFMessage, topics.TF.name, PROFILES[topics.TF.qos]), (TFMessage, TransformStamped)

    # -- failure: a bug in a callback stops the node (never swallowed) -------------------------------
    def _fail(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = exc
            log.error("wbik ros2: a callback failed", exc_info=exc)
        self.failed.set()

    def _callback_of(self, fn):
        def run(*a):
            try:
                return fn(*a)
            except Exception as exc:
                self._fail(exc)
        return run

    def _guarded(self, topic: str, fn):
        """A ROS callback: RosInputError refuses the message (counted, logged), anything else is a bug."""
        count = self.counts.setdefault(topic, InputCount())

        def run(msg) -> None:
            try:
                fn(msg)
            except RosInputError as err:
                self._refuse(topic, count, err)
                return
            except Exception as exc:
                self._fail(exc)
                return
            with self._lock:
                count.forwarded += 1
        return run

    def _refuse(self, topic: str, count: InputCount, err: RosInputError) -> None:
        with self._lock:
            count.refused += 1
            count.kinds[err.kind] = count.kinds.get(err.kind, 0) + 1
            count.last_error = str(err)
            now = time.monotonic()
            due = now - count.last_logged >= 1.0
            if due:
                count.last_logged = now
        if due:
            log.warning("refused a message on %s (%d so far): %s", topic, count.refused, err)

    def _next_sequence(self, key: str) -> int:
        self._sequences[key] += 1
        return self._sequences[key]

    # -- ROS 2 → Zenoh -----------------------------------------------------------------------------
    def _on_cmd_vel(self, msg) -> None:
        twist = msg.twist if self.options.twist_stamped else msg
        cmd = conv.twist_to_base_command(twist, self._next_sequence("base"), time.time_ns())
        self._pub_base.put(cmd.SerializeToString())

    def _foot_callback(self, foot: str):
        def on_target(msg) -> None:
            _, xyz = conv.point_to_foot_target(msg, foot, self.options.odom_frame)
            now = time.monotonic()
            self._feet_targets[foot] = (now, xyz)
            fresh = {f: p for f, (t, p) in self._feet_targets.items() if now - t <= self.options.feet_timeout}
            cmd = conv.feet_command(fresh, self.feet, self._next_sequence("feet"), time.time_ns())
            self._pub_feet.put(cmd.SerializeToString())
        return on_target

    def _on_imu(self, msg) -> None:
        imu = measurement_pb2.Imu()
        conv.imu_to_proto(msg, imu)
        self._imu = (time.monotonic(), imu)

    def _on_joint_states(self, msg) -> None:
        imu = None
        if self._imu is not None and time.monotonic() - self._imu[0] <= self.options.imu_timeout:
            imu = self._imu[1]
        m = conv.measurement(msg, self.joints, imu, self._next_sequence("measured"), time.time_ns())
        self._pub_measured.put(m.SerializeToString())

    def _on_resume(self, request, response):
        try:
            self._pub_base.put(conv.resume_command(self._next_sequence("base"), time.time_ns()).SerializeToString())
            response.success = True
            response.message = "resume sent: the robot stands again where it is once the loop takes it"
        except Exception as exc:
            self._fail(exc)
            response.success = False
            response.message = f"resume failed: {exc}"
        return response

    # -- Zenoh → ROS 2 -----------------------------------------------------------------------------
    def _on_setpoints(self, sample: zenoh.Sample) -> None:
        try:
            sp = stream_pb2.JointSetpoints.FromString(sample.payload.to_bytes())
            js = self._JointState()
            conv.setpoints_to_joint_state(sp, js)
            self.pub_joint_commands.publish(js)
            if self.pub_joint_states is not None:
                self.pub_joint_states.publish(js)
            self.setpoints_forwarded += 1
        except Exception as exc:
            self._fail(exc)

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            payload = sample.payload.to_bytes()
            self._state_payload = payload
            now = time.monotonic()
            if now < self._next_odom:
                return
            self._next_odom = max(self._next_odom + self._odom_period, now) if self._odom_period else now
            state = stream_pb2.RobotState.FromString(payload)
            odom = self._Odometry()
            conv.state_to_odometry(state, odom, self.options.odom_frame, self.base_frame)
            self.pub_odom.publish(odom)
            if self.pub_tf is not None:
                tf_message, transform = self._tf_types
                t = transform()
                conv.odometry_to_transform(odom, t)
                self.pub_tf.publish(tf_message(transforms=[t]))
            self.odom_published += 1
        except Exception as exc:
            self._fail(exc)

    # -- interest: subscribe the service's keys only while the ROS side listens ---------------------
    def _sync_interest(self) -> None:
        want_joints = self.pub_joint_commands.get_subscription_count() > 0 or (
            self.pub_joint_states is not None and self.pub_joint_states.get_subscription_count() > 0)
        want_state = (self.pub_odom.get_subscription_count() > 0 or self.pub_diagnostics.get_subscription_count() > 0
                      or (self.pub_tf is not None and self.pub_tf.get_subscription_count() > 0))
        if want_joints and self._sub_joints is None:
            self._sub_joints = self._session.declare_subscriber(keyexprs.joints(self.namespace), self._on_setpoints)
        elif not want_joints and self._sub_joints is not None:
            self._sub_joints.undeclare()
            self._sub_joints = None
        if want_state and self._sub_state is None:
            self._sub_state = self._session.declare_subscriber(keyexprs.state(self.namespace), self._on_state)
        elif not want_state and self._sub_state is not None:
            self._sub_state.undeclare()
            self._sub_state = None
            self._state_payload = None

    # -- diagnostics -------------------------------------------------------------------------------
    def latest_state(self) -> stream_pb2.RobotState | None:
        payload = self._state_payload
        return None if payload is None else stream_pb2.RobotState.FromString(payload)

    def _publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        arr = self._DiagnosticArray()
        conv.set_ros_stamp(arr.header.stamp, time.time_ns())
        hardware_id = f"wbik/{self.namespace}"
        level, message, values = conv.loop_status(self.latest_state())
        arr.status.append(DiagnosticStatus(level=bytes([level]), name=f"wbik: {self.namespace} walking loop",
                                           message=message, hardware_id=hardware_id,
                                           values=[KeyValue(key=k, value=v) for k, v in values]))
        level, message, values = self.input_status()
        arr.status.append(DiagnosticStatus(level=bytes([level]), name=f"wbik: {self.namespace} ROS 2 inputs",
                                           message=message, hardware_id=hardware_id,
                                           values=[KeyValue(key=k, value=v) for k, v in values]))
        self.pub_diagnostics.publish(arr)

    def input_status(self) -> tuple[int, str, list[tuple[str, str]]]:
        """(level, message, key/values) of the ROS inputs: forwarded and refused per topic, and why."""
        values: list[tuple[str, str]] = [("setpoints forwarded", str(self.setpoints_forwarded))]
        refused = 0
        last = ""
        with self._lock:
            for topic, c in sorted(self.counts.items()):
                values.append((f"{topic} forwarded", str(c.forwarded)))
                values.append((f"{topic} refused", str(c.refused)))
                for kind, k in sorted(c.kinds.items()):
                    values.append((f"{topic} refused {kind}", str(k)))
                if c.refused:
                    values.append((f"{topic} last error", c.last_error))
                    last = f"{topic}: {c.last_error}"
                refused += c.refused
        if refused:
            return conv.WARN, f"{refused} ROS messages refused; last {last}", values
        return conv.OK, "every ROS message forwarded", values

    # -- the end -----------------------------------------------------------------------------------
    def close(self) -> None:
        for sub in (self._sub_joints, self._sub_state):
            if sub is not None:
                try:
                    sub.undeclare()
                except Exception:  # the session may be closing already
                    pass
        self._sub_joints = self._sub_state = None
