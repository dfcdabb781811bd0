import datetime

from google.protobuf import timestamp_pb2 as _timestamp_pb2
from wbik.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class LoopMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    LOOP_MODE_UNSPECIFIED: _ClassVar[LoopMode]
    LOOP_MODE_OPEN: _ClassVar[LoopMode]
    LOOP_MODE_CLOSED: _ClassVar[LoopMode]
    LOOP_MODE_FALLEN: _ClassVar[LoopMode]
LOOP_MODE_UNSPECIFIED: LoopMode
LOOP_MODE_OPEN: LoopMode
LOOP_MODE_CLOSED: LoopMode
LOOP_MODE_FALLEN: LoopMode

class BaseCommand(_message.Message):
    __slots__ = ("client_stamp", "sequence", "vx", "vy", "wz", "height", "roll", "pitch", "gait", "resume")
    CLIENT_STAMP_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    VX_FIELD_NUMBER: _ClassVar[int]
    VY_FIELD_NUMBER: _ClassVar[int]
    WZ_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    ROLL_FIELD_NUMBER: _ClassVar[int]
    PITCH_FIELD_NUMBER: _ClassVar[int]
    GAIT_FIELD_NUMBER: _ClassVar[int]
    RESUME_FIELD_NUMBER: _ClassVar[int]
    client_stamp: _timestamp_pb2.Timestamp
    sequence: int
    vx: float
    vy: float
    wz: float
    height: float
    roll: float
    pitch: float
    gait: str
    resume: bool
    def __init__(self, client_stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., sequence: _Optional[int] = ..., vx: _Optional[float] = ..., vy: _Optional[float] = ..., wz: _Optional[float] = ..., height: _Optional[float] = ..., roll: _Optional[float] = ..., pitch: _Optional[float] = ..., gait: _Optional[str] = ..., resume: _Optional[bool] = ...) -> None: ...

class FootTarget(_message.Message):
    __slots__ = ("frame", "position")
    FRAME_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    frame: str
    position: _common_pb2.Vec3
    def __init__(self, frame: _Optional[str] = ..., position: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ...) -> None: ...

class FeetCommand(_message.Message):
    __slots__ = ("client_stamp", "sequence", "feet")
    CLIENT_STAMP_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    FEET_FIELD_NUMBER: _ClassVar[int]
    client_stamp: _timestamp_pb2.Timestamp
    sequence: int
    feet: _containers.RepeatedCompositeFieldContainer[FootTarget]
    def __init__(self, client_stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., sequence: _Optional[int] = ..., feet: _Optional[_Iterable[_Union[FootTarget, _Mapping]]] = ...) -> None: ...

class JointSetpoints(_message.Message):
    __slots__ = ("stamp", "tick", "joint_names", "positions", "velocities", "torques", "kp", "kd", "dt")
    STAMP_FIELD_NUMBER: _ClassVar[int]
    TICK_FIELD_NUMBER: _ClassVar[int]
    JOINT_NAMES_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    VELOCITIES_FIELD_NUMBER: _ClassVar[int]
    TORQUES_FIELD_NUMBER: _ClassVar[int]
    KP_FIELD_NUMBER: _ClassVar[int]
    KD_FIELD_NUMBER: _ClassVar[int]
    DT_FIELD_NUMBER: _ClassVar[int]
    stamp: _timestamp_pb2.Timestamp
    tick: int
    joint_names: _containers.RepeatedScalarFieldContainer[str]
    positions: _containers.RepeatedScalarFieldContainer[float]
    velocities: _containers.RepeatedScalarFieldContainer[float]
    torques: _containers.RepeatedScalarFieldContainer[float]
    kp: _containers.RepeatedScalarFieldContainer[float]
    kd: _containers.RepeatedScalarFieldContainer[float]
    dt: float
    def __init__(self, stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., tick: _Optional[int] = ..., joint_names: _Optional[_Iterable[str]] = ..., positions: _Optional[_Iterable[float]] = ..., velocities: _Optional[_Iterable[float]] = ..., torques: _Optional[_Iterable[float]] = ..., kp: _Optional[_Iterable[float]] = ..., kd: _Optional[_Iterable[float]] = ..., dt: _Optional[float] = ...) -> None: ...

class FootState(_message.Message):
    __slots__ = ("frame", "contact", "phase", "swing_progress", "target", "target_velocity", "position", "measured_contact", "measured_position")
    FRAME_FIELD_NUMBER: _ClassVar[int]
    CONTACT_FIELD_NUMBER: _ClassVar[int]
    PHASE_FIELD_NUMBER: _ClassVar[int]
    SWING_PROGRESS_FIELD_NUMBER: _ClassVar[int]
    TARGET_FIELD_NUMBER: _ClassVar[int]
    TARGET_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    MEASURED_CONTACT_FIELD_NUMBER: _ClassVar[int]
    MEASURED_POSITION_FIELD_NUMBER: _ClassVar[int]
    frame: str
    contact: bool
    phase: float
    swing_progress: float
    target: _common_pb2.Vec3
    target_velocity: _common_pb2.Vec3
    position: _common_pb2.Vec3
    measured_contact: bool
    measured_position: _common_pb2.Vec3
    def __init__(self, frame: _Optional[str] = ..., contact: _Optional[bool] = ..., phase: _Optional[float] = ..., swing_progress: _Optional[float] = ..., target: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., target_velocity: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., position: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., measured_contact: _Optional[bool] = ..., measured_position: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ...) -> None: ...

class TickTiming(_message.Message):
    __slots__ = ("period", "dt", "compute", "lateness", "missed", "missed_total", "ticks_total")
    PERIOD_FIELD_NUMBER: _ClassVar[int]
    DT_FIELD_NUMBER: _ClassVar[int]
    COMPUTE_FIELD_NUMBER: _ClassVar[int]
    LATENESS_FIELD_NUMBER: _ClassVar[int]
    MISSED_FIELD_NUMBER: _ClassVar[int]
    MISSED_TOTAL_FIELD_NUMBER: _ClassVar[int]
    TICKS_TOTAL_FIELD_NUMBER: _ClassVar[int]
    period: float
    dt: float
    compute: float
    lateness: float
    missed: int
    missed_total: int
    ticks_total: int
    def __init__(self, period: _Optional[float] = ..., dt: _Optional[float] = ..., compute: _Optional[float] = ..., lateness: _Optional[float] = ..., missed: _Optional[int] = ..., missed_total: _Optional[int] = ..., ticks_total: _Optional[int] = ...) -> None: ...

class RobotState(_message.Message):
    __slots__ = ("stamp", "tick", "time", "gait", "pending_gait", "stride_phase", "feet", "base", "base_velocity", "timing", "command_sequence", "command_timed_out", "ik_bounded", "rejected_commands", "last_error", "terrain", "mode", "base_estimate", "base_velocity_estimate", "measurement", "tick_faults", "last_fault", "ik_failed", "ik_message", "fall_reason", "support", "zmp", "zmp_margin", "com", "dcm", "dcm_measured", "footsteps")
    STAMP_FIELD_NUMBER: _ClassVar[int]
    TICK_FIELD_NUMBER: _ClassVar[int]
    TIME_FIELD_NUMBER: _ClassVar[int]
    GAIT_FIELD_NUMBER: _ClassVar[int]
    PENDING_GAIT_FIELD_NUMBER: _ClassVar[int]
    STRIDE_PHASE_FIELD_NUMBER: _ClassVar[int]
    FEET_FIELD_NUMBER: _ClassVar[int]
    BASE_FIELD_NUMBER: _ClassVar[int]
    BASE_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    TIMING_FIELD_NUMBER: _ClassVar[int]
    COMMAND_SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    COMMAND_TIMED_OUT_FIELD_NUMBER: _ClassVar[int]
    IK_BOUNDED_FIELD_NUMBER: _ClassVar[int]
    REJECTED_COMMANDS_FIELD_NUMBER: _ClassVar[int]
    LAST_ERROR_FIELD_NUMBER: _ClassVar[int]
    TERRAIN_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    BASE_ESTIMATE_FIELD_NUMBER: _ClassVar[int]
    BASE_VELOCITY_ESTIMATE_FIELD_NUMBER: _ClassVar[int]
    MEASUREMENT_FIELD_NUMBER: _ClassVar[int]
    TICK_FAULTS_FIELD_NUMBER: _ClassVar[int]
    LAST_FAULT_FIELD_NUMBER: _ClassVar[int]
    IK_FAILED_FIELD_NUMBER: _ClassVar[int]
    IK_MESSAGE_FIELD_NUMBER: _ClassVar[int]
    FALL_REASON_FIELD_NUMBER: _ClassVar[int]
    SUPPORT_FIELD_NUMBER: _ClassVar[int]
    ZMP_FIELD_NUMBER: _ClassVar[int]
    ZMP_MARGIN_FIELD_NUMBER: _ClassVar[int]
    COM_FIELD_NUMBER: _ClassVar[int]
    DCM_FIELD_NUMBER: _ClassVar[int]
    DCM_MEASURED_FIELD_NUMBER: _ClassVar[int]
    FOOTSTEPS_FIELD_NUMBER: _ClassVar[int]
    stamp: _timestamp_pb2.Timestamp
    tick: int
    time: float
    gait: str
    pending_gait: str
    stride_phase: float
    feet: _containers.RepeatedCompositeFieldContainer[FootState]
    base: _common_pb2.Pose
    base_velocity: _common_pb2.Vec3
    timing: TickTiming
    command_sequence: int
    command_timed_out: bool
    ik_bounded: bool
    rejected_commands: int
    last_error: str
    terrain: str
    mode: LoopMode
    base_estimate: _common_pb2.Pose
    base_velocity_estimate: _common_pb2.Twist
    measurement: MeasurementStatus
    tick_faults: int
    last_fault: str
    ik_failed: bool
    ik_message: str
    fall_reason: str
    support: str
    zmp: _common_pb2.Vec3
    zmp_margin: float
    com: _common_pb2.Vec3
    dcm: _common_pb2.Vec3
    dcm_measured: _common_pb2.Vec3
    footsteps: _containers.RepeatedCompositeFieldContainer[PlannedFootstep]
    def __init__(self, stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., tick: _Optional[int] = ..., time: _Optional[float] = ..., gait: _Optional[str] = ..., pending_gait: _Optional[str] = ..., stride_phase: _Optional[float] = ..., feet: _Optional[_Iterable[_Union[FootState, _Mapping]]] = ..., base: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ..., base_velocity: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., timing: _Optional[_Union[TickTiming, _Mapping]] = ..., command_sequence: _Optional[int] = ..., command_timed_out: _Optional[bool] = ..., ik_bounded: _Optional[bool] = ..., rejected_commands: _Optional[int] = ..., last_error: _Optional[str] = ..., terrain: _Optional[str] = ..., mode: _Optional[_Union[LoopMode, str]] = ..., base_estimate: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ..., base_velocity_estimate: _Optional[_Union[_common_pb2.Twist, _Mapping]] = ..., measurement: _Optional[_Union[MeasurementStatus, _Mapping]] = ..., tick_faults: _Optional[int] = ..., last_fault: _Optional[str] = ..., ik_failed: _Optional[bool] = ..., ik_message: _Optional[str] = ..., fall_reason: _Optional[str] = ..., support: _Optional[str] = ..., zmp: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., zmp_margin: _Optional[float] = ..., com: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., dcm: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., dcm_measured: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., footsteps: _Optional[_Iterable[_Union[PlannedFootstep, _Mapping]]] = ...) -> None: ...

class PlannedFootstep(_message.Message):
    __slots__ = ("frame", "position", "yaw", "time")
    FRAME_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    YAW_FIELD_NUMBER: _ClassVar[int]
    TIME_FIELD_NUMBER: _ClassVar[int]
    frame: str
    position: _common_pb2.Vec3
    yaw: float
    time: float
    def __init__(self, frame: _Optional[str] = ..., position: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., yaw: _Optional[float] = ..., time: _Optional[float] = ...) -> None: ...

class MeasurementStatus(_message.Message):
    __slots__ = ("received", "rejected", "stale", "age", "last_error", "repeated", "out_of_order", "lost", "fused_ticks", "propagated_ticks", "latency")
    RECEIVED_FIELD_NUMBER: _ClassVar[int]
    REJECTED_FIELD_NUMBER: _ClassVar[int]
    STALE_FIELD_NUMBER: _ClassVar[int]
    AGE_FIELD_NUMBER: _ClassVar[int]
    LAST_ERROR_FIELD_NUMBER: _ClassVar[int]
    REPEATED_FIELD_NUMBER: _ClassVar[int]
    OUT_OF_ORDER_FIELD_NUMBER: _ClassVar[int]
    LOST_FIELD_NUMBER: _ClassVar[int]
    FUSED_TICKS_FIELD_NUMBER: _ClassVar[int]
    PROPAGATED_TICKS_FIELD_NUMBER: _ClassVar[int]
    LATENCY_FIELD_NUMBER: _ClassVar[int]
    received: int
    rejected: int
    stale: int
    age: float
    last_error: str
    repeated: int
    out_of_order: int
    lost: int
    fused_ticks: int
    propagated_ticks: int
    latency: float
    def __init__(self, received: _Optional[int] = ..., rejected: _Optional[int] = ..., stale: _Optional[int] = ..., age: _Optional[float] = ..., last_error: _Optional[str] = ..., repeated: _Optional[int] = ..., out_of_order: _Optional[int] = ..., lost: _Optional[int] = ..., fused_ticks: _Optional[int] = ..., propagated_ticks: _Optional[int] = ..., latency: _Optional[float] = ...) -> None: ...
