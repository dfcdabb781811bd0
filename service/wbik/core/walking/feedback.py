"""Closing the walking loop on the measured robot: estimate, re-anchor, correct, feed forward.

Given a :class:`~wbik.core.measurement.Measurement` every tick, the controller

1. estimates the base (:class:`~wbik.core.estimation.BaseEstimator`: attitude from the IMU,
   position and velocity from the stance legs fused with the IMU);
2. re-anchors the plan: the planned base (x, y, yaw) moves toward the estimate with time constant
   ``reanchor_tau`` and never lags or leads it by more than ``max_lag`` metres (``max_yaw_lag``
   radians), so plan and robot cannot drift apart, and the Raibert foothold is placed with the
   *estimated* velocity (its k·(v − v_cmd) term is then real velocity feedback);
3. corrects the body's height and attitude: the plan's height, roll and pitch minus the
   estimate's, integrated with gain ``ki_height`` / ``ki_attitude`` (bounded), offsets the IK's base
   target, so a body that sags under its weight is lifted back onto the plan;
4. steps the IK from the measured joints (``warm_start="measured"``: the estimated base and the
   encoders) or from its own last solution (``"plan"``);
5. feeds forward τ = gravity + the stance-force distribution (:class:`~wbik.core.dynamics.Feedforward`)
   on the estimated configuration, with a PD of the base toward the plan as the desired
   acceleration (:func:`~wbik.core.dynamics.base_feedback.base_acceleration`), and suggests
   stance/swing gains per joint; a planned stance foot the robot has not yet put down applies
   none of its force, then ramps it in (:mod:`.landing_load`).

Swings start where the measured foot is at lift-off. Without measurements nothing of this runs:
the plan is the robot (open loop), and τ, kp, kd are computed on the plan.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from ..dynamics import BaseFeedbackGains, Feedforward, FeedforwardInfo, FeedforwardOptions
from ..dynamics.base_feedback import base_acceleration
from ..estimation import BaseEstimate, BaseEstimator, EstimatorOptions
from ..estimation.contact_trust import planned_progress
from ..measurement import Measurement
from ..robot import Robot
from .base_command import BaseState
from .gait import Gait
from .landing_load import LandingLoad
from .plan_history import PlannedContacts
from .terrain import Terrain


@dataclass
class FeedbackOptions:
    # Re-anchoring: the plan keeps its own course (the IK's base task then pulls the robot back onto
    # it) until it is max_lag / max_yaw_lag away from the estimate, and is dragged along beyond;
    # reanchor_tau > 0 also pulls it toward the estimate continuously (that removes the position
    # feedback: measured in the simulator, the trot then sways and drifts, so it is off by default).
    reanchor_tau: float = 0.0           # s; 0: no continuous pull, only the bounds
    max_lag: float = 0.05               # m: largest |plan − estimate| in the plane
    max_yaw_lag: float = 0.2            # rad
    # Integral corrections of the IK's base target (off by default: the base PD of the stance forces
    # corrects height and attitude; with position-only servos the height integral lifts a sagging body)
    ki_height: float = 0.0              # 1/s: integral of (planned − measured leg) height
    max_height_correction: float = 0.05  # m
    ki_attitude: float = 0.0            # 1/s, roll and pitch
    max_attitude_correction: float = 0.15  # rad
    # "plan": the IK steps from its last solution; "measured": from the estimated base and the encoders
    warm_start: str = "plan"
    measured_footholds: bool = True     # a foot that touches down stands where it is measured, not where it was planned
    # s without any measurement after which the estimate is dropped: the next measurement anchors the plan on
    # the robot again (shorter gaps: the estimate goes on, the plan stays where it is)
    estimate_hold: float = 0.5
    feedforward: bool = True            # send τ = gravity + stance forces (and the base PD)
    # a planned stance foot's torques apply its stance force once the robot's contacts say it touched,
    # ramped in over landing_ramp s (None: the plan's contacts alone, as planned); see .landing_load
    landing_ramp: float | None = 0.02
    base_gains: BaseFeedbackGains = field(default_factory=lambda: BaseFeedbackGains(yaw=True))
    estimator: EstimatorOptions = field(default_factory=EstimatorOptions)
    forces: FeedforwardOptions = field(default_factory=FeedforwardOptions)

    def validate(self) -> None:
        if self.warm_start not in ("measured", "plan"):
            raise ValueError(f"warm_start must be 'measured' or 'plan', got {self.warm_start!r}")
        if self.landing_ramp is not None and not (math.isfinite(self.landing_ramp) and self.landing_ramp >= 0):
            raise ValueError(f"landing_ramp must be None or finite and non-negative, got {self.landing_ramp!r}")
        for name in ("reanchor_tau", "max_lag", "max_yaw_lag", "ki_height", "estimate_hold",
                     "max_height_correction", "ki_attitude", "max_attitude_correction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and non-negative, got {v!r}")


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Feedback:
    """The closed-loop state of one controller: the estimator, the integrated corrections, the feedforward."""

    def __init__(self, robot: Robot, options: FeedbackOptions | None = None):
        self.robot = robot
        self.options = o = options or FeedbackOptions()
        o.validate()
        self._estimator_options = o.estimator
        if o.estimator.foot_radius == 0.0 and o.estimator.foot_height_offset == 0.0 and robot.foot_radius > 0:
            # foot frames are the foot spheres' centres: the filter tracks the rolling feet's contact points
            self._estimator_options = replace(o.estimator, foot_radius=robot.foot_radius)
        self.estimator = BaseEstimator(robot, self._estimator_options)
        self.feedforward = Feedforward(robot, o.forces)
        self.landing = LandingLoad(len(robot.feet), o.landing_ramp) if o.landing_ramp is not None else None
        self.height_correction = 0.0
        self.attitude_correction = np.zeros(2)  # roll, pitch
        self.estimate: BaseEstimate | None = None  # at the tick (propagated)
        self.fused: BaseEstimate | None = None     # at the newest measurement fused
        self.measurement: Measurement | None = None  # the newest measurement fused
        self.age = 0.0                               # from its instant to the tick (s)

    def reset(self, initial_xy: tuple[float, float] | None = None) -> None:
        """Start the estimate again (measurements resumed after a gap), at ``initial_xy`` when given."""
        opts = self._estimator_options
        if initial_xy is not None:
            opts = replace(opts, initial_xy=(float(initial_xy[0]), float(initial_xy[1])))
        self.estimator = BaseEstimator(self.robot, opts)
        self.height_correction = 0.0
        self.attitude_correction[:] = 0.0
        self.estimate = self.fused = self.measurement = None
        self.age = 0.0
        if self.landing is not None:
            self.landing.reset()

    def estimate_base(self, measurement: Measurement, dt: float, gait: Gait | str, leg_phases: Sequence[float],
                      contacts: Sequence[bool], terrain: Terrain | None, age: float = 0.0,
                      plan_at_measurement: PlannedContacts | None = None) -> BaseEstimate:
        """The base at this tick: ``measurement`` fused when it is newer than the last one fused (a
        repeat is not fused twice), then propagated by ``age``, the time from the measurement's
        instant to the tick (its latency; on repeats, how long it has been the newest).

        ``gait``, ``leg_phases`` and ``contacts`` are the plan's at the tick; what compares the plan with
        the measurement (the estimator's stance weights, the landing load's "has it touched since it was
        planned down") takes the plan's at the measurement's instant when ``plan_at_measurement`` gives it
        (:mod:`.plan_history`)."""
        p = plan_at_measurement
        g, phases, planned = (gait, leg_phases, contacts) if p is None else (p.gait, p.leg_phases, p.contacts)
        if self.fused is None or measurement.time > self.fused.time:
            progress = planned_progress(g, phases, planned)
            self.fused = self.estimator.update(measurement, dt, planned, progress, terrain)
            self.measurement = measurement
        self.age = max(0.0, float(age))
        if self.landing is not None:
            self.landing.update(dt, planned, self.measurement.contacts if self.measurement is not None else None)
        self.estimate = self.fused.propagated(self.age)
        return self.estimate

    def _current(self) -> BaseEstimate:
        if self.estimate is None:
            raise RuntimeError("no base estimate yet: estimate_base() comes first")
        return self.estimate

    def reanchor(self, state: BaseState, dt: float) -> None:
        """Move the planned base (x, y, yaw) toward the estimate."""
        o, est = self.options, self._current()
        a = 1.0 - math.exp(-dt / o.reanchor_tau) if o.reanchor_tau > 0 else 0.0
        ex, ey = est.position[0] - state.x, est.position[1] - state.y
        yaw = float(pin.rpy.matrixToRpy(est.rotation)[2])
        eyaw = _wrap(yaw - state.yaw)
        ex, ey, eyaw = a * ex, a * ey, a * eyaw
        # then bound what remains: the plan is never further than max_lag from the robot
        rx, ry = est.position[0] - (state.x + ex), est.position[1] - (state.y + ey)
        r = math.hypot(rx, ry)
        if r > o.max_lag:
            ex += rx * (1.0 - o.max_lag / r)
            ey += ry * (1.0 - o.max_lag / r)
        ryaw = _wrap(yaw - (state.yaw + eyaw))
        if abs(ryaw) > o.max_yaw_lag:
            eyaw += ryaw - math.copysign(o.max_yaw_lag, ryaw)
        state.x += ex
        state.y += ey
        state.yaw += eyaw

    def correct_posture(self, plan_height: float, plan_rp: tuple[float, float],
                        contacts: Sequence[bool], dt: float) -> tuple[float, np.ndarray]:
        """The integrated (height, roll-pitch) offsets for the IK's base target.

        The height compared with the plan is the legs' own: the base above the stance feet's
        centres, from the measured joints (a soft ground or a sinking foot does not fool it)."""
        o = self.options
        if o.ki_height == 0.0 and o.ki_attitude == 0.0:
            return self.height_correction, self.attitude_correction  # off (the default)
        est = self._current()
        stance = np.asarray(contacts, dtype=bool) & est.contacts
        if stance.any():
            h_est = float(est.position[2] - est.feet_kinematic[stance, 2].mean())
            self.height_correction = float(np.clip(self.height_correction + o.ki_height * (plan_height - h_est) * dt,
                                                   -o.max_height_correction, o.max_height_correction))
        rpy = pin.rpy.matrixToRpy(est.rotation)
        err = np.array([_wrap(plan_rp[0] - rpy[0]), _wrap(plan_rp[1] - rpy[1])])
        self.attitude_correction = np.clip(self.attitude_correction + o.ki_attitude * err * dt,
                                           -o.max_attitude_correction, o.max_attitude_correction)
        return self.height_correction, self.attitude_correction

    def measured_configuration(self, measurement: Measurement | None = None) -> np.ndarray:
        """q (nq) of the robot as measured, at the tick: the estimated base and the encoders of the newest
        measurement (``measurement``: that one instead), moved on by their velocities over its age;
        clipped into the joint limits."""
        est, r = self._current(), self.robot
        m = measurement if measurement is not None else self.measurement
        if m is None:
            raise RuntimeError("no measurement fused yet")
        joints = np.asarray(m.joint_positions, dtype=float)
        if self.age > 0.0 and m.joint_velocities is not None:
            joints = joints + np.asarray(m.joint_velocities, dtype=float) * self.age
        return r.clip(r.make_q(est.position, est.quat_xyzw, joints))

    def torques(self, q: np.ndarray, contacts: Sequence[bool], terrain: Terrain | None, plan_pose: pin.SE3 | None,
                plan_velocity_world: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, FeedforwardInfo]:
        """(tau, kp, kd, info) for configuration ``q``; with an estimate, the base PD toward the plan."""
        accel = None
        est = self.estimate
        if est is not None and plan_pose is not None:
            R = est.rotation
            accel = base_acceleration(self.options.base_gains, est.position, R,
                                      est.linear_velocity, R.dot(est.angular_velocity),
                                      plan_pose.translation, plan_pose.rotation, plan_velocity_world, None)
        normals = None if terrain is None or getattr(terrain, "name", "") == "flat" else terrain  # None: +z everywhere
        ld = self.landing  # with an estimate only: the robot's contacts say which feet are down
        applied = ld.share if ld is not None and ld.partial and est is not None and plan_pose is not None else None
        tau, kp, kd, _, info = self.feedforward.compute(q, None, contacts, normals, None, accel, applied=applied)
        return tau, kp, kd, info
