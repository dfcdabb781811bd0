"""What `wbik walk` and `wbik feet` say the robot did, and what they do on Ctrl-C, as the real commands.

In closed loop they report the estimate (where the robot is), in open loop the plan, saying which;
a fall is exit 1; `wbik walk --resume` sends the explicit resume a fallen robot waits for. The
walking stream is stood in for by RobotStates published on a real router (the loop's own fall
detection is not needed to test the reporting). Ctrl-C is a SIGINT sent to the real process
driving a real `wbik serve`: a stop reaches the stream, the summary so far is printed, exit 130.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import threading
import time

import pytest
import zenoh

from helpers import USER_ENV, WBIK, Collector, wait_until
from test_walk_feet_info import wbik
from wbik.v1 import stream_pb2

from wbik_client import protocol
from wbik_client.cli_support import Exit

MOVED = re.compile(r"the (robot|plan) moved the base (\d+\.\d+) m and turned it (-?\d+)° \(([^)]*)\)")


class FakeStream:
    """RobotStates and JointSetpoints at 200 Hz on a real router, each state made by ``make(t,
    commands)`` (t: seconds since start; commands: the BaseCommands received so far)."""

    def __init__(self, router: str, make):
        self.make, self.commands, self.feet = make, [], []
        self.session = zenoh.open(protocol.session_config("peer", connect=[router]))
        self._subs = [self.session.declare_subscriber(protocol.cmd_base("go1"), self._on_cmd),
                      self.session.declare_subscriber(protocol.cmd_feet("go1"), self._on_feet)]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_cmd(self, sample) -> None:
        self.commands.append(stream_pb2.BaseCommand.FromString(sample.payload.to_bytes()))

    def _on_feet(self, sample) -> None:
        self.feet.append(stream_pb2.FeetCommand.FromString(sample.payload.to_bytes()))

    def _run(self) -> None:
        pub, jpub = (self.session.declare_publisher(protocol.state("go1")),
                     self.session.declare_publisher(protocol.joints("go1")))
        t0, k = time.monotonic(), 0
        while not self._stop.is_set():
            st = self.make(time.monotonic() - t0, list(self.commands))
            st.tick = k
            pub.put(st.SerializeToString())
            jpub.put(stream_pb2.JointSetpoints(tick=k).SerializeToString())
            k += 1
            time.sleep(0.005)

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(10)
        self.session.close()


def pose(p, x: float, yaw: float = 0.0) -> None:
    p.position.x, p.position.z = x, 0.27
    p.orientation.z, p.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)


def closed_state(t: float, plan_speed: float, robot_speed: float) -> stream_pb2.RobotState:
    st = stream_pb2.RobotState(mode=stream_pb2.LOOP_MODE_CLOSED, gait="trot")
    pose(st.base, plan_speed * t)
    pose(st.base_estimate, robot_speed * t)
    return st


@pytest.fixture
def fake(router):
    made = []

    def start(make):
        made.append(FakeStream(router, make))
        return made[-1]

    yield start
    for f in made:
        f.close()


def test_walk_in_closed_loop_reports_where_the_estimate_went_not_the_plan(router, fake):
    """The plan runs away at 1 m/s (as when the robot is thrown over), the robot makes 0.2 m/s."""
    fake(lambda t, _: closed_state(t, 1.0, 0.2))
    out = wbik("walk", "--connect", router, "--vx", "0.3", "--duration", "1.5")
    assert out.returncode == 0, out.stderr
    moved = MOVED.findall(out.stdout)
    assert [(who, what) for who, _, _, what in moved] == [("robot", "measured: closed loop, the estimate")], out.stdout
    assert 0.2 * 1.4 < float(moved[0][1]) < 0.2 * 1.9, out.stdout  # 1.5 s and the stop's 0.16 s at 0.2 m/s


@pytest.mark.parametrize("rate", [0.0, 0.5])
def test_walk_reports_the_net_turn_not_the_trunks_rocking(router, fake, rate):
    """A trot rocks the trunk in yaw (here ±0.05 rad at 4 Hz): summed as |Δψ| that read "turned it 36°" for a
    straight walk. The summary's turn is the net heading change: ~0° straight, the yaw rate × time turning."""
    def make(t, _):
        st = closed_state(t, 0.3, 0.3)
        pose(st.base_estimate, 0.3 * t, rate * t + 0.05 * math.sin(2 * math.pi * 4.0 * t))
        return st

    fake(make)
    out = wbik("walk", "--connect", router, "--vx", "0.3", "--duration", "1.5")
    assert out.returncode == 0, out.stderr
    moved = MOVED.findall(out.stdout)
    assert len(moved) == 1 and moved[0][0] == "robot", out.stdout
    seen = float(moved[0][1]) / 0.3  # s of the fake's states the walk summed (its base moves 0.3 m/s)
    assert abs(float(moved[0][2]) - math.degrees(rate * seen)) <= 6.0, out.stdout  # ± the rocking's 2.9°, rounding


def test_walk_in_open_loop_reports_the_plan_and_says_so(router, fake):
    def make(t, _):
        st = stream_pb2.RobotState(mode=stream_pb2.LOOP_MODE_OPEN, gait="trot")
        pose(st.base, 0.5 * t)
        return st

    fake(make)
    out = wbik("walk", "--connect", router, "--vx", "0.3", "--duration", "1")
    assert out.returncode == 0, out.stderr
    moved = MOVED.findall(out.stdout)
    assert [(who, what) for who, _, _, what in moved] == [("plan", "open loop: no measurements, the plan only")]
    assert 0.5 * 0.9 < float(moved[0][1]) < 0.5 * 1.4, out.stdout


def test_walk_exits_1_when_the_robot_fell_and_says_why(router, fake):
    def make(t, _):
        if t < 0.5:
            return closed_state(t, 0.3, 0.3)
        st = stream_pb2.RobotState(mode=stream_pb2.LOOP_MODE_FALLEN, fall_reason="roll 1.31 rad beyond 0.8 rad")
        pose(st.base, 0.15)
        pose(st.base_estimate, 0.15)
        return st

    fake(make)
    out = wbik("walk", "--connect", router, "--vx", "0.3", "--duration", "1.5")
    assert out.returncode == Exit.NOT_MET, out.stderr
    assert "; the robot fell (roll 1.31 rad beyond 0.8 rad)" in out.stdout
    assert out.stderr.count("\n") == 1 and "wbik walk: error: the robot fell (roll 1.31 rad" in out.stderr
    assert "wbik walk --resume" in out.stderr


def test_walk_resume_sends_the_explicit_resume_and_waits_for_the_loop_to_leave_fallen(router, fake):
    def make(t, commands):
        resumed = any(c.resume for c in commands)
        st = stream_pb2.RobotState(mode=stream_pb2.LOOP_MODE_OPEN if resumed else stream_pb2.LOOP_MODE_FALLEN,
                                   fall_reason="" if resumed else "trunk 0.09 m above the ground")
        st.base.orientation.w = 1.0
        return st

    stream = fake(make)
    out = wbik("walk", "--connect", router, "--resume")
    assert out.returncode == 0, out.stderr
    assert "wbik walk: resumed: the loop is open" in out.stdout
    resumes = [c for c in stream.commands if c.resume]
    assert resumes and all(c.vx == c.vy == c.wz == 0 and c.gait == "stand" for c in resumes)
    stream.close()
    # a robot that stays fallen: exit 1, the reason
    fallen = fake(lambda t, _: stream_pb2.RobotState(mode=stream_pb2.LOOP_MODE_FALLEN, fall_reason="tilt"))
    out = wbik("walk", "--connect", router, "--resume", "--wait", "1")
    assert out.returncode == Exit.NOT_MET and "still says it fell after 1 s of resume commands (tilt)" in out.stderr
    assert any(c.resume for c in fallen.commands)


def test_feet_in_closed_loop_report_the_measured_feet(router, fake):
    """The plan's foot is on its target; the robot's, by its estimate, 30 mm short: not reached."""
    def make(t, _):
        st = closed_state(0.0, 0.0, 0.0)
        f = st.feet.add(frame="FL_foot", contact=False)
        f.position.x, f.position.y, f.position.z = 0.25, 0.13, 0.08
        f.measured_position.x, f.measured_position.y, f.measured_position.z = 0.22, 0.13, 0.08
        return st

    fake(make)
    out = wbik("feet", "--connect", router, "--foot", "FL_foot=0.25,0.13,0.08", "--duration", "0.3")
    assert out.returncode == Exit.NOT_MET, out.stderr
    assert ("wbik feet: FL_foot at (+0.2200, +0.1300, +0.0800), 30.0 mm from its target (measured: closed loop, "
            "the estimate)") in out.stdout
    assert "a foot stayed 30.0 mm from its target" in out.stderr


def _interrupt(argv: list[str], ready) -> subprocess.CompletedProcess:
    """Run ``wbik ARGV``, SIGINT it once ``ready()`` holds, and return what it did."""
    proc = subprocess.Popen([WBIK, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=USER_ENV)
    try:
        assert wait_until(ready, 30.0), "the command never took effect"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


@pytest.mark.slow
def test_ctrl_c_in_walk_stops_the_robot_prints_the_summary_and_exits_130(served):
    ep, _ = served
    with zenoh.open(protocol.client_config([ep])) as s:
        states = Collector(s, protocol.state("go1"), stream_pb2.RobotState)
        commands = Collector(s, protocol.cmd_base("go1"), stream_pb2.BaseCommand)
        out = _interrupt(["walk", "--connect", ep, "--vx", "0.4", "--duration", "30"],
                         lambda: (m := states.latest()) is not None and m.base_velocity.x > 0.2)
        assert out.returncode == Exit.INTERRUPTED, out.stderr
        assert MOVED.search(out.stdout) and "commands sent" in out.stdout  # the summary so far
        assert out.stderr.strip() == "wbik walk: interrupted: the robot was sent a stop"
        last = commands.latest()
        assert last.gait == "stand" and last.vx == last.vy == last.wz == 0.0
        # the stream acts on the stop, not on a command timeout: decelerating at once
        stop_seq = last.sequence
        assert wait_until(lambda: any(m.command_sequence == stop_seq and not m.command_timed_out
                                      for m in states.snapshot()), 2.0)
        assert states.wait(lambda m: abs(m.base_velocity.x) < 0.01, 10.0) is not None


@pytest.mark.slow
def test_ctrl_c_in_feet_puts_the_feet_back_prints_where_they_got_and_exits_130(served):
    ep, _ = served
    with zenoh.open(protocol.client_config([ep])) as s:
        states = Collector(s, protocol.state("go1"), stream_pb2.RobotState)
        feet = Collector(s, protocol.cmd_feet("go1"), stream_pb2.FeetCommand)
        out = _interrupt(["feet", "--connect", ep, "--relative", "--foot", "FL_foot=0,0,0.06", "--duration", "30"],
                         lambda: (m := states.latest()) is not None and not m.feet[0].contact)
        assert out.returncode == Exit.INTERRUPTED, out.stderr
        assert re.search(r"wbik feet: FL_foot at \(.*\), \d+\.\d mm from its target \(planned: open loop", out.stdout)
        assert out.stderr.strip() == "wbik feet: interrupted: the feet were sent back down"
        assert len(feet.latest().feet) == 0  # the empty command: the feet go back down
        assert states.wait(lambda m: all(f.contact for f in m.feet), 5.0) is not None


@pytest.mark.slow
def test_a_real_fall_is_exit_1_with_the_loops_reason(served):
    """`wbik serve`, `wbik sim` pushing the trotting Go1 over (600 N sideways for 0.1 s) and `wbik walk`,
    each its own process: the walk reports the fall with the loop's reason and exits 1. (Whether a
    resume then stands the robot up depends on how it lies: the states the resume test publishes
    decide that one.)"""
    ep, _ = served
    sim = subprocess.Popen([WBIK, "sim", "--connect", ep, "--view", "none", "--no-cpu-latency",
                            "--push", "3,0,600,0,0.1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           env=USER_ENV)
    try:
        assert "wbik sim: go1" in sim.stdout.readline()
        walk = wbik("walk", "--connect", ep, "--vx", "0.2", "--duration", "6")
        assert walk.returncode == Exit.NOT_MET, walk.stderr
        reason = re.search(r"; the robot fell \((.+)\)$", walk.stdout.strip())
        assert reason and "(measured: closed loop, the estimate)" in walk.stdout, walk.stdout
        assert walk.stderr.count("\n") == 1 and f"the robot fell ({reason.group(1)})" in walk.stderr
    finally:
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=30)
