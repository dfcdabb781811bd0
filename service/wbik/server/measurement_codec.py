"""Wire ⇄ core for what the robot measures: ``RobotMeasurement`` ⇄ :class:`wbik.core.measurement.Measurement`.

:func:`encode_measurement` is what a robot (or ``wbik sim``) publishes on ``wbik/<ns>/measured``;
:func:`decode_measurement` is what the service does with it: parse, validate, and map names onto
the robot's order. A measurement the service cannot use raises :class:`MeasurementError` with a
``kind`` (one of :data:`KINDS`) and the offending ``field``; it never raises anything else.

Validation (decode):

* the payload parses as a RobotMeasurement and is at most 1 MiB;
* ``joint_names`` are the robot's joints, each once, all of them (empty: all, in the robot's
  order); ``joint_positions`` has one value per name, ``joint_velocities`` and ``joint_torques``
  one per name or none;
* every number is finite;
* ``imu.orientation`` is all zero (not measured) or normalisable (norm ≥ 1e-6; it is normalised);
  ``imu.angular_velocity`` / ``imu.linear_acceleration`` are read when set;
* ``contact_frames`` are the robot's feet, each once, all of them, with one ``contacts`` flag each
  (or both empty);
* ``base_pose`` (when set) has a normalisable orientation; ``base_twist`` is read with it.

Time: ``stamp`` is the robot's clock; :attr:`Measurement.time` = stamp seconds + nanos·1e-9, NaN when
the message has no stamp (the service then takes its arrival time, and cannot compensate its latency).
"""

from __future__ import annotations

import math

import numpy as np
from google.protobuf.message import DecodeError

from wbik.core.measurement import Measurement
from wbik.v1 import measurement_pb2

MAX_MEASUREMENT_BYTES = 1 << 20
QUAT_MIN_NORM = 1e-6

KINDS = ("too_large", "decode", "unknown_joint", "duplicate", "missing",
         "length", "non_finite", "quaternion", "unknown_foot")


class MeasurementError(ValueError):
    """A RobotMeasurement the service cannot use: ``kind`` (see :data:`KINDS`), ``field``, ``message``."""

    def __init__(self, kind: str, message: str, field: str = ""):
        super().__init__(message)
        self.kind = kind
        self.field = field
        self.message = message

    def __str__(self) -> str:
        where = f" ({self.field})" if self.field else ""
        return f"{self.kind}{where}: {self.message}"


# -- encode ----------------------------------------------------------------------------------
def _set_vec3(v, a) -> None:
    v.x, v.y, v.z = float(a[0]), float(a[1]), float(a[2])


def _set_quat(q, a) -> None:
    q.x, q.y, q.z, q.w = float(a[0]), float(a[1]), float(a[2]), float(a[3])


def encode_measurement(m: Measurement, joint_names, feet=(), sequence: int = 0) -> measurement_pb2.RobotMeasurement:
    """A RobotMeasurement of ``m`` (arrays in the order of ``joint_names`` and ``feet``)."""
    msg = measurement_pb2.RobotMeasurement(sequence=int(sequence))
    msg.stamp.FromNanoseconds(int(round(m.time * 1e9)))
    msg.joint_names.extend(joint_names)
    msg.joint_positions.extend(np.asarray(m.joint_positions, float).tolist())
    if m.joint_velocities is not None:
        msg.joint_velocities.extend(np.asarray(m.joint_velocities, float).tolist())
    if m.joint_torques is not None:
        msg.joint_torques.extend(np.asarray(m.joint_torques, float).tolist())
    if m.imu_quat_xyzw is not None or m.imu_gyro is not None or m.imu_accel is not None:
        imu = msg.imu
        if m.imu_quat_xyzw is not None:
            _set_quat(imu.orientation, m.imu_quat_xyzw)
        if m.imu_gyro is not None:
            _set_vec3(imu.angular_velocity, m.imu_gyro)
        if m.imu_accel is not None:
            _set_vec3(imu.linear_acceleration, m.imu_accel)
    if m.contacts is not None:
        msg.contact_frames.extend(feet)
        msg.contacts.extend(bool(c) for c in m.contacts)
    if m.base_position is not None and m.base_quat_xyzw is not None:
        _set_vec3(msg.base_pose.position, m.base_position)
        _set_quat(msg.base_pose.orientation, m.base_quat_xyzw)
        if m.base_linear_velocity is not None and m.base_angular_velocity is not None:
            _set_vec3(msg.base_twist.linear, m.base_linear_velocity)
            _set_vec3(msg.base_twist.angular, m.base_angular_velocity)
    return msg


# -- decode ----------------------------------------------------------------------------------
def _finite(values, field: str) -> np.ndarray:
    if not all(map(math.isfinite, values)):
        raise MeasurementError("non_finite", f"{field} has a NaN or infinite value", field)
    return np.array(values, dtype=float)


def _vec3(v, field: str) -> np.ndarray:
    return _finite((v.x, v.y, v.z), field)


def _quat(q, field: str, *, optional: bool) -> np.ndarray | None:
    a = _finite((q.x, q.y, q.z, q.w), field)
    n = float(np.linalg.norm(a))
    if n == 0.0 and optional:
        return None
    if n < QUAT_MIN_NORM:
        raise MeasurementError("quaternion", f"{field} has norm {n:.3g}, not normalisable", field)
    return a / n


def _order(names, known: list[str], index: dict[str, int], what: str, field: str) -> np.ndarray | None:
    """Indices into ``known`` of each name (None: identity), every known name exactly once."""
    if not names:
        return None
    seen = set()
    out = np.empty(len(names), dtype=int)
    for i, name in enumerate(names):
        k = index.get(name)
        if k is None:
            kind = "unknown_joint" if what == "joint" else "unknown_foot"
            raise MeasurementError(kind, f"{field}[{i}] = {name!r} is not a {what} of the robot", f"{field}[{i}]")
        if k in seen:
            raise MeasurementError("duplicate", f"{field}[{i}] = {name!r} is given twice", f"{field}[{i}]")
        seen.add(k)
        out[i] = k
    if len(seen) != len(known):
        missing = [n for n in known if index[n] not in seen]
        raise MeasurementError("missing", f"{field} lacks {missing}", field)
    return out


def _arranged(values, order: np.ndarray | None, n: int, field: str, *, optional: bool) -> np.ndarray | None:
    if optional and len(values) == 0:
        return None
    if len(values) != n:
        raise MeasurementError("length", f"{field} has {len(values)} values for {n} joints", field)
    a = _finite(values, field)
    if order is None:
        return a
    out = np.empty(n)
    out[order] = a
    return out


class MeasurementDecoder:
    """Decodes RobotMeasurement payloads for one robot (its ``joint_names`` and ``feet``)."""

    def __init__(self, joint_names, feet=()):
        self.joint_names = list(joint_names)
        self.feet = list(feet)
        self._joint_index = {n: i for i, n in enumerate(self.joint_names)}
        self._foot_index = {n: i for i, n in enumerate(self.feet)}

    def parse(self, payload: bytes) -> measurement_pb2.RobotMeasurement:
        if len(payload) > MAX_MEASUREMENT_BYTES:
            raise MeasurementError("too_large", f"measurement of {len(payload)} bytes exceeds {MAX_MEASUREMENT_BYTES}")
        msg = measurement_pb2.RobotMeasurement()
        try:
            msg.ParseFromString(payload)
        except (DecodeError, RuntimeWarning, ValueError) as exc:
            raise MeasurementError("decode",
                                   f"payload ({len(payload)} bytes) is not a wbik.v1.RobotMeasurement: {exc}") from None
        return msg

    def decode(self, payload: bytes) -> tuple[Measurement, int]:
        """(Measurement in the robot's order, the message's sequence) or MeasurementError."""
        return self.from_message(self.parse(payload))

    def from_message(self, msg: measurement_pb2.RobotMeasurement) -> tuple[Measurement, int]:
        n = len(self.joint_names)
        names = list(msg.joint_names)
        if len(names) != len(msg.joint_positions) and names:
            raise MeasurementError(
                "length",
                f"joint_positions has {len(msg.joint_positions)} values for {len(names)} joint_names",
                "joint_positions",
            )
        order = _order(names, self.joint_names, self._joint_index, "joint", "joint_names")
        m = Measurement(
            time=msg.stamp.seconds + msg.stamp.nanos * 1e-9 if msg.HasField("stamp") else math.nan,
            joint_positions=_arranged(msg.joint_positions, order, n, "joint_positions", optional=False),
            joint_velocities=_arranged(msg.joint_velocities, order, n, "joint_velocities", optional=True),
            joint_torques=_arranged(msg.joint_torques, order, n, "joint_torques", optional=True),
        )
        if msg.HasField("imu"):
            imu = msg.imu
            if imu.HasField("orientation"):
                m.imu_quat_xyzw = _quat(imu.orientation, "imu.orientation", optional=True)
            if imu.HasField("angular_velocity"):
                m.imu_gyro = _vec3(imu.angular_velocity, "imu.angular_velocity")
            if imu.HasField("linear_acceleration"):
                m.imu_accel = _vec3(imu.linear_acceleration, "imu.linear_acceleration")
        if msg.contact_frames or msg.contacts:
            if len(msg.contact_frames) != len(msg.contacts):
                raise MeasurementError(
                    "length", f"{len(msg.contacts)} contacts for {len(msg.contact_frames)} contact_frames", "contacts"
                )
            order_f = _order(list(msg.contact_frames), self.feet, self._foot_index, "foot", "contact_frames")
            flags = np.array(msg.contacts, dtype=bool)
            contacts = np.empty(len(self.feet), dtype=bool)
            contacts[order_f] = flags
            m.contacts = contacts
        if msg.HasField("base_pose"):
            m.base_position = _vec3(msg.base_pose.position, "base_pose.position")
            m.base_quat_xyzw = _quat(msg.base_pose.orientation, "base_pose.orientation", optional=False)
            if msg.HasField("base_twist"):
                m.base_linear_velocity = _vec3(msg.base_twist.linear, "base_twist.linear")
                m.base_angular_velocity = _vec3(msg.base_twist.angular, "base_twist.angular")
        return m, int(msg.sequence)


def decode_measurement(payload: bytes, joint_names, feet=()) -> tuple[Measurement, int]:
    """One-off :meth:`MeasurementDecoder.decode` (build a decoder once to decode many)."""
    return MeasurementDecoder(joint_names, feet).decode(payload)
