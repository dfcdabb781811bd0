"""The stream's refilled tick messages against messages built afresh, field by field.

``TickMessages`` keeps one JointSetpoints and one RobotState and refills them every tick; the bytes
must be those of a new message with the same fields, whatever the tick before left in them: open
and closed loop in any order, feedforward on and off, errors and counters coming and going.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from walk_truth import SensorNoise, measurements, walk_truth
from wbik.core import load_robot
from wbik.core.walking import BaseCommand, WalkingController
from wbik.core.walking.controller import WalkingState
from wbik.server.stream_messages import LoopCounters, TickMessages, Timing
from wbik.v1 import stream_pb2


def _ref_vec(v, a) -> None:
    v.x, v.y, v.z = float(a[0]), float(a[1]), float(a[2])


def ref_joints(names, tick: int, s: WalkingState, dq: np.ndarray, dt: float, stamp: int) -> bytes:
    m = stream_pb2.JointSetpoints(tick=tick, joint_names=names, positions=s.joints.tolist(), velocities=dq.tolist(),
                                  dt=dt)
    if s.motor is not None and (s.feedforward_status or s.fall_reason):
        m.torques.extend(s.motor.tau.tolist())
        m.kp.extend(s.motor.kp.tolist())
        m.kd.extend(s.motor.kd.tolist())
    m.stamp.FromNanoseconds(stamp)
    return m.SerializeToString()


def ref_state(feet, terrain, tick, s: WalkingState, pending, seq, timed_out, c: LoopCounters, t: Timing,
              stamp: int) -> bytes:
    m = stream_pb2.RobotState(tick=tick, time=s.time, gait=s.gait, pending_gait=pending, stride_phase=s.stride_phase,
                              command_sequence=seq, command_timed_out=timed_out, ik_bounded=s.step.bounded,
                              ik_failed=s.step.failed, ik_message=s.step.message, rejected_commands=c.rejected,
                              last_error=c.last_error, tick_faults=c.tick_faults, last_fault=c.last_fault,
                              terrain=terrain)
    m.stamp.FromNanoseconds(stamp)
    est = s.measured_estimate
    m.mode = (stream_pb2.LOOP_MODE_FALLEN if s.fall_reason else
              stream_pb2.LOOP_MODE_CLOSED if s.closed_loop else stream_pb2.LOOP_MODE_OPEN)
    m.fall_reason = s.fall_reason
    ms = m.measurement
    ms.received, ms.rejected, ms.stale = c.measurements_received, c.measurements_rejected, c.measurements_stale
    ms.last_error = c.measurement_error
    if c.measurement_age is not None:
        ms.age = c.measurement_age
    ms.repeated, ms.out_of_order, ms.lost = c.repeated, c.out_of_order, c.lost
    ms.fused_ticks, ms.propagated_ticks = c.fused_ticks, c.propagated_ticks
    if not np.isnan(c.latency):
        ms.latency = c.latency
    for i, name in enumerate(feet):
        f = m.feet.add(frame=name, contact=s.contacts[i], phase=s.leg_phases[i], swing_progress=s.swing_progress[i])
        _ref_vec(f.target, s.feet_targets[i])
        _ref_vec(f.target_velocity, s.feet_velocities[i])
        _ref_vec(f.position, s.feet_positions[i])
        if est is not None:
            f.measured_contact = bool(est.contacts[i])
            _ref_vec(f.measured_position, est.feet_kinematic[i])
    if est is not None:
        _ref_vec(m.base_estimate.position, est.position)
        e = m.base_estimate.orientation
        e.x, e.y, e.z, e.w = (float(v) for v in est.quat_xyzw)
        _ref_vec(m.base_velocity_estimate.linear, est.linear_velocity)
        _ref_vec(m.base_velocity_estimate.angular, est.angular_velocity)
    _ref_vec(m.base.position, s.base_position)
    o = m.base.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in s.base_quat_xyzw)
    _ref_vec(m.base_velocity, s.base_velocity)
    tm = m.timing
    tm.period, tm.dt, tm.compute, tm.lateness, tm.missed = t.period, t.dt, t.compute, max(t.lateness, 0.0), t.missed
    tm.missed_total, tm.ticks_total = t.missed_total, t.ticks_total
    return m.SerializeToString()


@pytest.fixture(scope="module")
def states() -> list[WalkingState]:
    """Open-loop ticks of a trot, then closed-loop ticks on synthetic measurements (with feedforward)."""
    robot = load_robot("go1")
    dt = 0.002
    cmd = lambda t: BaseCommand(0.4, 0.0, 0.3) if t > 0.1 else BaseCommand()  # noqa: E731
    ctl = WalkingController(robot)
    out = [ctl.tick(dt, cmd(k * dt)) for k in range(120)]
    truth = walk_truth(robot, 0.3, dt, cmd)
    meas = measurements(truth, SensorNoise(0.002, 0.1, 0.02, 0.3, 0.003), np.random.default_rng(0))
    closed = WalkingController(robot)
    out += [closed.tick(dt, cmd(k * dt), m) for k, m in enumerate(meas)]
    closed.options.fall.tilt = 0.0  # every tilt is a fall: safe-mode ticks
    out += [closed.tick(dt, cmd(k * dt), m) for k, m in enumerate(meas[:40])]
    assert any(s.estimate is not None for s in out) and any(s.estimate is None for s in out)
    assert any(s.fall_reason for s in out)
    assert any(s.feedforward_status for s in out), "no tick with a feedforward to encode"
    return out


counters = st.builds(LoopCounters, st.integers(0, 2**40), st.sampled_from(["", "bad command: NaN vx"]),
                     st.integers(0, 9), st.sampled_from(["", "FloatingPointError: x"]), st.integers(0, 10**6),
                     st.integers(0, 99), st.integers(0, 99), st.sampled_from(["", "stale"]),
                     st.one_of(st.none(), st.floats(0.0, 1.0)), st.integers(0, 99), st.integers(0, 99),
                     st.integers(0, 99), st.integers(0, 10**6), st.integers(0, 10**6),
                     st.one_of(st.just(float("nan")), st.floats(0.0, 0.05)))
timing = st.builds(Timing, period=st.sampled_from([0.002, 0.001]), dt=st.floats(1e-4, 0.01),
                   compute=st.floats(0, 1e-3), lateness=st.floats(-1e-3, 5e-3), missed=st.integers(0, 3),
                   missed_total=st.integers(0, 10**6), ticks_total=st.integers(0, 10**6))
tick = st.tuples(st.integers(0, 10**4), st.integers(0, 2**40), st.sampled_from(["", "walk", "stand"]),
                 st.integers(0, 2**40), st.booleans(), counters, timing, st.integers(0, 2**62))


@settings(max_examples=30, deadline=None)
@given(st.lists(tick, min_size=1, max_size=30), st.sampled_from([1, 2, 3, TickMessages.RENEW_EVERY]))
def test_refilled_messages_are_the_bytes_of_fresh_ones(states, ticks, renew_every):
    """Across renewals too (refilled.py): a renewal every 1, 2 or 3 messages or the default's."""
    robot = load_robot("go1")
    names, feet = list(robot.joint_names), list(robot.feet)
    enc = TickMessages(names, feet, "flat")
    enc.RENEW_EVERY = renew_every
    for index, n, pending, seq, timed_out, c, t, stamp in ticks:
        s = states[index % len(states)]
        dq = s.motor.dq if s.motor is not None else np.zeros(robot.n_joints)
        assert enc.joints(n, s, dq, t.dt, stamp) == ref_joints(names, n, s, dq, t.dt, stamp)
        assert enc.state(n, s, pending, seq, timed_out, c, t, stamp) == \
            ref_state(feet, "flat", n, s, pending, seq, timed_out, c, t, stamp)


def test_a_closed_loop_tick_then_an_open_one_leaves_no_estimate(states):
    """The fields only closed loop writes are gone from the next open-loop tick's message."""
    robot = load_robot("go1")
    enc = TickMessages(list(robot.joint_names), list(robot.feet), "flat")
    closed = next(s for s in states if s.estimate is not None and s.feedforward_status)
    opened = next(s for s in states if s.estimate is None)
    c, t = LoopCounters(), Timing(period=0.002, dt=0.002, compute=1e-4, lateness=0.0, missed=0, missed_total=0,
                                  ticks_total=1)
    enc.state(1, closed, "", 0, False, c, t, 5)
    enc.joints(1, closed, closed.motor.dq, 0.002, 5)
    m = stream_pb2.RobotState.FromString(enc.state(2, opened, "", 0, False, c, t, 6))
    assert not m.HasField("base_estimate") and not m.HasField("base_velocity_estimate")
    assert all(not f.HasField("measured_position") and not f.measured_contact for f in m.feet)
    j = stream_pb2.JointSetpoints.FromString(enc.joints(2, opened, np.zeros(robot.n_joints), 0.002, 6))
    assert len(j.torques) == len(j.kp) == len(j.kd) == 0 and len(j.positions) == robot.n_joints


def _ref_biped_state(feet, terrain, n, s, pending, seq, timed_out, c, t, stamp) -> bytes:
    """The reference with a biped's fields (support, ZMP, margin, CoM, DCM, footsteps) added."""
    m = stream_pb2.RobotState.FromString(ref_state(feet, terrain, n, s, pending, seq, timed_out, c, t, stamp))
    p = s.biped
    m.support, m.zmp_margin = p.phase, p.zmp_margin
    _ref_vec(m.zmp, p.zmp)
    _ref_vec(m.com, p.com)
    _ref_vec(m.dcm, p.dcm)
    if p.dcm_measured is not None:
        _ref_vec(m.dcm_measured, p.dcm_measured)
    for frame, position, yaw, when in p.footsteps:
        f = m.footsteps.add(frame=frame, yaw=yaw, time=when)
        _ref_vec(f.position, position)
    return m.SerializeToString()


@pytest.fixture(scope="module")
def biped_states() -> list:
    """A G1's ticks: standing, starting, single and double supports, open loop and closed loop in MuJoCo."""
    from wbik.core.walking.biped_controller import BipedController
    from wbik.sim import Simulation

    robot = load_robot("g1")
    ctl = BipedController(robot)
    out = [ctl.tick(0.002, BaseCommand(0.2) if k > 20 else BaseCommand()) for k in range(700)]
    closed = BipedController(robot)
    sim = Simulation.for_robot("g1")
    sim.reset(closed.q.copy())
    for k in range(400):
        s = closed.tick(0.002, BaseCommand(0.2) if k > 20 else BaseCommand(), sim.measure())
        sim.command(s.motor)
        sim.step(0.002)
        out.append(s)
    phases = {s.biped.phase for s in out}
    assert {"stand", "start", "left", "right"} <= phases, phases
    assert any(s.biped.dcm_measured is not None for s in out) and any(not s.biped.footsteps for s in out)
    return out


@settings(max_examples=20, deadline=None)
@given(st.lists(tick, min_size=1, max_size=30))
def test_a_bipeds_refilled_state_is_the_bytes_of_a_fresh_one(biped_states, ticks):
    """The biped's fields too, across phases, footsteps lists of any length and open/closed loop."""
    robot = load_robot("g1")
    feet = list(robot.feet)
    enc = TickMessages(list(robot.joint_names), feet, "flat")
    for index, n, pending, seq, timed_out, c, t, stamp in ticks:
        s = biped_states[(index * 37) % len(biped_states)]
        assert enc.state(n, s, pending, seq, timed_out, c, t, stamp) == \
            _ref_biped_state(feet, "flat", n, s, pending, seq, timed_out, c, t, stamp)
