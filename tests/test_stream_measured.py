"""The walking stream closed over the network: ``wbik serve`` as users start it, a simulated Go1
(``wbik.sim.SimNode``: setpoints in, RobotMeasurement out on ``wbik/<ns>/measured``) and a client
commanding 0.3 m/s. The stream switches to closed loop, reports its estimate, sends torques and
gains, and the simulated robot walks; bad measurements are counted and the loop goes on.

Everything here runs in real time on the machine's clock, so a loaded machine may starve the
simulator or the loop for a while; these tests assert the wiring (modes, counts, fields, the log)
and that the robot and its estimate go forward. How fast and how accurately it walks is asserted
deterministically in lockstep (``test_closed_loop.py``)."""

from __future__ import annotations

import logging
import time

import pytest
import zenoh
from mcap.reader import make_reader

from conftest import free_port
from helpers import Collector, wait_until
from test_faults_process import start_serve, stop
from wbik.core import load_robot
from wbik.server.measurement_codec import encode_measurement
from wbik.server.stream import StreamOptions, StreamService
from wbik.server.zenoh_config import ZenohOptions
from wbik.sim import Simulation
from wbik.sim.node import SimNode
from wbik.v1 import stream_pb2

from wbik_client import protocol as keyexprs


@pytest.mark.slow
def test_closed_loop_over_zenoh(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    logs = tmp_path / "logs"
    proc = start_serve(endpoint, logs)
    sim_session = zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())
    client = zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())
    try:
        states = Collector(client, keyexprs.state("go1"), stream_pb2.RobotState)
        joints = Collector(client, keyexprs.joints("go1"), stream_pb2.JointSetpoints)
        assert states.wait(lambda m: True, 20.0) is not None, "no state published"
        assert states.latest().mode == stream_pb2.LOOP_MODE_OPEN  # nothing measured yet
        sim = Simulation.for_robot("go1")
        with SimNode(sim, sim_session, "go1", rate=500.0) as node:  # real time, as `wbik sim` runs by default
            s = states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED, 20.0)
            assert s is not None, f"never closed the loop: {states.latest().measurement}"
            assert s.measurement.received > 0 and s.HasField("base_estimate")
            x0 = node.truth().base_position[0]
            pub = client.declare_publisher(keyexprs.cmd_base("go1"))
            bad = client.declare_publisher(keyexprs.measured("go1"))
            assert wait_until(lambda: bad.matching_status.matching, 10.0, 0.01)  # else the put may go nowhere
            bad.put(b"\xff not a measurement")
            t_end, seq = time.monotonic() + 4.0, 0
            while time.monotonic() < t_end:
                seq += 1
                pub.put(stream_pb2.BaseCommand(sequence=seq, vx=0.3, gait="trot").SerializeToString())
                time.sleep(0.05)
            moved = node.truth().base_position[0] - x0
            walk = [m for m in states.snapshot() if m.tick > s.tick]
            assert node.stats.setpoints > 500
        assert moved > 0.1, f"the simulated robot moved {moved:.2f} m in 4 s at 0.3 m/s"
        # The simulator runs in real time in this process: a measurement late by more than the 50 ms
        # timeout opens the loop for a tick or two (the scheduler's choice, not the stream's), so
        # the loop must be closed for most of the walk, not at its last tick.
        closed = [m for m in walk if m.mode == stream_pb2.LOOP_MODE_CLOSED]
        assert len(closed) > 0.5 * len(walk), f"closed for {len(closed)} of the walk's {len(walk)} states"
        last = closed[-1]
        assert last.measurement.rejected >= 1 and "decode" in last.measurement.last_error
        assert last.rejected_commands == 0  # a bad measurement is not a rejected command
        assert last.tick_faults == 0, last.last_fault
        went = last.base_estimate.position.x - s.base_estimate.position.x
        assert went > 0.1, f"the estimate moved {went:.2f} m while the robot walked {moved:.2f} m"
        # the latest setpoints of a closed-loop tick (the latest of all may be open loop already: the
        # simulator stopped above, and 50 ms later the loop opens)
        closed_ticks = {m.tick for m in closed}
        j = next(m for m in reversed(joints.snapshot()) if m.tick in closed_ticks)
        assert len(j.torques) == len(j.kp) == len(j.kd) == len(j.joint_names) == 12
        assert max(j.kp) > 0 and any(abs(t) > 0.1 for t in j.torques)
        # measurements stop: the loop goes open again
        s = states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_OPEN, 10.0)
        assert s is not None and s.measurement.stale > 0
    finally:
        client.close()
        sim_session.close()
        stop(proc)
    (log,) = logs.glob("*.mcap")
    with open(log, "rb") as f:
        topics = {ch.topic for _, ch, _ in make_reader(f).iter_messages()}
    assert "/wbik/go1/measured" in topics and "/wbik/go1/measured/rejected" in topics


def test_a_short_measurement_gap_keeps_the_estimate_and_a_long_one_restarts_it(router, caplog):
    """Measurements that stop for less than ``estimate_hold`` and come back continue the estimate
    (the robot did not jump to where the plan is); after a longer gap the estimate starts again at
    the plan. Either way the loop is open while nothing fresh comes.

    The sender is a real-time thread of this process: a hiccup of the machine can make the loop go
    open and closed again in between, which the stream rightly logs as a short gap. So the timeout
    is 50 sends long, and what is asserted is that the short gap restarted nothing and the long gap
    restarted the estimate exactly once, however many short gaps the machine adds."""
    caplog.set_level(logging.INFO, logger="wbik.stream")
    serve = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    watch = zenoh.open(ZenohOptions(mode="client", connect=[router]).to_config())
    robot = load_robot("go1")
    sim = Simulation.for_robot("go1")
    sim.hold(sim.model.q_stand[7:].copy(), kp=100.0, kd=3.0)
    timeout, hold = 0.25, 1.5
    stream = StreamService(serve, robot, options=StreamOptions(rate=200.0, idle_rate=0, measurement_timeout=timeout,
                                                               estimate_hold=hold))
    seq = 0

    def send(seconds: float) -> None:  # the standing robot's measurements at about 200 Hz
        nonlocal seq
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            seq += 1
            sim.step(0.005)
            pub.put(encode_measurement(sim.measure(), sim.model.joint_names, sim.model.feet, seq).SerializeToString())
            time.sleep(0.005)

    def mode_after(t: float) -> int:
        m = states.wait(lambda m: m.stamp.ToNanoseconds() > t * 1e9, 10.0)
        assert m is not None
        return m.mode

    def restarts() -> int:
        return caplog.text.count("closed loop on wbik/go1/measured, the plan anchored on the robot")

    def continued() -> int:
        return caplog.text.count("closed loop, the estimate goes on")

    try:
        states = Collector(watch, keyexprs.state("go1"), stream_pb2.RobotState)
        pub = watch.declare_publisher(keyexprs.measured("go1"), congestion_control=zenoh.CongestionControl.BLOCK)
        assert wait_until(lambda: pub.matching_status.matching, 30.0, 0.01)
        send(0.5)
        assert states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED, 10.0) is not None
        assert restarts() == 1
        # stale after `timeout`, back after `gap`: open for gap - timeout, against the hold of 1.5 s
        for gap, restarted in ((0.6, False), (2.5, True)):
            before_restarts, before_continued = restarts(), continued()
            t_stop = time.time()
            time.sleep(gap)
            assert mode_after(t_stop + timeout + 0.1) == stream_pb2.LOOP_MODE_OPEN  # nothing fresh: open loop
            send(0.3)
            assert states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED, 10.0) is not None
            assert restarts() == before_restarts + (1 if restarted else 0), caplog.text
            if not restarted:
                assert continued() > before_continued, caplog.text
    finally:
        stream.close()
        watch.close()
        serve.close()
