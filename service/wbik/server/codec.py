"""Wire ⇄ core: decode and validate a SolveRequest into an IKProblem, encode an IKResult as SolveReply bytes.

Every rejection is a :class:`RequestError` with a code and the offending field, so a client learns
exactly what to fix. Nothing here solves anything.
"""

from __future__ import annotations

import math

import numpy as np
from google.protobuf.message import DecodeError

from wbik.core import IKResult, Robot, available_backends
from wbik.core.methods import METHOD_NAMES
from wbik.core.problem import BaseTarget, FrameTarget, IKOptions, IKProblem, SolveStatus
from wbik.v1 import common_pb2, solve_pb2

from .errors import Code, RequestError
from .refilled import Refilled

MAX_REQUEST_BYTES = 1 << 20      # 1 MiB: a whole-body request is a few hundred bytes
MAX_ITERATIONS_LIMIT = 10_000
MAX_RESTARTS_LIMIT = 10_000
MAX_TIME_BUDGET_S = 10.0  # one request may hold the (single) solve worker at most this long in restarts
# Finite but absurd numbers are refused (OUT_OF_RANGE): squares of them overflow, and weights far
# from 1 make the QP so ill-conditioned that a step takes seconds for nothing.
MAX_COORDINATE = 1e4            # metres, any position (targets, seed base)
MAX_WEIGHT = 1e4                # task weights and options.posture_weight
METHODS = METHOD_NAMES          # the core's: qp, pinv, weighted_pinv, dls, ...

_STATUS = {
    SolveStatus.CONVERGED: solve_pb2.SOLVE_STATUS_CONVERGED,
    SolveStatus.MAX_ITERATIONS: solve_pb2.SOLVE_STATUS_MAX_ITERATIONS,
    SolveStatus.UNREACHABLE: solve_pb2.SOLVE_STATUS_UNREACHABLE,
}


def stamp_ns(msg) -> int | None:
    """A message's ``client_stamp`` (or, for messages from the robot, its ``stamp``) in nanoseconds
    — the MCAP publish_time — or None when unset."""
    fields = msg.DESCRIPTOR.fields_by_name
    for name in ("client_stamp", "stamp"):
        if name in fields and msg.HasField(name):
            t = getattr(msg, name)
            return t.seconds * 1_000_000_000 + t.nanos
    return None


def decode_request(payload: bytes) -> solve_pb2.SolveRequest:
    if len(payload) > MAX_REQUEST_BYTES:
        raise RequestError(Code.ERROR_CODE_TOO_LARGE,
                           f"request of {len(payload)} bytes exceeds the limit of {MAX_REQUEST_BYTES}")
    msg = solve_pb2.SolveRequest()
    try:
        msg.ParseFromString(payload)
    except (DecodeError, RuntimeWarning, ValueError) as exc:
        raise RequestError(Code.ERROR_CODE_DECODE_ERROR,
                           f"payload ({len(payload)} bytes) is not a wbik.v1.SolveRequest: {exc}") from None
    return msg


def _finite(values, field: str, rid: str) -> np.ndarray:
    # math.isfinite on the Python floats: numpy's isfinite/all cost ~6 µs per call on 3 numbers (profiled).
    if not all(map(math.isfinite, values)):
        raise RequestError(Code.ERROR_CODE_NON_FINITE,
                           f"{field} has a NaN or infinite value: {list(values)}", field, rid)
    return np.array(values, dtype=float)


def _vec3(v: common_pb2.Vec3, field: str, rid: str) -> np.ndarray:
    x, y, z = v.x, v.y, v.z
    m = MAX_COORDINATE
    if -m <= x <= m and -m <= y <= m and -m <= z <= m:  # False for NaN: one test for the common case
        return np.array((x, y, z))
    arr = _finite((x, y, z), field, rid)
    raise RequestError(Code.ERROR_CODE_OUT_OF_RANGE,
                       f"{field} = {arr.tolist()} is beyond ±{MAX_COORDINATE:g} m", field, rid)


def _quat(q: common_pb2.Quaternion, field: str, rid: str) -> np.ndarray | None:
    """Unit quaternion (x, y, z, w), or None when all four are zero (unset)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w)):
        _finite((x, y, z, w), field, rid)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0:
        return None
    if not 1e-3 < n < 1e3:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"{field} has norm {n:.3g}; send a unit quaternion", field, rid)
    return np.array((x / n, y / n, z / n, w / n))


def _weight(w: float, field: str, rid: str) -> float:
    if not math.isfinite(w):
        raise RequestError(Code.ERROR_CODE_NON_FINITE, f"{field} is {w}", field, rid)
    if w < 0:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT, f"{field} must be non-negative, got {w}", field, rid)
    if w > MAX_WEIGHT:
        raise RequestError(Code.ERROR_CODE_OUT_OF_RANGE, f"{field} = {w:g} exceeds {MAX_WEIGHT:g}", field, rid)
    return w if w > 0 else 1.0


class OptionsMemo:
    """What an options encoding validated to, for one request handler: a client sends the same
    options request after request, so each distinct encoding is validated once (a copy of the
    result is handed out each time). Bad options are never remembered."""

    def __init__(self, size: int = 64) -> None:
        self.size = size
        self._seen: dict[bytes, IKOptions] = {}

    def options(self, o: solve_pb2.SolveOptions, rid: str) -> IKOptions:
        key = o.SerializeToString()  # same fields → same bytes (proto3 scalars, in field order)
        hit = self._seen.get(key)
        if hit is None:
            hit = _validate_options(o, rid)  # raises for bad options
            if len(self._seen) >= self.size:
                self._seen.clear()
            self._seen[key] = hit
        opts = object.__new__(IKOptions)  # a shallow copy (copy.copy costs 3× more)
        opts.__dict__.update(hit.__dict__)
        return opts


def _validate_options(o: solve_pb2.SolveOptions, rid: str) -> IKOptions:
    opts = IKOptions()
    method = o.method or "qp"
    if method not in METHODS:
        raise RequestError(Code.ERROR_CODE_UNKNOWN_METHOD,
                           f"unknown method {method!r}; available: {list(METHODS)}", "options.method", rid)
    opts.method = method
    backend = o.backend or opts.backend
    if backend not in available_backends():
        raise RequestError(Code.ERROR_CODE_UNKNOWN_METHOD,
                           f"unknown QP backend {backend!r}; available: {available_backends()}", "options.backend", rid)
    opts.backend = backend
    if o.max_iterations > MAX_ITERATIONS_LIMIT:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"max_iterations must be at most {MAX_ITERATIONS_LIMIT}, got {o.max_iterations}",
                           "options.max_iterations", rid)
    if o.max_iterations:
        opts.max_iterations = int(o.max_iterations)
    for name in ("tolerance", "damping", "posture_weight"):
        v = getattr(o, name)
        if not math.isfinite(v):
            raise RequestError(Code.ERROR_CODE_NON_FINITE, f"options.{name} is {v}", f"options.{name}", rid)
    if o.tolerance < 0:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"options.tolerance must be positive, got {o.tolerance}", "options.tolerance", rid)
    if o.tolerance > 0:
        opts.tolerance = o.tolerance
    if o.damping < 0:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"options.damping must be non-negative, got {o.damping}", "options.damping", rid)
    if o.damping > 0:
        opts.damping = o.damping
    if o.posture_weight < 0:
        opts.posture_weight = 0.0
    elif o.posture_weight > MAX_WEIGHT:
        raise RequestError(Code.ERROR_CODE_OUT_OF_RANGE,
                           f"options.posture_weight = {o.posture_weight:g} exceeds {MAX_WEIGHT:g}",
                           "options.posture_weight", rid)
    elif o.posture_weight > 0:
        opts.posture_weight = o.posture_weight
    _solve_options(o, opts, rid)
    return opts


def _solve_options(o: solve_pb2.SolveOptions, opts: IKOptions, rid: str) -> None:
    """Multistart, velocity limits, support polygon and the non-QP methods' parameters."""
    for name in ("time_budget_s", "dt", "dls_lambda", "nullspace_gain", "support_margin"):
        v = getattr(o, name)
        if not math.isfinite(v):
            raise RequestError(Code.ERROR_CODE_NON_FINITE, f"options.{name} is {v}", f"options.{name}", rid)
    if o.restarts > MAX_RESTARTS_LIMIT:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"options.restarts must be at most {MAX_RESTARTS_LIMIT}, got {o.restarts}",
                           "options.restarts", rid)
    opts.restarts = int(o.restarts)
    if o.time_budget_s > MAX_TIME_BUDGET_S:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"options.time_budget_s must be at most {MAX_TIME_BUDGET_S} s, got {o.time_budget_s}",
                           "options.time_budget_s", rid)
    if o.time_budget_s < 0:
        opts.time_budget_s = MAX_TIME_BUDGET_S  # "no limit" from the client: the service's own cap still holds
    elif o.time_budget_s > 0:
        opts.time_budget_s = o.time_budget_s
    opts.random_seed = int(o.random_seed)
    for name in ("dt", "dls_lambda", "support_margin"):
        if getattr(o, name) < 0:
            raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                               f"options.{name} must be non-negative, got {getattr(o, name)}", f"options.{name}", rid)
    opts.dt = o.dt
    if o.dls_lambda > 0:
        opts.dls_lambda = o.dls_lambda
    if o.nullspace_gain != 0:
        opts.nullspace_gain = o.nullspace_gain
    if len(o.metric):
        m = [float(v) for v in o.metric]
        if not all(math.isfinite(v) for v in m):
            raise RequestError(Code.ERROR_CODE_NON_FINITE,
                               f"options.metric has a NaN or infinite value: {m}", "options.metric", rid)
        if not all(v > 0 for v in m):
            raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                               f"options.metric entries must be positive, got {m}", "options.metric", rid)
        opts.metric = tuple(m)
    opts.com_in_support = bool(o.com_in_support)
    opts.support_margin = o.support_margin


def _check_against_robot(robot: Robot, problem: IKProblem, rid: str) -> None:
    """Options whose validity depends on the robot or the targets."""
    opts = problem.options
    if opts.metric is not None and len(opts.metric) != robot.nv:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"options.metric has {len(opts.metric)} entries; robot {robot.name!r} has nv = {robot.nv}",
                           "options.metric", rid)
    if opts.com_in_support:
        from wbik.core.limits import ComSupportPolygonLimit

        if len(problem.feet) < 3:
            raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                               f"options.com_in_support needs at least three feet targets, got {len(problem.feet)}",
                               "options.com_in_support", rid)
        try:
            ComSupportPolygonLimit(robot, [t.position for t in problem.feet], opts.support_margin)
        except ValueError as exc:
            raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT, f"options.com_in_support: {exc}",
                               "options.com_in_support", rid) from None


def _seed(robot: Robot, seed: common_pb2.Configuration, rid: str) -> tuple[np.ndarray | None, str]:
    """The seed as a full configuration (or None when absent), and a note when it was clipped."""
    has_joints = len(seed.joint_positions) > 0 or len(seed.joint_names) > 0
    has_base = seed.HasField("base")
    if not (has_joints or has_base):
        return None, ""
    q = robot.q_stand.copy()
    if has_base and not robot.floating:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"robot {robot.name!r} has a fixed base: the seed cannot set a base pose", "seed.base", rid)
    if has_base:
        q[0:3] = _vec3(seed.base.position, "seed.base.position", rid)
        quat = _quat(seed.base.orientation, "seed.base.orientation", rid)
        if quat is not None:
            q[3:7] = quat
    if has_joints:
        values = _finite(seed.joint_positions, "seed.joint_positions", rid)
        if seed.joint_names:
            if len(seed.joint_names) != len(values):
                raise RequestError(Code.ERROR_CODE_BAD_SEED,
                                   f"seed has {len(seed.joint_names)} joint names but {len(values)} positions",
                                   "seed.joint_positions", rid)
            index = {n: i for i, n in enumerate(robot.joint_names)}
            for k, (name, value) in enumerate(zip(seed.joint_names, values)):
                if name not in index:
                    raise RequestError(Code.ERROR_CODE_UNKNOWN_JOINT, f"robot {robot.name!r} has no joint {name!r}",
                                       f"seed.joint_names[{k}]", rid)
                q[robot.idx_q[index[name]]] = value
        else:
            if len(values) != robot.n_joints:
                raise RequestError(Code.ERROR_CODE_BAD_SEED,
                                   f"seed has {len(values)} joint positions; robot {robot.name!r} has {robot.n_joints} "
                                   f"joints {robot.joint_names}", "seed.joint_positions", rid)
            q[robot.idx_q] = values
    joints = q[robot.idx_q]
    outside = [robot.joint_names[i] for i in np.flatnonzero((joints < robot.q_min) | (joints > robot.q_max))]
    note = f"seed clipped into joint limits for {outside}" if outside else ""
    return q, note


def _bad_frame(robot: Robot, frame: str, twice: bool, k: int, rid: str) -> None:
    if twice:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT, f"frame {frame!r} has two targets",
                           f"feet[{k}].frame", rid)
    raise RequestError(Code.ERROR_CODE_UNKNOWN_FRAME,
                       f"robot {robot.name!r} has no frame {frame!r}; its feet are {list(robot.feet)}",
                       f"feet[{k}].frame", rid)


def request_to_problem(robot: Robot, req: solve_pb2.SolveRequest,
                       memo: OptionsMemo | None = None) -> tuple[IKProblem, str]:
    """Validate a decoded request against ``robot``; return the problem and any note for the reply.
    ``memo`` (a handler's :class:`OptionsMemo`) saves validating the same options again."""
    rid = req.request_id
    if not rid:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           "request_id is required (any non-empty string)", "request_id")
    if len(rid) > 256:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           f"request_id has {len(rid)} characters; at most 256", "request_id", rid[:64])
    if req.robot and req.robot != robot.name:
        raise RequestError(Code.ERROR_CODE_UNKNOWN_ROBOT,
                           f"this service solves for {robot.name!r}, not {req.robot!r}", "robot", rid)
    feet: list[FrameTarget] = []
    seen: set[str] = set()
    m, wmax, array = MAX_COORDINATE, MAX_WEIGHT, np.array
    for k, t in enumerate(req.feet):
        frame = t.frame
        if frame in seen or not robot.has_frame(frame):
            _bad_frame(robot, frame, frame in seen, k, rid)
        seen.add(frame)
        p = t.position
        x, y, z, w = p.x, p.y, p.z, t.weight
        # plain comparisons for the common case (False for NaN); the helpers say what is wrong
        if not (-m <= x <= m and -m <= y <= m and -m <= z <= m):
            _vec3(p, f"feet[{k}].position", rid)  # raises
        if not 0.0 < w <= wmax:
            w = _weight(w, f"feet[{k}].weight", rid)
        feet.append(FrameTarget(frame, array((x, y, z)), w))
    base = None
    if req.HasField("base"):
        if not robot.floating:
            raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                               f"robot {robot.name!r} has a fixed base: no base target", "base", rid)
        b = req.base
        pose = b.pose
        pos = _vec3(pose.position, "base.pose.position", rid)
        quat = _quat(pose.orientation, "base.pose.orientation", rid)
        base = BaseTarget(pos, quat if quat is not None else np.array([0.0, 0.0, 0.0, 1.0]),
                          _weight(b.weight, "base.weight", rid))
    if not feet and base is None:
        raise RequestError(Code.ERROR_CODE_INVALID_ARGUMENT,
                           "nothing to solve: give at least one foot target or a base target", "feet", rid)
    options = memo.options(req.options, rid) if memo is not None else _validate_options(req.options, rid)
    seed, note = _seed(robot, req.seed, rid) if req.HasField("seed") else (None, "")
    problem = IKProblem(feet=feet, base=base, seed=seed, options=options)
    _check_against_robot(robot, problem, rid)
    return problem, note


class ReplyEncoder(Refilled):
    """An IKResult (and the request it answers) as SolveReply bytes, for one robot.

    One message is kept and refilled reply after reply: the joint names, the robot's name and the
    sub-messages of the residuals and legs stay in it while their names stay the same, so a reply
    writes only its numbers. Every field is written (or cleared) each time, so the bytes are those
    of a message built afresh. Measured against building one afresh: 55 → 29 µs for a Go1 reply
    (this VM in its slow phase). Renewed every ``RENEW_EVERY`` replies, so the request ids written
    into it do not grow its memory (refilled.py). Not for two threads at once: each request handler
    holds its own.
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self._joints = robot.q_sel  # a slice when the joints are contiguous in q: a view, no gather
        super().__init__()

    def _fresh(self) -> None:
        robot = self.robot
        self._msg = msg = solve_pb2.SolveReply(robot=robot.name)
        msg.joint_names.extend(robot.joint_names)
        self._base = (msg.base.position, msg.base.orientation) if robot.floating else None
        self._residual_names: tuple[str, ...] = ()
        self._residuals: list = []
        self._feet: tuple[str, ...] = ()
        self._legs: list = []

    def encode(self, req: solve_pb2.SolveRequest, result: IKResult, note: str = "") -> bytes:
        self._fill()
        msg, q = self._msg, result.q
        msg.request_id = req.request_id
        msg.status = _STATUS[result.status]
        msg.iterations = result.iterations
        msg.restarts = result.restarts
        msg.cost = result.cost
        msg.solve_time_us = result.solve_time_s * 1e6
        msg.solve_cpu_us = result.cpu_time_s * 1e6
        residuals = result.residuals
        msg.max_residual = result.max_residual
        msg.message = "; ".join(m for m in (result.message, note) if m)
        msg.joint_positions[:] = q[self._joints].tolist()
        if self._base is not None:
            p, o = self._base
            x, y, z, qx, qy, qz, qw = q[:7].tolist()
            p.x, p.y, p.z = x, y, z
            o.x, o.y, o.z, o.w = qx, qy, qz, qw
        names = tuple(residuals)
        if names != self._residual_names:
            del msg.residuals[:]
            self._residuals = [msg.residuals.add(name=n) for n in names]
            self._residual_names = names
        for entry, value in zip(self._residuals, residuals.values()):
            entry.residual = value
        legs = result.diagnostics
        feet = tuple(d.foot for d in legs)
        if feet != self._feet:
            del msg.legs[:]
            self._legs = [msg.legs.add(foot=f) for f in feet]
            self._feet = feet
        for entry, d in zip(self._legs, legs):
            entry.manipulability = d.manipulability
            entry.min_singular_value = d.min_singular_value
            entry.near_singular = d.near_singular
        if req.HasField("client_stamp"):
            msg.client_stamp.CopyFrom(req.client_stamp)
        else:
            msg.ClearField("client_stamp")
        return msg.SerializeToString()
