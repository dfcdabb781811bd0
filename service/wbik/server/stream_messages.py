"""The walking stream's two messages of a tick, JointSetpoints and RobotState, refilled tick after tick.

One :class:`TickMessages` per stream keeps one message of each and writes every field of it each
tick, clearing what a tick leaves out (the estimate in open loop, the feedforward torques and gains
without a feedforward, a measurement's age when none is in use), so the bytes are those of a
message built afresh (tests/test_stream_messages.py holds that reference). The feet's entries stay
while the robot's feet do; both are renewed every ``RENEW_EVERY`` messages (refilled.py), so the
strings written into them do not grow their memory. Measured on a Go1 at 500 Hz: building both
messages afresh took ~85 µs of a tick, a third of the controller's own tick.

Not for two threads at once: the stream's loop thread holds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from wbik.core.walking import WalkingState
from wbik.v1 import stream_pb2

from .refilled import Refilled


@dataclass
class LoopCounters:
    """The loop's counters a state reports (read under the stream's lock)."""

    rejected: int = 0
    last_error: str = ""
    tick_faults: int = 0
    last_fault: str = ""
    measurements_received: int = 0
    measurements_rejected: int = 0
    measurements_stale: int = 0
    measurement_error: str = ""
    measurement_age: float | None = None  # s from the measurement's instant to the tick; None: none in use
    repeated: int = 0
    out_of_order: int = 0
    lost: int = 0
    fused_ticks: int = 0
    propagated_ticks: int = 0
    latency: float = math.nan


class Timing(NamedTuple):
    """A tick's timing, the fields of ``stream_pb2.TickTiming`` (written into the kept message: building
    a TickTiming and copying it cost three times as much)."""

    period: float
    dt: float
    compute: float
    lateness: float
    missed: int
    missed_total: int
    ticks_total: int


def _vec(v, a) -> None:
    v.x, v.y, v.z = float(a[0]), float(a[1]), float(a[2])


def _biped(m: stream_pb2.RobotState, plan) -> None:
    """A biped's plan (``BipedWalkingState.biped``: support, ZMP and margin, CoM, DCM, footsteps) or, for
    other robots, none of those fields."""
    if plan is None:
        if m.support:
            for name in ("support", "zmp", "zmp_margin", "com", "dcm", "dcm_measured", "footsteps"):
                m.ClearField(name)
        return
    m.support, m.zmp_margin = plan.phase, plan.zmp_margin
    _vec(m.zmp, plan.zmp)
    _vec(m.com, plan.com)
    _vec(m.dcm, plan.dcm)
    if plan.dcm_measured is not None:
        _vec(m.dcm_measured, plan.dcm_measured)
    else:
        m.ClearField("dcm_measured")
    del m.footsteps[:]
    for frame, position, yaw, when in plan.footsteps:
        f = m.footsteps.add(frame=frame, yaw=yaw, time=when)
        _vec(f.position, position)


class TickMessages(Refilled):
    """JointSetpoints and RobotState bytes of a stream's ticks (see the module docstring)."""

    def __init__(self, joint_names: list[str], feet: list[str], terrain: str):
        self._names, self._feet_names, self._terrain = list(joint_names), list(feet), terrain
        super().__init__()

    def _fresh(self) -> None:
        self._joints = j = stream_pb2.JointSetpoints()
        j.joint_names.extend(self._names)
        self._state = s = stream_pb2.RobotState(terrain=self._terrain)
        # each foot's entry and the sub-messages every tick writes (never cleared: references stay valid)
        self._feet = [(f, f.target, f.target_velocity, f.position)
                      for f in (s.feet.add(frame=n) for n in self._feet_names)]
        self._base = (s.base.position, s.base.orientation, s.base_velocity, s.timing, s.measurement)

    def joints(self, tick: int, s: WalkingState, dq: np.ndarray, dt: float, stamp: int) -> bytes:
        """Positions and velocities per joint; the feedforward torque and suggested gains when the
        controller computed a feedforward (``feedforward_status`` set), else none."""
        self._fill()
        m, motor = self._joints, s.motor
        m.tick = tick
        m.positions[:] = s.joints.tolist()
        m.velocities[:] = dq.tolist()
        m.dt = dt
        if motor is not None and (s.feedforward_status or s.fall_reason):  # gains meant (the safe mode's kp is 0)
            m.torques[:] = motor.tau.tolist()
            m.kp[:] = motor.kp.tolist()
            m.kd[:] = motor.kd.tolist()
        else:
            del m.torques[:], m.kp[:], m.kd[:]
        m.stamp.FromNanoseconds(stamp)
        return m.SerializeToString()

    def state(self, tick: int, s: WalkingState, pending_gait: str, seq: int, timed_out: bool, c: LoopCounters,
              t: Timing, stamp: int) -> bytes:
        """``t``: the tick's timing as the message carries it (a negative lateness is sent as 0)."""
        self._fill()
        m, est = self._state, s.measured_estimate  # the estimate at its measurement's instant (its age is sent)
        m.tick, m.time, m.gait, m.pending_gait, m.stride_phase = tick, s.time, s.gait, pending_gait, s.stride_phase
        m.command_sequence, m.command_timed_out = seq, timed_out
        step = s.step
        m.ik_bounded, m.ik_failed, m.ik_message = step.bounded, step.failed, step.message
        m.rejected_commands, m.last_error, m.tick_faults, m.last_fault = c.rejected, c.last_error, c.tick_faults, \
            c.last_fault
        m.stamp.FromNanoseconds(stamp)
        m.mode = (stream_pb2.LOOP_MODE_FALLEN if s.fall_reason else
                  stream_pb2.LOOP_MODE_CLOSED if s.closed_loop else stream_pb2.LOOP_MODE_OPEN)
        m.fall_reason = s.fall_reason
        position, orientation, velocity, tm, ms = self._base
        ms.received, ms.rejected, ms.stale = c.measurements_received, c.measurements_rejected, c.measurements_stale
        ms.last_error = c.measurement_error
        ms.age = c.measurement_age if c.measurement_age is not None else 0.0
        ms.repeated, ms.out_of_order, ms.lost = c.repeated, c.out_of_order, c.lost
        ms.fused_ticks, ms.propagated_ticks = c.fused_ticks, c.propagated_ticks
        ms.latency = 0.0 if math.isnan(c.latency) else c.latency
        contacts, phases, progress = s.contacts, s.leg_phases, s.swing_progress
        targets, speeds, feet = s.feet_targets.tolist(), s.feet_velocities.tolist(), s.feet_positions.tolist()
        for i, (f, target, speed, at) in enumerate(self._feet):
            f.contact, f.phase, f.swing_progress = contacts[i], phases[i], progress[i]
            target.x, target.y, target.z = targets[i]
            speed.x, speed.y, speed.z = speeds[i]
            at.x, at.y, at.z = feet[i]
            if est is not None:
                f.measured_contact = bool(est.contacts[i])
                _vec(f.measured_position, est.feet_kinematic[i])
            else:
                f.measured_contact = False
                f.ClearField("measured_position")
        if est is not None:
            _vec(m.base_estimate.position, est.position)
            e = m.base_estimate.orientation
            e.x, e.y, e.z, e.w = (float(v) for v in est.quat_xyzw)
            _vec(m.base_velocity_estimate.linear, est.linear_velocity)
            _vec(m.base_velocity_estimate.angular, est.angular_velocity)
        else:
            m.ClearField("base_estimate")
            m.ClearField("base_velocity_estimate")
        position.x, position.y, position.z = s.base_position.tolist()
        orientation.x, orientation.y, orientation.z, orientation.w = s.base_quat_xyzw.tolist()
        velocity.x, velocity.y, velocity.z = s.base_velocity.tolist()
        tm.period, tm.dt, tm.compute, tm.missed, tm.missed_total, tm.ticks_total = \
            t.period, t.dt, t.compute, t.missed, t.missed_total, t.ticks_total
        tm.lateness = 0.0 if t.lateness < 0.0 else t.lateness
        _biped(m, getattr(s, "biped", None))
        return m.SerializeToString()
