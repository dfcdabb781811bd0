"""`wbik sim` on a real in-process Zenoh router: JointSetpoints in, RobotMeasurement out."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zenoh

from conftest import free_port
from helpers import Collector, wait_until
from wbik.core.robot import load_robot
from wbik.server import cpu_latency
from wbik.server.cpu_latency import CpuLatency
from wbik.server.measurement_codec import MeasurementDecoder
from wbik.server.zenoh_config import ZenohOptions
from wbik.sim import Simulation
from wbik.sim.node import SetpointError, SimNode, setpoints_to_command
from wbik.v1 import measurement_pb2, stream_pb2

from wbik_client import protocol as keyexprs
from wbik_client.cli import main as wbik_main
from wbik_client.protocol import client_config

ROBOT = load_robot("go1")
WBIK = [sys.executable, "-m", "wbik_client.cli"]
ENV = {**os.environ,
       "PYTHONPATH": os.pathsep.join(str(Path(__file__).resolve().parents[1] / d) for d in ("service", "clients"))}
DEADLINE = 30.0  # s, for things that take well under a second


def _setpoints(tick: int, q=None, **fields) -> bytes:
    q = ROBOT.q_stand[7:] if q is None else q
    m = stream_pb2.JointSetpoints(tick=tick, joint_names=ROBOT.joint_names, positions=list(map(float, q)),
                                  velocities=[0.0] * ROBOT.n_joints, **fields)
    return m.SerializeToString()


def _wait_alive(session, ns: str) -> bool:
    def seen():
        return any(True for _ in session.liveliness().get(keyexprs.sim_alive(ns), timeout=1.0))
    return wait_until(seen, DEADLINE, 0.05)


def _publisher_to_sim(session, got: Collector):
    """A publisher of setpoints that the simulator hears from the first one on: a publisher drops
    what it puts until Zenoh has told it of a matching subscriber (and the measurements' first one
    can be lost the same way; the idle simulator sends it again every second), so wait for both;
    and a burst must block, not drop, when a link's queue is full (Zenoh's default drops)."""
    pub = session.declare_publisher(keyexprs.joints("go1"), congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_until(lambda: pub.matching_status.matching, DEADLINE, 0.01)
    assert wait_until(lambda: any(m.sequence == 1 for m in got.snapshot()), DEADLINE, 0.01)
    return pub


def _lockstep_run(router: str, ticks: int) -> list[measurement_pb2.RobotMeasurement]:
    sim_session = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    test = zenoh.open(client_config([router]))
    try:
        got = Collector(test, keyexprs.measured("go1"), measurement_pb2.RobotMeasurement)
        with SimNode(Simulation.for_robot("go1"), sim_session, "go1", lockstep=True):
            assert _wait_alive(test, "go1")
            pub = _publisher_to_sim(test, got)
            kp = [150.0] * ROBOT.n_joints
            for k in range(1, ticks + 1):
                pub.put(_setpoints(k, kp=kp, kd=[3.0] * ROBOT.n_joints, torques=[0.0] * ROBOT.n_joints))
            assert wait_until(lambda: any(m.sequence == ticks + 1 for m in got.snapshot()), DEADLINE)
        got.sub.undeclare()
        # one measurement per sequence (the first one may be published again while the sim is idle)
        return list({m.sequence: m for m in got.snapshot()}.values())
    finally:
        test.close()
        sim_session.close()


def test_lockstep_answers_each_setpoint_with_a_measurement_deterministically(router):
    ticks = 250  # 0.5 s of simulated time
    run1 = _lockstep_run(router, ticks)
    seqs = sorted(m.sequence for m in run1)
    assert seqs[-ticks - 1:] == list(range(1, ticks + 2))
    by_seq = {m.sequence: m for m in run1}
    decoder = MeasurementDecoder(ROBOT.joint_names, ROBOT.feet)
    for seq in (1, 100, ticks + 1):
        m, s = decoder.from_message(by_seq[seq])
        assert s == seq
        assert m.time == pytest.approx((seq - 1) * 0.002, abs=1e-9)  # tick k advanced the physics to k × 2 ms
    last, _ = decoder.from_message(by_seq[ticks + 1])
    assert last.contacts.all()
    np.testing.assert_allclose(last.imu_accel, [0, 0, 9.81], atol=0.3)
    assert np.abs(last.joint_positions - ROBOT.q_stand[7:]).max() < 0.05
    # the same setpoints again: the same measurements, byte for byte
    run2 = _lockstep_run(router, ticks)
    a = [by_seq[s].SerializeToString() for s in range(1, ticks + 2)]
    b2 = {m.sequence: m for m in run2}
    assert a == [b2[s].SerializeToString() for s in range(1, ticks + 2)]


def test_unusable_setpoints_are_counted_and_the_loop_goes_on(router):
    sim_session = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    test = zenoh.open(client_config([router]))
    try:
        got = Collector(test, keyexprs.measured("go1"), measurement_pb2.RobotMeasurement)
        with SimNode(Simulation.for_robot("go1"), sim_session, "go1", lockstep=True) as node:
            assert _wait_alive(test, "go1")
            pub = _publisher_to_sim(test, got)
            pub.put(b"\xff\x00garbage")
            bad = stream_pb2.JointSetpoints(tick=1, joint_names=["nope"] + ROBOT.joint_names[1:],
                                            positions=[0.0] * ROBOT.n_joints)
            pub.put(bad.SerializeToString())
            pub.put(_setpoints(1, kp=[-1.0] * ROBOT.n_joints))
            pub.put(_setpoints(1))
            assert wait_until(lambda: node.stats.setpoints == 1, DEADLINE)
            assert node.stats.rejected == 3 and "kp" in node.stats.last_error
            assert wait_until(lambda: any(m.sequence == 2 for m in got.snapshot()), DEADLINE)
            assert not node.failed.is_set()
    finally:
        test.close()
        sim_session.close()


def test_setpoints_map_by_name_with_documented_defaults():
    names = list(reversed(ROBOT.joint_names))
    q = np.arange(ROBOT.n_joints, dtype=float)
    msg = stream_pb2.JointSetpoints(joint_names=names, positions=q.tolist(), torques=(q * 10).tolist())
    cmd = setpoints_to_command(msg, ROBOT.joint_names, 100.0, 2.0)
    assert cmd.q.tolist() == list(reversed(q.tolist()))
    assert cmd.tau.tolist() == list(reversed((q * 10).tolist()))
    assert (
        cmd.kp.tolist() == [100.0] * ROBOT.n_joints and cmd.kd.tolist() == [2.0] * ROBOT.n_joints and not cmd.dq.any()
    )
    for bad, match in ((stream_pb2.JointSetpoints(joint_names=names[:-1], positions=q[:-1].tolist()), "lack"),
                       (stream_pb2.JointSetpoints(joint_names=names, positions=q.tolist(), kd=[1.0]), "kd"),
                       (stream_pb2.JointSetpoints(positions=q[:3].tolist()), "positions"),
                       (stream_pb2.JointSetpoints(joint_names=names,
                                                  positions=[float("nan")] * ROBOT.n_joints), "finite")):
        with pytest.raises(SetpointError, match=match):
            setpoints_to_command(bad, ROBOT.joint_names, 100.0, 2.0)


def test_real_time_publishes_measurements_on_its_own(router):
    sim_session = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    test = zenoh.open(client_config([router]))
    try:
        got = Collector(test, keyexprs.measured("dog"), measurement_pb2.RobotMeasurement)
        awake = CpuLatency(0, linger_s=0.2)
        with SimNode(Simulation.for_robot("go1"), sim_session, "dog", rate=200.0, cpu_latency=awake):
            assert wait_until(lambda: got.count() >= 20, DEADLINE)
            # the real-time loop keeps the CPUs awake while it runs (where this process may ask)
            assert awake.held if cpu_latency.unavailable() is None else awake.failed == cpu_latency.unavailable()
        assert wait_until(lambda: not awake.held, 5.0)  # stopped: the request lingers out
        awake.close()
        times = [m.stamp.seconds + m.stamp.nanos * 1e-9 for m in got.snapshot()]
        assert all(b > a for a, b in zip(times, times[1:]))
        assert times[1] - times[0] == pytest.approx(0.005, abs=1e-9)  # one control period of physics each
    finally:
        test.close()
        sim_session.close()


def test_wbik_sim_command_in_lockstep_until_its_duration(router):
    proc = subprocess.Popen([*WBIK, "sim", "--lockstep", "--duration", "0.1",
                             "--view", "none", "--connect", router, "--truth"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV)
    test = zenoh.open(client_config([router]))
    try:
        got = Collector(test, keyexprs.measured("go1"), measurement_pb2.RobotMeasurement)
        assert _wait_alive(test, "go1")
        pub = _publisher_to_sim(test, got)
        for k in range(1, 51):
            pub.put(_setpoints(k))
        out, _ = proc.communicate(timeout=DEADLINE * 2)
        assert proc.returncode == 0, out
        assert "50 setpoints applied" in out
        assert wait_until(lambda: any(m.sequence == 51 for m in got.snapshot()), DEADLINE)
        last = next(m for m in got.snapshot() if m.sequence == 51)
        assert last.HasField("base_pose") and last.base_pose.position.z > 0.2  # --truth: the simulator's base pose
    finally:
        if proc.poll() is None:
            proc.kill()
        test.close()


@pytest.mark.parametrize("argv,message", [
    (["--robot", "nope"], "unknown robot"),
    (["--terrain", "lava"], "unknown terrain"),
    (["--terrain", "slope:x"], "bad terrain spec"),
    (["--push", "1,2,3"], "bad push"),
    (["--push", "1,0,0,0,-1"], "duration"),
    (["--robot", "planar2"], "fixed base"),
    (["--menagerie", "/nonexistent"], "Menagerie"),
])
def test_mistakes_are_one_line_and_exit_2(argv, message, capsys):
    assert wbik_main(["sim", "--view", "none", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wbik sim: error:") and message in err[0]


def test_no_router_is_one_line_and_exit_3(capsys):
    assert wbik_main(["sim", "--view", "none", "--connect", f"tcp/127.0.0.1:{free_port()}"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no Zenoh router" in err[0]



def test_lockstep_advances_by_each_setpoints_dt(router):
    """A setpoint after missed ticks carries the longer dt: the lockstep physics advances by it, not
    by one period (else a simulated robot falls behind a loaded controller); a sender that leaves
    dt at 0 is timed by the gap in its tick numbers."""
    sim_session = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    test = zenoh.open(client_config([router]))
    try:
        got = Collector(test, keyexprs.measured("go1"), measurement_pb2.RobotMeasurement)
        with SimNode(Simulation.for_robot("go1"), sim_session, "go1", lockstep=True):
            assert _wait_alive(test, "go1")
            pub = _publisher_to_sim(test, got)
            pub.put(_setpoints(1, dt=0.002))
            pub.put(_setpoints(2, dt=0.006))   # two ticks were missed before this one: 6 ms
            pub.put(_setpoints(5))             # no dt: the gap of 3 ticks at the 500 Hz period
            assert wait_until(lambda: any(m.sequence == 4 for m in got.snapshot()), DEADLINE)
        by_seq = {m.sequence: m for m in got.snapshot()}
        times = [by_seq[k].stamp.seconds + by_seq[k].stamp.nanos * 1e-9 for k in (2, 3, 4)]
        assert times == pytest.approx([0.002, 0.008, 0.014], abs=1e-9)
    finally:
        test.close()
        sim_session.close()
