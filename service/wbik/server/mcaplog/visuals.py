"""Foxglove visual channels derived from the logged requests and replies, off the request path.

The writer thread hands every written message to :class:`VisualChannels` (a non-blocking
``put_nowait`` into a bounded queue; overflow is counted in ``dropped``). Its own thread decodes
requests and replies and, for each reply, runs the core's forward kinematics
(:class:`wbik.core.Configuration`) at the solved configuration q, then logs — with Foxglove's
published protobuf schemas — at the reply's log time:

* ``/tf`` (``foxglove.FrameTransforms``): ``world → <root link>`` (the floating base) and
  ``parent link → child link`` for every link, ``T = (⁰T_parent)⁻¹ · ⁰T_child``. The frame names
  are the URDF's link names, so the model loaded from ``/robot_description`` moves with them;
* ``/joint_states`` (``foxglove.JointStates``): the solved joint positions by name;
* ``/wbik/<robot>/targets/feet`` (``foxglove.PosesInFrame`` in ``world``): the requested foot
  positions;
* ``/wbik/<robot>/scene`` (``foxglove.SceneUpdate``): spheres at the foot targets (green when the
  reply's residual for that foot is within tolerance, red otherwise), a box at the base target, a
  line skeleton joining the link origins (visible even without the URDF's meshes) and a status text.

and, once at the start of every file (latched), ``/robot_description``: the URDF as a ROS 2
``std_msgs/msg/String`` (CDR, :mod:`.ros2`), the topic and type a 3D panel's URDF layer takes a
topic source from (Foxglove's and Lichtblick's accept ``std_msgs/String`` or ``std_msgs/msg/String``
only). The robot's name and the URDF's path are in the file's ``wbik`` metadata.

``max_rate`` (Hz) thins the visuals in log time (0: every reply); requests and replies themselves
are always logged in full.

The walking stream's setpoints, states and measurements feed :class:`~.walk_visuals.WalkVisuals`
on the same thread: ``/tf`` and ``/joint_states`` of the plan (frames ``plan/…``) and of the
measured robot (``measured/…``), ``walk_rate`` updates per second of log time (0: every tick).
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time
from typing import Any

import numpy as np
import pinocchio as pin
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointState_pb2 import JointState
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.internal.encoder import _VarintBytes
from google.protobuf.timestamp_pb2 import Timestamp

from wbik.core import Configuration, Robot
from wbik.v1 import solve_pb2

from wbik_client import protocol

from .ros2 import ROS2_STRING, cdr_string
from .walk_visuals import DEFAULT_RATE as WALK_RATE, WALK_CLASSES, WalkVisuals
from .writer import PolledQueue

log = logging.getLogger("wbik.log.visuals")

WORLD = "world"
TOPIC_TF = "/tf"
TOPIC_JOINTS = "/joint_states"
TOPIC_DESCRIPTION = "/robot_description"
_STOP = object()
_TRANSFORMS_TAG = bytes([FrameTransforms.DESCRIPTOR.fields_by_name["transforms"].number << 3 | 2])  # length-delimited
_GREEN = Color(r=0.1, g=0.8, b=0.2, a=0.9)
_RED = Color(r=0.9, g=0.15, b=0.1, a=0.9)
_BLUE = Color(r=0.2, g=0.5, b=1.0, a=0.4)
_GREY = Color(r=0.85, g=0.85, b=0.85, a=1.0)


def link_tree(robot: Robot) -> list[tuple[int, int | None]]:
    """``(frame id of a link, frame id of its parent link or None for the root)`` for every URDF link."""
    m = robot.model
    out = []
    for fid, frame in enumerate(m.frames):
        if frame.type != pin.FrameType.BODY:
            continue
        parent = frame.parentFrame
        while parent != 0 and m.frames[parent].type != pin.FrameType.BODY:
            parent = m.frames[parent].parentFrame
        out.append((fid, parent if parent != 0 and m.frames[parent].type == pin.FrameType.BODY else None))
    return out


def _stamp(ns: int) -> Timestamp:
    t = Timestamp()
    t.FromNanoseconds(ns)
    return t


def _quat(R: np.ndarray) -> Quaternion:
    x, y, z, w = pin.Quaternion(R).coeffs()
    return Quaternion(x=x, y=y, z=z, w=w)


class TfEncoder:
    """``/tf`` of one robot, serialised fast; every frame name but ``world`` carries ``prefix``.

    A protobuf message's encoding is the concatenation of its fields' encodings, and a repeated
    message field is the concatenation of its entries (tag, length, bytes): so each
    ``FrameTransform`` is assembled from its timestamp (once per update), its frame names and —
    for a link fixed to its parent (same pinocchio joint), whose relative transform is a
    constant — its translation and rotation, serialised here once; only the root and the links
    behind a moving joint are computed per update. A constant entry's tag and length depend only on
    the length of the timestamp's encoding, so they are kept per timestamp length. :meth:`encode`
    gives the bytes of the ``transforms`` field; the encodings of several robots concatenated are
    one message holding all.
    """

    def __init__(self, robot: Robot, tree: list[tuple[int, int | None]], prefix: str = ""):
        m = robot.model
        data = m.createData()
        pin.framesForwardKinematics(m, data, robot.q_stand)
        self.prefix = prefix
        # (constant bytes, fid, parent); fid None: the whole transform is constant
        self._parts: list[tuple[bytes, int | None, int | None]] = []
        # per moving link, one FrameTransform holding only its translation and rotation, refilled
        # each update (building the three messages afresh cost 5× more; the same bytes)
        self._moving: dict[int, tuple[FrameTransform, Vector3, Quaternion]] = {}
        for fid, parent in tree:
            names = FrameTransform(parent_frame_id=WORLD if parent is None else prefix + m.frames[parent].name,
                                   child_frame_id=prefix + m.frames[fid].name)
            if parent is not None and m.frames[fid].parentJoint == m.frames[parent].parentJoint:
                T = data.oMf[parent].actInv(data.oMf[fid])
                p = T.translation
                names.translation.CopyFrom(Vector3(x=p[0], y=p[1], z=p[2]))
                names.rotation.CopyFrom(_quat(T.rotation))
                self._parts.append((names.SerializeToString(), None, None))
            else:
                self._parts.append((names.SerializeToString(), fid, parent))
                moving = FrameTransform()
                self._moving[len(self._parts) - 1] = (moving, moving.translation, moving.rotation)
        # the tag and length of every constant entry (None for a moving one), by the length of the timestamp part
        self._prefixes: dict[int, list[bytes | None]] = {}

    def encode(self, oMf: Any, stamp: Timestamp) -> bytes:
        """``T = (⁰T_parent)⁻¹ · ⁰T_child`` for every link (``⁰T_root`` for the root), from the
        placements ``oMf`` of a forward kinematics, stamped ``stamp``."""
        head = FrameTransform(timestamp=stamp).SerializeToString()
        n = len(head)
        prefixes = self._prefixes.get(n)
        if prefixes is None:
            prefixes = self._prefixes[n] = [None if fid is not None else _TRANSFORMS_TAG + _VarintBytes(n + len(const))
                                            for const, fid, _ in self._parts]
        out: list[bytes] = []
        xyzquat, moving = pin.SE3ToXYZQUAT, self._moving
        for k, (const, fid, parent) in enumerate(self._parts):
            prefix = prefixes[k]
            if prefix is not None:
                out += (prefix, head, const)
            else:
                T = oMf[fid] if parent is None else oMf[parent].actInv(oMf[fid])
                msg, t, r = moving[k]
                t.x, t.y, t.z, r.x, r.y, r.z, r.w = xyzquat(T).tolist()  # the quaternion of _quat(T.rotation)
                pose = msg.SerializeToString()
                out += (_TRANSFORMS_TAG, _VarintBytes(n + len(const) + len(pose)), head, const, pose)
        return b"".join(out)


class VisualChannels:
    """Observer of a :class:`McapLog` that adds Foxglove channels; see the module docstring."""

    def __init__(self, robot: Robot, mcap: Any, *, prefix: str | None = None, max_rate: float = 10.0,
                 queue_size: int = 4096, tolerance: float = 1e-6, description_ns: int | None = None,
                 walk_rate: float = WALK_RATE):
        self.robot = robot
        self.mcap = mcap
        self.max_rate = max_rate
        self.tolerance = tolerance
        self.prefix = prefix or "/" + protocol.namespace(robot.name)
        self.dropped = 0
        self.thinned = 0
        self.published = 0
        self._tree = link_tree(robot)
        self._names = [robot.model.frames[f].name for f, _ in self._tree]
        self._tf = TfEncoder(robot, self._tree)
        self.walk = WalkVisuals(robot, lambda p: TfEncoder(robot, self._tree, p), self.prefix, mcap.log, walk_rate,
                                TOPIC_TF, TOPIC_JOINTS)
        index = {fid: k for k, (fid, _) in enumerate(self._tree)}
        # the skeleton's line list, kept and refilled: one point per link, at its origin (46 for a Go1:
        # building them afresh was most of a solve's visual update); doubles only, so its arena does
        # not grow (see refilled.py). The origins come from the joints' placements (a link's origin is
        # its joint's placement applied to the link's constant offset), in one numpy product: reading
        # 46 frame placements from pinocchio one by one cost three times as much.
        frames = robot.model.frames
        self._link_joint = np.array([frames[fid].parentJoint for fid, _ in self._tree])
        self._link_offset = np.array([frames[fid].placement.translation for fid, _ in self._tree])
        self._skeleton = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=0.012, color=_GREY,
                                       pose=Pose(orientation=Quaternion(w=1.0)),
                                       indices=[i for fid, parent in self._tree if parent is not None
                                                for i in (index[parent], index[fid])])
        self._skeleton_points = [self._skeleton.points.add() for _ in self._tree]
        self._requests: collections.deque[bytes] = collections.deque(maxlen=64)  # recent requests, raw
        self._last_ns: int | None = None
        self._queue = PolledQueue(queue_size)  # the writer thread feeds it without a wake-up per message
        self._thread = threading.Thread(target=self._run, name="wbik-mcap-visuals", daemon=True)
        self._thread.start()
        urdf = robot.urdf_path.read_text() if robot.urdf_path and robot.urdf_path.is_file() else ""
        # stamped description_ns, by default now
        mcap.latch(TOPIC_DESCRIPTION, ROS2_STRING, cdr_string(urdf), description_ns)
        mcap.add_observer(self)

    def counters(self) -> dict[str, int]:
        return {"visual_dropped": self.dropped, "visual_thinned": self.thinned, "visual_published": self.published,
                **self.walk.counters()}

    # -- writer thread: must not wait --------------------------------------------------------
    def __call__(self, topic: str, message_class: Any, data: bytes, log_time_ns: int) -> None:
        item: Any = data
        if message_class is solve_pb2.SolveReply:
            # Thin before any decoding: a reply inside the rate window costs one comparison.
            if self.max_rate > 0 and self._last_ns is not None and log_time_ns - self._last_ns < 1e9 / self.max_rate:
                self.thinned += 1
                return
            self._last_ns = log_time_ns
        elif message_class in WALK_CLASSES:
            walk = self.walk.offer(topic, data, log_time_ns)
            if walk is None:
                return
            message_class, item = WalkVisuals, walk
        elif message_class is not solve_pb2.SolveRequest:
            return
        try:
            self._queue.put_nowait((message_class, item, log_time_ns))
        except queue.Full:
            self.dropped += 1

    # -- own thread --------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is _STOP:
                    return
                cls, data, t = item
                if cls is solve_pb2.SolveRequest:
                    self._requests.append(data)  # kept raw: decoded only if its reply is drawn
                elif cls is WalkVisuals:
                    self.walk.derive(data, t)
                else:
                    self._on_reply(solve_pb2.SolveReply.FromString(data), t)
            except Exception:
                log.exception("visual channels: could not derive a message")
            finally:
                self._queue.task_done()

    def _on_reply(self, reply: solve_pb2.SolveReply, t: int) -> None:
        req = self._find_request(reply.request_id)
        r = self.robot
        if list(reply.joint_names) != r.joint_names:
            index = {n: i for i, n in enumerate(reply.joint_names)}
            joints = np.array([reply.joint_positions[index[n]] for n in r.joint_names])
        else:
            joints = np.asarray(reply.joint_positions, dtype=float)
        b = reply.base
        o = b.orientation
        q = r.make_q([b.position.x, b.position.y, b.position.z], [o.x, o.y, o.z, o.w], joints)
        conf = Configuration(r, q)
        oMf = conf.data.oMf
        time.sleep(0)  # yield the GIL to the request path between the pieces of one visual update
        stamp = _stamp(t)

        self.mcap.log(TOPIC_TF, FrameTransforms, self._tf.encode(oMf, stamp), t)
        time.sleep(0)

        js = JointStates(timestamp=stamp,
                         joints=[JointState(name=n, position=v) for n, v in zip(r.joint_names, joints.tolist())])
        self.mcap.log(TOPIC_JOINTS, JointStates, js.SerializeToString(), t)

        time.sleep(0)
        entity = SceneEntity(timestamp=stamp, frame_id=WORLD, id="wbik")
        H = np.array([M.homogeneous for M in conf.data.oMi])[self._link_joint]
        origins = np.einsum("kij,kj->ki", H[:, :3, :3], self._link_offset) + H[:, :3, 3]
        for point, (x, y, z) in zip(self._skeleton_points, origins.tolist()):
            point.x, point.y, point.z = x, y, z
        entity.lines.append(self._skeleton)  # a copy
        if req is not None:
            residual = {tr.name: tr.residual for tr in reply.residuals}
            tol = req.options.tolerance or self.tolerance
            poses = PosesInFrame(timestamp=stamp, frame_id=WORLD)
            for ft in req.feet:
                pos = Point3(x=ft.position.x, y=ft.position.y, z=ft.position.z)
                poses.poses.append(Pose(position=Vector3(x=pos.x, y=pos.y, z=pos.z), orientation=Quaternion(w=1.0)))
                ok = residual.get(ft.frame, float("inf")) <= tol
                entity.spheres.append(SpherePrimitive(
                    pose=Pose(position=Vector3(x=pos.x, y=pos.y, z=pos.z), orientation=Quaternion(w=1.0)),
                    size=Vector3(x=0.03, y=0.03, z=0.03), color=_GREEN if ok else _RED))
            self.mcap.log(f"{self.prefix}/targets/feet", PosesInFrame, poses.SerializeToString(), t)
            if req.HasField("base"):
                bp = req.base.pose
                o = bp.orientation
                unset = (o.x, o.y, o.z, o.w) == (0, 0, 0, 0)
                orient = Quaternion(w=1.0) if unset else Quaternion(x=o.x, y=o.y, z=o.z, w=o.w)
                at = Vector3(x=bp.position.x, y=bp.position.y, z=bp.position.z)
                entity.cubes.append(CubePrimitive(pose=Pose(position=at, orientation=orient),
                                                  size=Vector3(x=0.3, y=0.15, z=0.08), color=_BLUE))
        status = solve_pb2.SolveStatus.Name(reply.status).removeprefix("SOLVE_STATUS_")
        bx, by, bz = q[0:3]
        above = Pose(position=Vector3(x=bx, y=by, z=bz + 0.25), orientation=Quaternion(w=1.0))
        entity.texts.append(TextPrimitive(pose=above, billboard=True,
                                          font_size=14, scale_invariant=True, color=_GREY,
                                          text=f"{reply.request_id}: {status}, {reply.iterations} it, "
                                               f"max residual {reply.max_residual:.1e}"))
        scene = SceneUpdate(entities=[entity])
        self.mcap.log(f"{self.prefix}/scene", SceneUpdate, scene.SerializeToString(), t)
        self.published += 1

    def _find_request(self, request_id: str) -> solve_pb2.SolveRequest | None:
        """The request a reply answers: the service answers in order, so it is almost always the newest."""
        for data in reversed(self._requests):
            req = solve_pb2.SolveRequest.FromString(data)
            if req.request_id == request_id:
                return req
        return None

    def close(self) -> None:
        """Derive from everything queued so far, then stop (called by McapLog.close before it finishes)."""
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join()
