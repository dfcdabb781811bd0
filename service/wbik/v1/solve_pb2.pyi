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

class SolveStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SOLVE_STATUS_UNSPECIFIED: _ClassVar[SolveStatus]
    SOLVE_STATUS_CONVERGED: _ClassVar[SolveStatus]
    SOLVE_STATUS_MAX_ITERATIONS: _ClassVar[SolveStatus]
    SOLVE_STATUS_UNREACHABLE: _ClassVar[SolveStatus]

class ErrorCode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ERROR_CODE_UNSPECIFIED: _ClassVar[ErrorCode]
    ERROR_CODE_DECODE_ERROR: _ClassVar[ErrorCode]
    ERROR_CODE_INVALID_ARGUMENT: _ClassVar[ErrorCode]
    ERROR_CODE_NON_FINITE: _ClassVar[ErrorCode]
    ERROR_CODE_UNKNOWN_FRAME: _ClassVar[ErrorCode]
    ERROR_CODE_UNKNOWN_JOINT: _ClassVar[ErrorCode]
    ERROR_CODE_BAD_SEED: _ClassVar[ErrorCode]
    ERROR_CODE_UNKNOWN_ROBOT: _ClassVar[ErrorCode]
    ERROR_CODE_UNKNOWN_METHOD: _ClassVar[ErrorCode]
    ERROR_CODE_TOO_LARGE: _ClassVar[ErrorCode]
    ERROR_CODE_INTERNAL: _ClassVar[ErrorCode]
    ERROR_CODE_OUT_OF_RANGE: _ClassVar[ErrorCode]
    ERROR_CODE_OUTSIDE_WORKSPACE: _ClassVar[ErrorCode]
SOLVE_STATUS_UNSPECIFIED: SolveStatus
SOLVE_STATUS_CONVERGED: SolveStatus
SOLVE_STATUS_MAX_ITERATIONS: SolveStatus
SOLVE_STATUS_UNREACHABLE: SolveStatus
ERROR_CODE_UNSPECIFIED: ErrorCode
ERROR_CODE_DECODE_ERROR: ErrorCode
ERROR_CODE_INVALID_ARGUMENT: ErrorCode
ERROR_CODE_NON_FINITE: ErrorCode
ERROR_CODE_UNKNOWN_FRAME: ErrorCode
ERROR_CODE_UNKNOWN_JOINT: ErrorCode
ERROR_CODE_BAD_SEED: ErrorCode
ERROR_CODE_UNKNOWN_ROBOT: ErrorCode
ERROR_CODE_UNKNOWN_METHOD: ErrorCode
ERROR_CODE_TOO_LARGE: ErrorCode
ERROR_CODE_INTERNAL: ErrorCode
ERROR_CODE_OUT_OF_RANGE: ErrorCode
ERROR_CODE_OUTSIDE_WORKSPACE: ErrorCode

class FrameTarget(_message.Message):
    __slots__ = ("frame", "position", "weight")
    FRAME_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    frame: str
    position: _common_pb2.Vec3
    weight: float
    def __init__(self, frame: _Optional[str] = ..., position: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., weight: _Optional[float] = ...) -> None: ...

class BaseTarget(_message.Message):
    __slots__ = ("pose", "weight")
    POSE_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    pose: _common_pb2.Pose
    weight: float
    def __init__(self, pose: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ..., weight: _Optional[float] = ...) -> None: ...

class SolveOptions(_message.Message):
    __slots__ = ("method", "backend", "max_iterations", "tolerance", "damping", "posture_weight", "restarts", "time_budget_s", "random_seed", "dt", "dls_lambda", "nullspace_gain", "metric", "com_in_support", "support_margin")
    METHOD_FIELD_NUMBER: _ClassVar[int]
    BACKEND_FIELD_NUMBER: _ClassVar[int]
    MAX_ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    TOLERANCE_FIELD_NUMBER: _ClassVar[int]
    DAMPING_FIELD_NUMBER: _ClassVar[int]
    POSTURE_WEIGHT_FIELD_NUMBER: _ClassVar[int]
    RESTARTS_FIELD_NUMBER: _ClassVar[int]
    TIME_BUDGET_S_FIELD_NUMBER: _ClassVar[int]
    RANDOM_SEED_FIELD_NUMBER: _ClassVar[int]
    DT_FIELD_NUMBER: _ClassVar[int]
    DLS_LAMBDA_FIELD_NUMBER: _ClassVar[int]
    NULLSPACE_GAIN_FIELD_NUMBER: _ClassVar[int]
    METRIC_FIELD_NUMBER: _ClassVar[int]
    COM_IN_SUPPORT_FIELD_NUMBER: _ClassVar[int]
    SUPPORT_MARGIN_FIELD_NUMBER: _ClassVar[int]
    method: str
    backend: str
    max_iterations: int
    tolerance: float
    damping: float
    posture_weight: float
    restarts: int
    time_budget_s: float
    random_seed: int
    dt: float
    dls_lambda: float
    nullspace_gain: float
    metric: _containers.RepeatedScalarFieldContainer[float]
    com_in_support: bool
    support_margin: float
    def __init__(self, method: _Optional[str] = ..., backend: _Optional[str] = ..., max_iterations: _Optional[int] = ..., tolerance: _Optional[float] = ..., damping: _Optional[float] = ..., posture_weight: _Optional[float] = ..., restarts: _Optional[int] = ..., time_budget_s: _Optional[float] = ..., random_seed: _Optional[int] = ..., dt: _Optional[float] = ..., dls_lambda: _Optional[float] = ..., nullspace_gain: _Optional[float] = ..., metric: _Optional[_Iterable[float]] = ..., com_in_support: _Optional[bool] = ..., support_margin: _Optional[float] = ...) -> None: ...

class SolveRequest(_message.Message):
    __slots__ = ("request_id", "client_stamp", "robot", "seed", "feet", "base", "options")
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    CLIENT_STAMP_FIELD_NUMBER: _ClassVar[int]
    ROBOT_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    FEET_FIELD_NUMBER: _ClassVar[int]
    BASE_FIELD_NUMBER: _ClassVar[int]
    OPTIONS_FIELD_NUMBER: _ClassVar[int]
    request_id: str
    client_stamp: _timestamp_pb2.Timestamp
    robot: str
    seed: _common_pb2.Configuration
    feet: _containers.RepeatedCompositeFieldContainer[FrameTarget]
    base: BaseTarget
    options: SolveOptions
    def __init__(self, request_id: _Optional[str] = ..., client_stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., robot: _Optional[str] = ..., seed: _Optional[_Union[_common_pb2.Configuration, _Mapping]] = ..., feet: _Optional[_Iterable[_Union[FrameTarget, _Mapping]]] = ..., base: _Optional[_Union[BaseTarget, _Mapping]] = ..., options: _Optional[_Union[SolveOptions, _Mapping]] = ...) -> None: ...

class TaskResidual(_message.Message):
    __slots__ = ("name", "residual")
    NAME_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_FIELD_NUMBER: _ClassVar[int]
    name: str
    residual: float
    def __init__(self, name: _Optional[str] = ..., residual: _Optional[float] = ...) -> None: ...

class SolveReply(_message.Message):
    __slots__ = ("request_id", "client_stamp", "robot", "joint_names", "joint_positions", "base", "status", "residuals", "iterations", "solve_time_us", "max_residual", "message", "restarts", "cost", "solve_cpu_us", "legs")
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    CLIENT_STAMP_FIELD_NUMBER: _ClassVar[int]
    ROBOT_FIELD_NUMBER: _ClassVar[int]
    JOINT_NAMES_FIELD_NUMBER: _ClassVar[int]
    JOINT_POSITIONS_FIELD_NUMBER: _ClassVar[int]
    BASE_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    RESIDUALS_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    SOLVE_TIME_US_FIELD_NUMBER: _ClassVar[int]
    MAX_RESIDUAL_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    RESTARTS_FIELD_NUMBER: _ClassVar[int]
    COST_FIELD_NUMBER: _ClassVar[int]
    SOLVE_CPU_US_FIELD_NUMBER: _ClassVar[int]
    LEGS_FIELD_NUMBER: _ClassVar[int]
    request_id: str
    client_stamp: _timestamp_pb2.Timestamp
    robot: str
    joint_names: _containers.RepeatedScalarFieldContainer[str]
    joint_positions: _containers.RepeatedScalarFieldContainer[float]
    base: _common_pb2.Pose
    status: SolveStatus
    residuals: _containers.RepeatedCompositeFieldContainer[TaskResidual]
    iterations: int
    solve_time_us: float
    max_residual: float
    message: str
    restarts: int
    cost: float
    solve_cpu_us: float
    legs: _containers.RepeatedCompositeFieldContainer[LegDiagnostics]
    def __init__(self, request_id: _Optional[str] = ..., client_stamp: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., robot: _Optional[str] = ..., joint_names: _Optional[_Iterable[str]] = ..., joint_positions: _Optional[_Iterable[float]] = ..., base: _Optional[_Union[_common_pb2.Pose, _Mapping]] = ..., status: _Optional[_Union[SolveStatus, str]] = ..., residuals: _Optional[_Iterable[_Union[TaskResidual, _Mapping]]] = ..., iterations: _Optional[int] = ..., solve_time_us: _Optional[float] = ..., max_residual: _Optional[float] = ..., message: _Optional[str] = ..., restarts: _Optional[int] = ..., cost: _Optional[float] = ..., solve_cpu_us: _Optional[float] = ..., legs: _Optional[_Iterable[_Union[LegDiagnostics, _Mapping]]] = ...) -> None: ...

class LegDiagnostics(_message.Message):
    __slots__ = ("foot", "manipulability", "min_singular_value", "near_singular")
    FOOT_FIELD_NUMBER: _ClassVar[int]
    MANIPULABILITY_FIELD_NUMBER: _ClassVar[int]
    MIN_SINGULAR_VALUE_FIELD_NUMBER: _ClassVar[int]
    NEAR_SINGULAR_FIELD_NUMBER: _ClassVar[int]
    foot: str
    manipulability: float
    min_singular_value: float
    near_singular: bool
    def __init__(self, foot: _Optional[str] = ..., manipulability: _Optional[float] = ..., min_singular_value: _Optional[float] = ..., near_singular: _Optional[bool] = ...) -> None: ...

class ErrorReply(_message.Message):
    __slots__ = ("code", "message", "request_id", "field")
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    FIELD_FIELD_NUMBER: _ClassVar[int]
    code: ErrorCode
    message: str
    request_id: str
    field: str
    def __init__(self, code: _Optional[_Union[ErrorCode, str]] = ..., message: _Optional[str] = ..., request_id: _Optional[str] = ..., field: _Optional[str] = ...) -> None: ...
