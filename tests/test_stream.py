"""The streaming walking service in real time, over a real in-process Zenoh router, read back from MCAP."""

from __future__ import annotations

import time

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from helpers import Collector, wait_until
from wbik.core.walking import WalkingController
from wbik.server.app import AppOptions, ServiceApp
from wbik.server.cli.log import log_info
from wbik.server.mcaplog.reading import read_log
from wbik.server.stream import CommandError, StreamOptions, decode_base_command, decode_feet_command
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import log_pb2, stream_pb2


@pytest.fixture
def stream_app(router, tmp_path):
    opts = AppOptions(robot="go1", zenoh=ZenohOptions(mode="peer", connect=[router]),
                      log_path=str(tmp_path / "stream.mcap"),
                      stream=StreamOptions(rate=500.0, cmd_timeout=0.3))
    app = ServiceApp(opts)
    yield app
    app.close()


def test_stream_walks_on_commands_times_out_and_logs(router, stream_app, tmp_path):
    session = zenoh.open(ZenohOptions(mode="client", connect=[router]).to_config())
    try:
        states = Collector(session, "wbik/go1/state", stream_pb2.RobotState)
        joints = Collector(session, "wbik/go1/joints", stream_pb2.JointSetpoints)
        assert states.wait(lambda m: True, 10.0) is not None, "no state published"
        assert states.latest().gait == "stand" and states.latest().command_timed_out

        pub = session.declare_publisher("wbik/go1/cmd/base")
        x0 = states.latest().base.position.x
        seq = 0
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            seq += 1
            cmd = stream_pb2.BaseCommand(sequence=seq, vx=0.3, gait="trot")
            cmd.client_stamp.FromNanoseconds(time.time_ns())
            pub.put(cmd.SerializeToString())
            time.sleep(0.05)
        s = states.wait(lambda m: m.command_sequence == seq, 10.0)  # the last command reaches the loop
        assert s is not None, f"the loop never used command {seq}: {states.latest().command_sequence}"
        assert s.gait == "trot" and not s.command_timed_out
        assert s.base.position.x - x0 > 0.15
        assert s.base_velocity.x == pytest.approx(0.3, abs=1e-9)
        seen_contacts = {tuple(f.contact for f in m.feet) for m in list(states.items)[-300:]}
        assert (True, False, False, True) in seen_contacts and (False, True, True, False) in seen_contacts

        # A bad command is counted and reported; the loop goes on.
        garbage = b"\xff\xff not a protobuf"
        pub.put(garbage)
        bad = stream_pb2.BaseCommand(sequence=seq + 1, vx=float("nan"))
        pub.put(bad.SerializeToString())
        s = states.wait(lambda m: m.rejected_commands >= 2, 10.0)
        assert s is not None and "finite" in s.last_error
        assert s.tick_faults == 0 and s.last_fault == ""  # refused commands are not faults of the loop

        # No more commands: after the timeout it decelerates, then stands with every foot down.
        s = states.wait(lambda m: m.command_timed_out, 10.0)
        assert s is not None
        s = states.wait(
            lambda m: m.gait == "stand" and all(f.contact for f in m.feet) and m.base_velocity.x == 0.0, 15.0)
        assert s is not None, states.latest()

        j = joints.latest()
        assert len(j.positions) == 12 and j.joint_names[0] == "FL_hip_joint"
        ticks = [m.tick for m in list(joints.items)]
        assert all(b > a for a, b in zip(ticks, ticks[1:]))
        t = states.latest().timing
        assert t.period == pytest.approx(0.002) and t.ticks_total > 500
    finally:
        session.close()
    stream_app.close()

    received = {m.tick for m in states.snapshot()}
    with open(tmp_path / "stream.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        counts: dict[str, int] = {}
        last_state = None
        commands, rejected, logged = [], [], set()
        for _, channel, _, msg in reader.iter_decoded_messages(topics=["/wbik/go1/state", "/wbik/go1/joints",
                                                                       "/wbik/go1/cmd/base",
                                                                       "/wbik/go1/cmd/base/rejected"]):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/wbik/go1/state":
                last_state = msg
                logged.add(msg.tick)
            elif channel.topic == "/wbik/go1/cmd/base":
                commands.append(msg.sequence)
            elif channel.topic == "/wbik/go1/cmd/base/rejected":
                rejected.append(msg)
    assert counts["/wbik/go1/state"] == counts["/wbik/go1/joints"]
    assert received <= logged, "a tick published to a subscriber is missing from the log"
    assert commands[:5] == [1, 2, 3, 4, 5] and len(commands) >= seq - 2
    assert last_state.gait == "stand" and len(last_state.feet) == 4
    # every refused command is in the log, byte for byte, with its reason
    assert [r.payload for r in rejected] == [garbage, bad.SerializeToString()]
    assert "does not decode" in rejected[0].reason and rejected[0].sequence == 0
    assert "finite" in rejected[1].reason and rejected[1].sequence == seq + 1 and rejected[1].key == "wbik/go1/cmd/base"
    info = log_info([tmp_path / "stream.mcap"])["commands"]["/wbik/go1/cmd/base"]
    assert info == {"received": len(commands) + 2, "accepted": len(commands), "rejected": 2,
                    "reasons": {rejected[0].reason: 1, rejected[1].reason: 1}}


def test_stream_command_decoding_rejects_bad_input():
    msg, cmd = decode_base_command(stream_pb2.BaseCommand(vx=0.2, height=0.25, gait="walk").SerializeToString())
    assert cmd.vx == 0.2 and cmd.height == 0.25 and cmd.roll is None and cmd.gait == "walk"
    with pytest.raises(CommandError, match="gait"):
        decode_base_command(stream_pb2.BaseCommand(gait="gallop").SerializeToString())
    with pytest.raises(CommandError):
        decode_base_command(b"\x08")
    fc = stream_pb2.FeetCommand()
    fc.feet.add(frame="FL_foot").position.z = 0.1
    _, feet = decode_feet_command(fc.SerializeToString(), ("FL_foot", "FR_foot"))
    np.testing.assert_allclose(feet["FL_foot"], [0, 0, 0.1])
    fc.feet.add(frame="tail")
    with pytest.raises(CommandError, match="unknown foot"):
        decode_feet_command(fc.SerializeToString(), ("FL_foot", "FR_foot"))


def test_stream_options_are_validated():
    for bad in (StreamOptions(rate=0), StreamOptions(cmd_timeout=-1), StreamOptions(gait="gallop"),
                StreamOptions(apex_height=-0.1), StreamOptions(stride_duration=0.0)):
        with pytest.raises(ValueError):
            bad.validate()


def test_the_swing_apex_default_is_one_number():
    """wbik serve's --apex, the stream's options and the controller's options start from the same apex."""
    import argparse

    from wbik.core.walking import WalkingOptions
    from wbik.server.cli.serve import stream_args

    p = argparse.ArgumentParser()
    stream_args(p)
    assert p.parse_args([]).apex == StreamOptions().apex_height == WalkingOptions().apex_height


def test_a_biped_walks_refuses_what_it_cannot_follow_and_stops_on_the_timeout(router, tmp_path):
    """Talos streams its biped gait: a velocity command walks it (single and double supports, the
    ZMP inside the support with the plan's margin, footsteps ahead); a four-legged gait and a
    velocity outside its envelope are refused with the controller's own reasons, counted, and
    logged on cmd/base/rejected; when the commands stop it stops in double support."""
    from wbik.core import load_robot
    from wbik.core.walking import BaseCommand
    from wbik.core.walking.factory import make_controller

    ctl = make_controller(load_robot("talos"))
    reasons = []
    for bad in (BaseCommand(gait="trot"), BaseCommand(vx=0.9)):
        with pytest.raises(ValueError) as refused:
            ctl.check_command(bad)
        reasons.append(str(refused.value))
    path = tmp_path / "talos.mcap"
    app = ServiceApp(AppOptions(robot="talos", zenoh=ZenohOptions(mode="peer", connect=[router]),
                                log_path=str(path), log_visuals=False,
                                stream=StreamOptions(rate=200.0, cmd_timeout=0.3, idle_rate=0)))
    session = zenoh.open(ZenohOptions(mode="client", connect=[router]).to_config())
    try:
        states = Collector(session, "wbik/talos/state", stream_pb2.RobotState)
        first = states.wait(lambda m: True, 30.0)
        assert first is not None and first.support == "stand" and [f.contact for f in first.feet] == [True, True]
        pub = session.declare_publisher("wbik/talos/cmd/base")
        # the stream's subscriber is known: nothing sent is lost
        assert wait_until(lambda: pub.matching_status.matching, 30.0)
        refused = [stream_pb2.BaseCommand(sequence=1, gait="trot"), stream_pb2.BaseCommand(sequence=2, vx=0.9)]
        for m in refused:
            pub.put(m.SerializeToString())
        s = states.wait(lambda m: m.rejected_commands == 2, 30.0)
        assert s is not None, states.latest()
        assert s.last_error == reasons[1] and s.tick_faults == 0 and s.support == "stand"
        walk = stream_pb2.BaseCommand(sequence=3, vx=0.2)
        deadline = time.monotonic() + 60.0
        seen = set()
        margin = app.stream.controller.options.zmp_margin
        while time.monotonic() < deadline and not {"left", "right", "double"} <= seen:
            pub.put(walk.SerializeToString())
            m = states.wait(lambda m: m.command_sequence == 3, 0.05)
            # (a state of a timeout, the commands late on a loaded machine, stops or slows the walk)
            if m is not None and not m.command_timed_out:
                seen.add(m.support)
                if m.support in ("left", "right"):
                    assert m.zmp_margin >= margin - 1e-9 and len(m.footsteps) >= 1
                    assert [f.contact for f in m.feet].count(True) == 1 and m.base_velocity.x > 0
        assert {"left", "right", "double"} <= seen, seen
        s = states.wait(lambda m: m.command_timed_out and m.support == "stand", 60.0)  # commands stopped
        assert s is not None, states.latest()
        assert all(f.contact for f in s.feet) and s.base_velocity.x == 0.0 and not s.ik_failed
        assert s.base.position.x > 0.05 and s.rejected_commands == 2 and s.tick_faults == 0
    finally:
        session.close()
        app.close()
    rejected = [m for m in read_log(path).messages if m.topic == "/wbik/talos/cmd/base/rejected"]
    recs = [log_pb2.RejectedMessage.FromString(m.data) for m in rejected]
    assert [r.payload for r in recs] == [m.SerializeToString() for m in refused]
    assert [r.sequence for r in recs] == [1, 2] and [r.reason for r in recs] == reasons
    info = log_info([path])["commands"]["/wbik/talos/cmd/base"]
    assert info["rejected"] == 2 and info["accepted"] >= 1


class RecordingController(WalkingController):
    """The real controller, keeping every state it returns; with ``infeasible`` set it carries two
    hard foot tasks that contradict each other (added and removed on the loop's own thread), so
    its IK step really fails."""

    def __init__(self, robot):
        super().__init__(robot)
        self.states: list = []
        self.infeasible = False
        self._extra: list = []

    def tick(self, dt, command=None, measurement=None, measurement_age=None):
        from wbik.core import Configuration
        from wbik.core.tasks import FramePositionTask

        if self.infeasible and not self._extra:
            p = Configuration(self.robot, self.q).position("FL_foot")
            self._extra = [FramePositionTask("FL_foot", p + [0.5, 0, 0], hard=True),
                           FramePositionTask("FL_foot", p - [0.5, 0, 0], hard=True)]
            self._extra[1].name = "FL_foot_again"
            for t in self._extra:
                self.ik.solver.add_task(t)
        elif not self.infeasible and self._extra:
            for t in self._extra:
                self.ik.solver.remove_task(t)
            self._extra = []
        s = super().tick(dt, command, measurement, measurement_age)
        self.states.append(s)
        return s


def test_setpoints_carry_the_motor_command_and_the_state_an_ik_failure(router):
    from wbik.core import load_robot
    from wbik.server.stream import StreamService

    robot = load_robot("go1")
    ctl = RecordingController(robot)
    serve = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    watch = zenoh.open(ZenohOptions(mode="client", connect=[router]).to_config())
    stream = StreamService(serve, robot, options=StreamOptions(rate=100.0, idle_rate=0), controller=ctl)
    try:
        joints = Collector(watch, "wbik/go1/joints", stream_pb2.JointSetpoints)
        states = Collector(watch, "wbik/go1/state", stream_pb2.RobotState)
        assert joints.wait(lambda m: m.tick > 5, 30.0) is not None
        for j in joints.snapshot()[-3:]:
            m = ctl.states[j.tick - 1].motor  # the tick-th state the controller returned
            assert list(j.positions) == m.q.tolist() and list(j.velocities) == m.dq.tolist()
            # open loop (nothing measured): positions and velocities only, as a position stream always
            # was; torques and gains come with a closed loop (tests/test_stream_measured.py)
            assert not j.torques and not j.kp and not j.kd
        ok = states.latest()
        assert not ok.ik_failed and ok.ik_message == ""
        ctl.infeasible = True
        s = states.wait(lambda m: m.ik_failed, 30.0)
        assert s is not None, states.latest()
        assert s.ik_message == ctl.states[s.tick - 1].step.message and s.ik_message and s.tick_faults == 0
        j = joints.wait(lambda m: m.tick > s.tick, 30.0)
        held = ctl.states[j.tick - 2].q[robot.idx_q]
        assert list(j.positions) == held.tolist() and not any(j.velocities)  # the last setpoints, held
        ctl.infeasible = False
        assert states.wait(lambda m: not m.ik_failed and m.tick > j.tick, 30.0) is not None
    finally:
        stream.close()
        watch.close()
        serve.close()


class SlowController(WalkingController):
    """The real controller, every tick taking one and a half periods of a 100 Hz loop."""

    def tick(self, dt, command=None, measurement=None, measurement_age=None):
        time.sleep(0.015)
        return super().tick(dt, command, measurement, measurement_age)


def test_a_loop_that_misses_its_ticks_says_so_and_what_helps(router, monkeypatch, caplog):
    """A walking loop whose ticks overrun their slots (a starved CPU) warns with the share it missed and the
    tick's time against the period, and names the remedies (a CPU of its own, a real-time priority)."""
    import logging

    import wbik.server.stream as stream_mod
    from wbik.core import load_robot
    from wbik.server.stream import StreamService

    monkeypatch.setattr(stream_mod, "MISSED_WINDOW_S", 0.5)
    robot = load_robot("go1")
    serve = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    stream = StreamService(serve, robot, options=StreamOptions(rate=100.0, idle_rate=0),
                           controller=SlowController(robot))

    def warnings():
        return [r.getMessage() for r in caplog.records if "of its ticks" in r.getMessage()]

    try:
        with caplog.at_level(logging.WARNING, logger="wbik.stream"):
            assert wait_until(warnings, 20.0)
            start = stream.ticks
            assert wait_until(lambda: stream.ticks - start > 150, 20.0)   # three windows more
    finally:
        stream.close()
        serve.close()
    line = warnings()[0]
    share = float(line.split("missed ")[1].split(" %")[0])
    assert share > 10.0, line   # a slot in three when the sleeps are on time, more on a busy machine
    assert "of the 10.00 ms period" in line and "--stream-priority" in line and "--stream-cpus" in line
    assert len(warnings()) == 1   # at most one per MISSED_WARN_INTERVAL_S (30 s)
