"""Faults of the serving loops, in process over a real router: never silent, never mistaken for a
bad command.

* A tick that raises is a *tick fault*: counted in ``RobotState.tick_faults`` with ``last_fault``,
  apart from rejected commands; the loop goes on with the last setpoints.
* A loop whose every tick fails for ``FAULT_LIMIT_S`` dies: it says why, withdraws its liveliness
  token and calls ``on_fault`` (``wbik serve``'s stream worker then exits and is restarted).
* The solve worker whose query channel fails while serving does the same.

The faults come from a real WalkingController whose ``tick`` is made to raise (the controller
itself is not replaced), and from the solve queryable undeclared under the running worker.
"""

from __future__ import annotations

import threading

import pytest
import zenoh

from helpers import Collector, wait_until
from wbik.core import load_robot
from wbik.core.walking import WalkingController
from wbik.server.service import IKService
from wbik.server.stream import FAULT_LIMIT_S, StreamOptions, StreamService
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import stream_pb2


class FailingTicks(WalkingController):
    """The real controller; ``tick`` raises while ``failures`` is positive (or for ever when None)."""

    def __init__(self, robot):
        super().__init__(robot)
        self.failures = 0

    def tick(self, dt, command=None, measurement=None, measurement_age=None):
        if self.failures is None or self.failures > 0:
            if self.failures:
                self.failures -= 1
            raise FloatingPointError("injected: the plan went non-finite")
        return super().tick(dt, command, measurement, measurement_age)


def _tokens(session, key):
    return [str(r.ok.key_expr) for r in session.liveliness().get(key, timeout=2.0) if r.ok is not None]


@pytest.fixture
def sessions(router):
    serve = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    watch = zenoh.open(ZenohOptions(mode="client", connect=[router]).to_config())
    yield serve, watch
    watch.close()
    serve.close()


def test_tick_faults_are_counted_apart_and_a_loop_failing_for_good_dies_loudly(sessions, caplog):
    serve, watch = sessions
    robot = load_robot("go1")
    ctl = FailingTicks(robot)
    died = threading.Event()
    why = []
    stream = StreamService(serve, robot, options=StreamOptions(rate=200.0, idle_rate=0),
                           controller=ctl, instance="inst-1",
                           on_fault=lambda text: (why.append(text), died.set()))
    try:
        states = Collector(watch, "wbik/go1/state", stream_pb2.RobotState)
        assert states.wait(lambda m: True, 30.0) is not None
        assert wait_until(lambda: _tokens(watch, "wbik/go1/alive/*/stream") == ["wbik/go1/alive/inst-1/stream"], 30.0)
        ctl.failures = 3
        s = states.wait(lambda m: m.tick_faults == 3, 30.0)
        assert s is not None, states.latest()
        assert "FloatingPointError: injected" in s.last_fault and s.rejected_commands == 0 and s.last_error == ""
        ticks = s.tick
        assert states.wait(lambda m: m.tick > ticks + 20, 30.0), "the loop did not go on after the faults"
        assert "tick fault #1" in caplog.text and "FloatingPointError" in caplog.text  # with its traceback
        ctl.failures = None  # every tick fails from now on
        assert died.wait(30 * FAULT_LIMIT_S), "a loop whose every tick fails was not declared dead"
        assert "every tick failed" in why[0] and stream.failed
        assert wait_until(lambda: _tokens(watch, "wbik/go1/alive/*/stream") == [], 30.0), "the dead loop's token stayed"
        assert "walking loop of go1 died" in caplog.text
    finally:
        stream.close()


def test_a_solve_worker_whose_channel_fails_dies_loudly_and_withdraws_its_token(sessions, caplog):
    serve, watch = sessions
    died = threading.Event()
    service = IKService(serve, load_robot("go1"), instance="inst-2", on_fault=lambda text: died.set())
    try:
        assert wait_until(lambda: _tokens(watch, "wbik/go1/alive/*") == ["wbik/go1/alive/inst-2"], 30.0)
        service._queryable.undeclare()  # the channel closes under the serving worker
        assert died.wait(30.0), "the worker ended without a word"
        assert service.failed and "solve worker of wbik/go1/solve died" in caplog.text
        assert wait_until(lambda: _tokens(watch, "wbik/go1/alive/*") == [], 30.0), (
            "the token stayed after the worker died"
        )
    finally:
        service.close()
