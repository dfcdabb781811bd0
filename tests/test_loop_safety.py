"""The closed loop when things go wrong, in lockstep on the simulated Go1: the loop closing on a robot
that stands elsewhere than the plan, measurements that stop, a fall (detection, safe mode, resume),
measurements degraded as a network degrades them, commands beyond what a gait can do."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from wbik.core import load_robot
from wbik.core.walking import BaseCommand, WalkingController
from wbik.core.walking.gait import command_scale, gait_named
from wbik.sim import Push, Simulation, menagerie_model
from wbik.sim.link import LinkOptions
from wbik.sim.lockstep import Lockstep

DT = 0.002
MENAGERIE = Path(__file__).parent / "data" / "menagerie_go1"
#: what the bench calls a degraded network: every measurement 5 ± 2 ms late, 20 % repeated, 1 % lost
DEGRADED = LinkOptions(latency=0.005, jitter=0.002, repeat=0.2, drop=0.01, seed=3)


def test_closing_the_loop_after_an_open_loop_walk_does_not_move_the_robot():
    """The plan walked 1.2 m with nobody measuring; the robot stands at the origin. The first measured
    tick anchors the plan on the robot: its setpoints are the robot's own joints, it stands still,
    and the command in force then walks it from where it is."""
    robot = load_robot("go1")
    ctl = WalkingController(robot)
    for _ in range(int(4.0 / DT)):
        ctl.tick(DT, BaseCommand(vx=0.3))
    assert ctl.base_target.translation[0] > 1.0
    sim = Simulation.for_robot("go1")  # standing at the origin
    m = sim.measure()
    s = ctl.tick(DT, BaseCommand(vx=0.3), m, 0.0)
    assert s.anchored and s.closed_loop
    np.testing.assert_allclose(s.joints, m.joint_positions, atol=2e-3)
    # the estimate starts where the plan was (absolute position is not observable); the plan is on it
    assert np.linalg.norm(s.base_position[:2] - s.estimate.position[:2]) < 0.01
    run = Lockstep(ctl, sim, place=False)
    log = run.run(5.0, lambda t: BaseCommand() if t < 1.0 else BaseCommand(vx=0.3))
    assert not log.fell
    v = np.linalg.norm(np.array(log.velocity)[:, :2], axis=1)
    t = np.array(log.t)
    assert v[t < 1.0].max() < 0.05, f"the robot moved at {v[t < 1.0].max():.2f} m/s while the loop closed"
    assert abs(log.velocity_heading(last=2.0)[0] - 0.3) < 0.05


def test_measurements_that_stop_stand_the_robot_and_that_return_anchor_it_again():
    """Walking closed loop, the measurements stop: the walk stops (the plan decelerates and stands)
    and the motors keep their gains and a feedforward (no drop of torque); after more than the hold
    without any, the first measurement anchors the plan again and the walk goes on."""
    robot = load_robot("go1")
    ctl = WalkingController(robot)
    sim = Simulation.for_robot("go1")
    run = Lockstep(ctl, sim)
    assert not run.run(2.0, BaseCommand(vx=0.3)).fell
    states = []
    for _ in range(int(1.0 / DT)):  # 1 s without measurements (the hold is 0.5 s)
        s = ctl.tick(DT, BaseCommand(vx=0.3))
        sim.command(s.motor)
        sim.step(DT)
        states.append(s)
    assert all(s.measurements_lost and not s.closed_loop for s in states)
    assert abs(ctl.base.state.vx) < 1e-9 and ctl.scheduler.gait.is_stand
    assert all(s.motor.kp.min() > 0 and np.abs(s.motor.tau).max() > 1.0 for s in states)
    truth = sim.truth()
    assert truth.base_position[2] > 0.2 and np.abs(truth.rpy[:2]).max() < 0.2
    s = ctl.tick(DT, BaseCommand(vx=0.3), sim.measure(), 0.0)
    assert s.anchored and not s.measurements_lost
    log = run.run(3.0, BaseCommand(vx=0.3))
    assert not log.fell and abs(log.velocity_heading(last=1.5)[0] - 0.3) < 0.06


def test_a_fall_is_detected_and_the_motors_only_damp_until_resume():
    """Pushed over (600 N sideways for 0.1 s while standing): the estimate sees the fall within
    0.3 s of the trunk passing 0.6 rad; from then on every motor damps (kp 0, q̇ 0, τ 0, its stance kd)
    around the measured joints and commands are ignored. resume() while it still lies on its side
    declares it fallen again; set upright, resume() anchors the plan on it and it walks."""
    robot = load_robot("go1")
    ctl = WalkingController(robot)
    sim = Simulation.for_robot("go1", pushes=[Push(0.5, (0.0, 600.0, 0.0), 0.1)])
    run = Lockstep(ctl, sim)
    log = run.run(2.0, BaseCommand(), stop_on_fall=False)
    assert log.fell_at is not None and log.fall_detected_at is not None
    assert log.fall_detected_at - log.fell_at < 0.3, (log.fell_at, log.fall_detected_at)
    assert "tilted" in ctl.fall_reason
    m = sim.measure()
    s = ctl.tick(DT, BaseCommand(vx=0.5), m, 0.0)
    assert s.fall_reason and s.estimate is not None
    assert not s.motor.kp.any() and not s.motor.dq.any() and not s.motor.tau.any() and s.motor.kd.min() > 0
    np.testing.assert_allclose(s.joints, np.clip(m.joint_positions, robot.q_min, robot.q_max), atol=1e-12)
    assert ctl.base.state.vx == 0.0
    s = ctl.tick(DT, BaseCommand(vx=0.5))  # unmeasured: still only damping
    assert s.fall_reason and not s.motor.kp.any()
    assert ctl.resume()
    s = ctl.tick(DT, BaseCommand(), sim.measure(), 0.0)
    assert s.fall_reason, "resumed while lying on its side: fallen again at once"
    sim.pushes.clear()
    sim.reset()  # picked up and set down standing
    assert ctl.resume() and not ctl.resume()  # once: it was fallen again, and now it is not
    run2 = Lockstep(ctl, sim, place=False)
    log = run2.run(3.0, lambda t: BaseCommand() if t < 0.5 else BaseCommand(vx=0.3))
    assert not log.fell and log.fall_detected_at is None and not ctl.fall_reason
    assert log.velocity_heading(last=1.0)[0] > 0.2


@pytest.mark.parametrize("model", ["own", "menagerie"])
def test_trots_at_half_a_metre_per_second_on_degraded_measurements(model):
    """Measurements 5 ± 2 ms late (so they overtake one another), 20 % repeated, 1 % lost: the trot at
    0.5 m/s is within 10 % (15 % on Menagerie's model) and most ticks fuse a fresh measurement."""
    sim = Simulation(menagerie_model(MENAGERIE, motors="pd")) if model == "menagerie" else Simulation.for_robot("go1")
    run = Lockstep(WalkingController(load_robot("go1")), sim, link=DEGRADED)
    log = run.run(6.0, BaseCommand(vx=0.5, gait="trot"))
    assert not log.fell, f"fell at {log.fell_at:.2f} s"
    vx = log.velocity_heading(last=3.0)[0]
    assert abs(vx - 0.5) <= (0.10 if model == "own" else 0.15) * 0.5, vx
    c = run.intake.counts
    assert c.out_of_order > 0 and c.repeated > 0 and c.gaps > 0  # the link did what it says
    assert 0.5 < np.mean(log.fused) < 0.9


def test_the_swings_reach_their_apex_on_damped_legs():
    """Menagerie's Go1 damps its joints (2 N·m·s/rad): its swings lagged 15 mm below the planned 80 mm.
    The apex each foot misses is learned (closed loop): within 10 mm after a few strides."""
    sim = Simulation(menagerie_model(MENAGERIE, motors="pd"))
    ctl = WalkingController(load_robot("go1"))
    log = Lockstep(ctl, sim).run(5.0, BaseCommand(vx=0.5, gait="trot"))
    apex = log.trace().swing_apexes(start=3.0)
    assert len(apex) > 10
    assert abs(np.median(apex) - ctl.apex_height) < 0.010, np.median(apex)


def test_commands_beyond_the_gait_are_scaled_into_its_envelope():
    """The whole command is scaled until every hip's ground speed fits the gait's envelope: direction
    and turning share kept; within it nothing changes; the fastest corner of the envelope does not fall."""
    ctl = WalkingController(load_robot("go1"))
    trot = gait_named("trot")
    assert command_scale(trot, 0.5, 0.0, 0.0, ctl._hips) == 1.0
    k = command_scale(trot, 1.0, 0.5, 1.5, ctl._hips)
    assert 0.2 < k < 1.0
    hips = ctl._hips
    worst = max(((1.0 * k - 1.5 * k * y) / 1.0) ** 2 + ((0.5 * k + 1.5 * k * x) / 0.35) ** 2 for x, y in hips)
    assert worst == pytest.approx(1.0)
    slow = gait_named("trot", period=1.0)  # twice the stance: half the speed
    assert command_scale(slow, 0.9, 0.0, 0.0, hips) == pytest.approx(0.5 / 0.9, rel=1e-9)
    log = Lockstep(ctl, Simulation.for_robot("go1"), link=DEGRADED).run(4.0, BaseCommand(1.0, 0.5, 1.5, gait="trot"))
    assert not log.fell
    assert ctl.command_scale == pytest.approx(k)


@pytest.mark.slow
def test_over_zenoh_a_fall_is_reported_and_a_resume_command_ends_it(router, caplog):
    """The stream on a simulated Go1 pushed over, in real time over Zenoh: RobotState says FALLEN with
    the reason, the setpoints only damp, the log says so; a new robot (set upright) stays in safe mode
    until a BaseCommand with resume, then the loop closes on it again and stands it up."""
    import logging

    import zenoh

    from helpers import Collector
    from wbik.server.stream import StreamOptions, StreamService
    from wbik.server.zenoh_config import ZenohOptions
    from wbik.sim.node import SimNode
    from wbik.v1 import stream_pb2

    from wbik_client import protocol as keyexprs

    caplog.set_level(logging.INFO, logger="wbik.stream")
    serve = zenoh.open(ZenohOptions(mode="peer", connect=[router]).to_config())
    other = zenoh.open(ZenohOptions(mode="client", connect=[router]).to_config())
    stream = StreamService(serve, load_robot("go1"), options=StreamOptions(idle_rate=0))
    try:
        states = Collector(other, keyexprs.state("go1"), stream_pb2.RobotState)
        joints = Collector(other, keyexprs.joints("go1"), stream_pb2.JointSetpoints)
        sim = Simulation.for_robot("go1", pushes=[Push(1.0, (0.0, 600.0, 0.0), 0.1)])
        with SimNode(sim, other, "go1", rate=500.0):
            fallen = states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_FALLEN, 30.0)
            assert fallen is not None and "tilted" in fallen.fall_reason
            j = joints.wait(lambda m: m.tick > fallen.tick, 10.0)
            assert j is not None and not any(j.kp) and not any(j.torques) and min(j.kd) > 0
        assert "the robot fell" in caplog.text
        pub = other.declare_publisher(keyexprs.cmd_base("go1"))
        with SimNode(Simulation.for_robot("go1"), other, "go1", rate=500.0):  # set upright: a new robot
            time.sleep(1.0)
            assert states.latest().mode == stream_pb2.LOOP_MODE_FALLEN  # still: nobody said resume
            pub.put(stream_pb2.BaseCommand(sequence=1, resume=True).SerializeToString())
            closed = states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED, 10.0)
            assert closed is not None and not closed.fall_reason
            # the safe mode only damped the new robot: it sank onto its belly; the plan, anchored on it
            # there, rises to the standing height and the robot stands up
            up = states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED and m.base_estimate.position.z > 0.25,
                             15.0)
            assert up is not None, states.latest().base_estimate
        assert "resumed after the fall" in caplog.text
    finally:
        stream.close()
        other.close()
        serve.close()
