"""Encoders that keep their protobuf messages must not grow their memory over a long run.

A upb message frees the strings written into it only with itself (refilled.py): an encoder that
refilled one message forever grew by the size of every request id and error it ever wrote. Each
test writes tens of thousands of distinct 100-character strings through an encoder and reads the
process's resident memory before and after; unbounded, that is ≥ 6 MiB.
"""

from __future__ import annotations

import os

import numpy as np

from wbik.core import Configuration, load_robot, solve
from wbik.core.problem import FrameTarget, IKProblem
from wbik.core.walking import BaseCommand, WalkingController
from wbik.server import codec
from wbik.server.stream_messages import LoopCounters, TickMessages, Timing
from wbik.v1 import solve_pb2, stream_pb2

FILLS = 60_000
GROWTH_LIMIT_MIB = 1.5   # a renewed encoder holds at most RENEW_EVERY fills' strings (~0.1 MiB)


def _resident_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _growth(fill) -> float:
    for k in range(2_000):     # warm-up: the allocator's pools, the first renewals
        fill(k)
    before = _resident_mib()
    for k in range(FILLS):
        fill(k)
    return _resident_mib() - before


def test_the_reply_encoder_keeps_its_memory():
    robot = load_robot("go1")
    encoder = codec.ReplyEncoder(robot)
    stand = Configuration(robot, robot.q_stand)
    feet = [FrameTarget(f, stand.position(f) + [0.01, 0.0, 0.0]) for f in robot.feet]
    result = solve(robot, IKProblem(feet=feet))
    last: list[bytes] = []

    def fill(k: int) -> None:   # a request of its own each time, as the service decodes them
        req = solve_pb2.SolveRequest(request_id=f"{k:0100d}")
        last[:] = [encoder.encode(req, result, f"note {k:095d}" if k % 2 else "")]

    growth = _growth(fill)
    assert growth < GROWTH_LIMIT_MIB, f"{growth:.1f} MiB more after {FILLS} fills"
    assert solve_pb2.SolveReply.FromString(last[0]).request_id == f"{FILLS - 1:0100d}"


def test_the_tick_messages_keep_their_memory():
    robot = load_robot("go1")
    s = WalkingController(robot).tick(0.002, BaseCommand(0.3, 0.0, 0.0))
    enc = TickMessages(list(robot.joint_names), list(robot.feet), "flat")
    t = Timing(period=0.002, dt=0.002, compute=1e-4, lateness=0.0, missed=0, missed_total=0, ticks_total=0)
    dq = np.zeros(robot.n_joints)
    last: list[bytes] = []

    def fill(k: int) -> None:
        c = LoopCounters(rejected=k, last_error=f"bad command {k:088d}", last_fault=f"fault {k:094d}")
        enc.joints(k, s, dq, 0.002, k)
        last[:] = [enc.state(k, s, f"{k:0100d}", k, False, c, t, k)]

    growth = _growth(fill)
    assert growth < GROWTH_LIMIT_MIB, f"{growth:.1f} MiB more after {FILLS} fills"
    assert stream_pb2.RobotState.FromString(last[0]).last_error == f"bad command {FILLS - 1:088d}"
