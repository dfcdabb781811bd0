"""The reply encoder (server/codec.py ``ReplyEncoder``) reuses one SolveReply message from reply to
reply; every reply must still be, byte for byte, the message built afresh from the same result.

The reference here is built field by field from the SolveReply schema, independently of the
encoder, and the encoder is driven through sequences of results whose residual names, legs,
notes, stamps and numbers change from one reply to the next (a zero after a non-zero value, a
shorter list after a longer one), so anything left over from an earlier reply shows.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from wbik.core import Configuration, load_robot, solve
from wbik.core.diagnostics import LegDiagnostics
from wbik.core.problem import IKResult, SolveStatus
from wbik.server import codec
from wbik.v1 import solve_pb2

from wbik_client.client import make_request

GO1 = load_robot("go1")
PLANAR = load_robot("planar2")  # a fixed base: no base pose in its replies
STATUS = {SolveStatus.CONVERGED: solve_pb2.SOLVE_STATUS_CONVERGED,
          SolveStatus.MAX_ITERATIONS: solve_pb2.SOLVE_STATUS_MAX_ITERATIONS,
          SolveStatus.UNREACHABLE: solve_pb2.SOLVE_STATUS_UNREACHABLE}


def reference(robot, req: solve_pb2.SolveRequest, result: IKResult, note: str) -> bytes:
    """The reply as a fresh message, every field written once."""
    r = solve_pb2.SolveReply()
    r.request_id = req.request_id
    r.robot = robot.name
    r.status = STATUS[result.status]
    r.iterations = result.iterations
    r.restarts = result.restarts
    r.cost = result.cost
    r.solve_time_us = result.solve_time_s * 1e6
    r.solve_cpu_us = result.cpu_time_s * 1e6
    r.max_residual = max(result.residuals.values(), default=0.0)
    r.message = "; ".join(m for m in (result.message, note) if m)
    for name in robot.joint_names:
        r.joint_names.append(name)
    for v in result.q[robot.idx_q]:
        r.joint_positions.append(float(v))
    if robot.floating:
        q = [float(v) for v in result.q[:7]]
        r.base.position.x, r.base.position.y, r.base.position.z = q[0:3]
        r.base.orientation.x, r.base.orientation.y, r.base.orientation.z, r.base.orientation.w = q[3:7]
    for name, value in result.residuals.items():
        e = r.residuals.add()
        e.name, e.residual = name, value
    for d in result.diagnostics:
        e = r.legs.add()
        e.foot, e.manipulability, e.min_singular_value, e.near_singular = (
            d.foot, d.manipulability, d.min_singular_value, d.near_singular)
    if req.HasField("client_stamp"):
        r.client_stamp.seconds, r.client_stamp.nanos = req.client_stamp.seconds, req.client_stamp.nanos
    return r.SerializeToString()


NUM = st.one_of(st.just(0.0), st.floats(-1e3, 1e3, allow_nan=False), st.sampled_from([math.inf, -0.0, 1e-300]))
NAMES = ["FL_foot", "FR_foot", "RL_foot", "RR_foot", "base", "com"]


@st.composite
def results(draw):
    names = draw(st.lists(st.sampled_from(NAMES), unique=True, max_size=6))
    feet = draw(st.lists(st.sampled_from(GO1.feet), unique=True, max_size=4))
    q = GO1.q_stand.copy()
    q[GO1.idx_q] += np.array(draw(st.lists(st.floats(-0.5, 0.5), min_size=GO1.n_joints, max_size=GO1.n_joints)))
    q[:3] = draw(st.lists(NUM.filter(math.isfinite), min_size=3, max_size=3))
    result = IKResult(
        q=q, status=draw(st.sampled_from(list(SolveStatus))), iterations=draw(st.integers(0, 10_000)),
        residuals={n: draw(NUM.filter(lambda v: v >= 0)) for n in names},
        solve_time_s=draw(NUM) * 1e-6, message=draw(st.sampled_from(["", "progress stalled"])),
        diagnostics=[LegDiagnostics(f, draw(NUM), draw(NUM), draw(st.booleans())) for f in feet],
        restarts=draw(st.integers(0, 100)), cost=draw(NUM), cpu_time_s=draw(NUM) * 1e-6)
    req = solve_pb2.SolveRequest(request_id=draw(st.text(min_size=1, max_size=20)))
    if draw(st.booleans()):
        req.client_stamp.seconds, req.client_stamp.nanos = draw(st.integers(0, 2**40)), draw(st.integers(0, 10**9 - 1))
    note = draw(st.sampled_from(["", "seed clipped into joint limits for ['FL_calf_joint']"]))
    return req, result, note


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(results(), min_size=2, max_size=8), st.sampled_from([1, 2, 3, codec.ReplyEncoder.RENEW_EVERY]))
def test_each_reply_is_the_fresh_message(sequence, renew_every):
    """Across renewals too (refilled.py): a renewal every 1, 2 or 3 replies or the default's."""
    encoder = codec.ReplyEncoder(GO1)
    encoder.RENEW_EVERY = renew_every
    for req, result, note in sequence:
        assert encoder.encode(req, result, note) == reference(GO1, req, result, note)


def test_real_solves_round_trip_through_the_encoder():
    """Solves of different shapes (four feet and a base, two feet, the base alone) one after the
    other: each reply parses back to its own result."""
    from wbik.core.problem import BaseTarget, FrameTarget, IKProblem

    encoder = codec.ReplyEncoder(GO1)
    config = Configuration(GO1, GO1.q_stand)
    stand = {f: config.position(f) for f in GO1.feet}
    base = BaseTarget(GO1.q_stand[:3] + [0.0, 0.0, -0.02], np.array([0.0, 0.0, 0.0, 1.0]))
    problems = [IKProblem(feet=[FrameTarget(f, p) for f, p in stand.items()], base=base),
                IKProblem(feet=[FrameTarget(f, stand[f] + [0.02, 0.0, 0.03]) for f in GO1.feet[:2]]),
                IKProblem(base=base),
                IKProblem(feet=[FrameTarget(f, p) for f, p in stand.items()], base=base)]
    for k, problem in enumerate(problems):
        result = solve(GO1, problem)
        req = make_request({t.frame: t.position.tolist() for t in problem.feet}, request_id=f"r{k}")
        data = encoder.encode(req, result, "")
        assert data == reference(GO1, req, result, "")
        reply = solve_pb2.SolveReply.FromString(data)
        assert reply.request_id == f"r{k}"
        assert [e.name for e in reply.residuals] == list(result.residuals)
        assert [e.foot for e in reply.legs] == [d.foot for d in result.diagnostics]
        np.testing.assert_array_equal(reply.joint_positions, result.q[GO1.idx_q])
        assert reply.client_stamp.seconds == req.client_stamp.seconds > 0


def test_a_fixed_base_reply_has_no_base():
    encoder = codec.ReplyEncoder(PLANAR)
    from wbik.core.problem import FrameTarget, IKProblem

    foot = PLANAR.feet[0]
    target = Configuration(PLANAR, PLANAR.q_stand).position(foot) + [0.05, 0.0, 0.05]
    result = solve(PLANAR, IKProblem(feet=[FrameTarget(foot, target)]))
    req = solve_pb2.SolveRequest(request_id="p")
    data = encoder.encode(req, result, "")
    assert data == reference(PLANAR, req, result, "")
    assert not solve_pb2.SolveReply.FromString(data).HasField("base")
