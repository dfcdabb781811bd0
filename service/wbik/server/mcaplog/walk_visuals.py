"""The walking stream as two robots in Foxglove: the plan and the measured robot, on ``/tf`` and ``/joint_states``.

Part of the log writer's :class:`~.visuals.VisualChannels` (off the control loop: the stream only
logs its messages; the writer process derives these from them). Three channels of the stream's
log feed it, all under ``/wbik/<ns>``: ``joints`` (JointSetpoints), ``state`` (RobotState) and
``measured`` (RobotMeasurement). For a state due in the rate window (``rate`` updates per second
of log time, on a fixed grid of slots so that the mean rate is ``rate`` whenever the stream ticks
faster; 0: every state), at the state's log time t:

* the **plan**, frames prefixed ``plan/``: ``world → plan/<root link>`` from ``RobotState.base``
  (the base pose target) and the links by forward kinematics (pinocchio) of the joint positions of
  the newest setpoints logged at or before t (the same tick's: the stream logs them just before
  its state);
* the **measured robot**, frames prefixed ``measured/``, in closed loop only (``RobotState.mode``
  CLOSED with a ``base_estimate``): ``world → measured/<root link>`` from ``RobotState.base_estimate``
  and the links from the joint positions of the newest measurement logged at or before t (of
  the last 16 the writer received: the stream logs a measurement when it arrives, so the one its
  tick used, or one received during the tick).

Each update is one ``/tf`` message (``foxglove.FrameTransforms``) holding both robots' transforms
``T = (⁰T_parent)⁻¹ · ⁰T_child`` (the root's parent is ``world``), and one ``/joint_states``
message (``foxglove.JointStates``) holding both robots' joints, named ``plan/<joint>`` (position,
the setpoint's velocity, the feedforward torque as effort when sent) and ``measured/<joint>``
(position, and the measured velocity and torque when measured). In Foxglove's 3D panel, a URDF
layer from the topic ``/robot_description`` with frame prefix ``plan/`` draws the plan, another
with ``measured/`` the measured robot (docs/foxglove-layout.json has both). Open loop: the plan
alone. With them, ``/wbik/<ns>/walk/targets`` (``foxglove.SceneUpdate``, frame ``world``): a sphere
at each foot's target (``FootState.target``), green in stance, orange in swing.
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointState_pb2 import JointState
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.timestamp_pb2 import Timestamp

from wbik.core import Robot
from wbik.v1 import common_pb2, measurement_pb2, stream_pb2

PLAN = "plan/"
MEASURED = "measured/"
DEFAULT_RATE = 50.0  # Hz of log time
WALK_CLASSES = (stream_pb2.JointSetpoints, stream_pb2.RobotState, measurement_pb2.RobotMeasurement)
_RECENT = 16  # measurements kept on the writer thread to pick the newest at or before a state

#: (state bytes, setpoint bytes or None, measurement bytes or None): one update, handed to the visuals thread
WalkItem = tuple[bytes, bytes | None, bytes | None]


_STANCE = {"r": 0.15, "g": 0.8, "b": 0.3, "a": 0.9}
_SWING = {"r": 1.0, "g": 0.55, "b": 0.1, "a": 0.9}


def _targets(state: stream_pb2.RobotState, stamp: Timestamp) -> bytes:
    """The feet's targets of one state as one SceneUpdate entity of spheres (world frame)."""
    update = SceneUpdate()
    e = update.entities.add(id="walk/targets", frame_id="world")
    e.timestamp.CopyFrom(stamp)
    for f in state.feet:
        s = e.spheres.add()
        s.pose.position.x, s.pose.position.y, s.pose.position.z = f.target.x, f.target.y, f.target.z
        s.pose.orientation.w = 1.0
        s.size.x = s.size.y = s.size.z = 0.035
        for k, v in (_STANCE if f.contact else _SWING).items():
            setattr(s.color, k, v)
    return update.SerializeToString()


def _position(v: common_pb2.Vec3) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _quat_xyzw(q: common_pb2.Quaternion) -> np.ndarray:
    """The unit quaternion (x, y, z, w); all zero (unset) is the identity."""
    a = np.array([q.x, q.y, q.z, q.w])
    n = float(np.linalg.norm(a))
    return a / n if n > 1e-9 else np.array([0.0, 0.0, 0.0, 1.0])


class WalkVisuals:
    """The plan and the measured robot from the stream's messages; see the module docstring.

    :meth:`offer` runs on the writer thread (no decoding: it keeps the latest setpoints and recent
    measurements as bytes and returns a :data:`WalkItem` when a state is due); :meth:`derive` runs
    on the visuals thread and logs through ``log(topic, class, bytes, log_time_ns)``.
    """

    def __init__(self, robot: Robot, tf_encoder: Callable[[str], Any], prefix: str, log: Callable[..., Any],
                 rate: float = DEFAULT_RATE, topic_tf: str = "/tf", topic_joints: str = "/joint_states"):
        if not (np.isfinite(rate) and rate >= 0):
            raise ValueError(f"walking visual rate must be >= 0 Hz, got {rate!r}")
        self.robot = robot
        self.rate = float(rate)
        self._period_ns = int(round(1e9 / rate)) if rate > 0 else 0
        self._log = log
        self._topic_tf, self._topic_joints = topic_tf, topic_joints
        self._t_joints, self._t_state, self._t_measured = f"{prefix}/joints", f"{prefix}/state", f"{prefix}/measured"
        self._t_targets = f"{prefix}/walk/targets"
        self._tf = {PLAN: tf_encoder(PLAN), MEASURED: tf_encoder(MEASURED)}
        self._data = robot.model.createData()
        self._index = {n: i for i, n in enumerate(robot.joint_names)}
        self._joints: tuple[bytes, int] | None = None
        self._measured: collections.deque[tuple[bytes, int]] = collections.deque(maxlen=_RECENT)
        self._next_ns: int | None = None
        self.thinned = 0
        self.published = 0
        self.measured_published = 0

    # -- writer thread: must not wait --------------------------------------------------------
    def offer(self, topic: str, data: bytes, log_time_ns: int) -> WalkItem | None:
        """Keep a setpoint or a measurement; for a state due in the rate window, the update to draw."""
        if topic == self._t_joints:
            self._joints = (data, log_time_ns)
            return None
        if topic == self._t_measured:
            self._measured.append((data, log_time_ns))
            return None
        if topic != self._t_state:
            return None
        t, period, slot = log_time_ns, self._period_ns, self._next_ns
        if period:
            if slot is not None and t < slot:
                self.thinned += 1
                return None
            # the next slot on the grid; after a gap (idle, a pause) the grid restarts here
            self._next_ns = t + period if slot is None or t - slot >= period else slot + period
        joints = self._joints[0] if self._joints is not None and self._joints[1] <= t else None
        newest: tuple[bytes, int] | None = None
        for m in self._measured:
            if m[1] <= t and (newest is None or m[1] >= newest[1]):
                newest = m
        return data, joints, newest[0] if newest is not None else None

    # -- visuals thread ----------------------------------------------------------------------
    def _ordered(self, names: Sequence[str], values: Sequence[float]) -> np.ndarray | None:
        """``values`` (one per name; no names: the robot's order) in the robot's joint order, or
        None when they do not cover every joint once."""
        r = self.robot
        if not names:
            return np.asarray(values, dtype=float) if len(values) == r.n_joints else None
        if len(names) != len(values) or len(names) != r.n_joints:
            return None
        out = np.full(r.n_joints, np.nan)
        for n, v in zip(names, values):
            i = self._index.get(n)
            if i is None:
                return None
            out[i] = v
        return None if np.isnan(out).any() else out

    def _robot(self, prefix: str, pose: common_pb2.Pose, joints: np.ndarray, stamp: Timestamp) -> bytes:
        """The ``transforms`` bytes of one robot at ``pose`` with ``joints``."""
        r = self.robot
        q = r.make_q(_position(pose.position), _quat_xyzw(pose.orientation), joints)
        pin.framesForwardKinematics(r.model, self._data, q)
        return self._tf[prefix].encode(self._data.oMf, stamp)

    def _joint_states(self, prefix: str, positions: np.ndarray, velocities: Sequence[float],
                      efforts: Sequence[float], names: Sequence[str]) -> list[JointState]:
        """One robot's joints, named ``prefix + joint``; velocity and effort where given (in ``names`` order)."""
        order = [self._index[n] for n in names] if names else list(range(len(positions)))
        vel = np.full(len(positions), np.nan)
        eff = np.full(len(positions), np.nan)
        if len(velocities) == len(order):
            vel[order] = velocities
        if len(efforts) == len(order):
            eff[order] = efforts
        out = []
        for name, p, v, e in zip(self.robot.joint_names, positions.tolist(), vel.tolist(), eff.tolist()):
            js = JointState(name=prefix + name, position=p)
            if v == v:  # not NaN
                js.velocity = v
            if e == e:
                js.effort = e
            out.append(js)
        return out

    def derive(self, item: WalkItem, t: int) -> None:
        """Log ``/tf`` and ``/joint_states`` of the plan (and, closed loop, the measured robot) at ``t``."""
        state_b, joints_b, measured_b = item
        if joints_b is None:
            return  # a state without setpoints before it: nothing to pose the plan with
        state = stream_pb2.RobotState.FromString(state_b)
        sp = stream_pb2.JointSetpoints.FromString(joints_b)
        plan = self._ordered(sp.joint_names, sp.positions)
        if plan is None:
            return
        stamp = Timestamp()
        stamp.FromNanoseconds(t)
        tf = [self._robot(PLAN, state.base, plan, stamp)]
        joints = self._joint_states(PLAN, plan, sp.velocities, sp.torques, sp.joint_names)
        if measured_b is not None and state.mode == stream_pb2.LOOP_MODE_CLOSED and state.HasField("base_estimate"):
            m = measurement_pb2.RobotMeasurement.FromString(measured_b)
            measured = self._ordered(m.joint_names, m.joint_positions)
            if measured is not None:
                time.sleep(0)  # yield the GIL between the pieces (a writer in the stream's own process)
                tf.append(self._robot(MEASURED, state.base_estimate, measured, stamp))
                joints += self._joint_states(MEASURED, measured, m.joint_velocities, m.joint_torques, m.joint_names)
                self.measured_published += 1
        self._log(self._topic_tf, FrameTransforms, b"".join(tf), t)
        self._log(self._topic_joints, JointStates, JointStates(timestamp=stamp, joints=joints).SerializeToString(), t)
        self._log(self._t_targets, SceneUpdate, _targets(state, stamp), t)
        self.published += 1

    def counters(self) -> dict[str, int]:
        return {"walk_visual_published": self.published, "walk_visual_measured": self.measured_published,
                "walk_visual_thinned": self.thinned}
