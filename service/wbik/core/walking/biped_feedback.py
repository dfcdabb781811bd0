"""Closing a biped's walking loop on the measured robot: estimate, the measured DCM, sole feedforward.

Given a :class:`~wbik.core.measurement.Measurement` every tick, the biped controller

1. estimates the base (:class:`~wbik.core.estimation.BaseEstimator`; the stance soles do not roll,
   so the filter tracks the foot frames, which stand ``depth`` above the ground);
2. computes the robot's centre of mass c and its velocity ċ (pinocchio, at the estimated base and
   the encoders) and its DCM ξ = c + ċ/ω, *relative to its standing feet* and placed on the plan's
   standing feet (c − f_measured + f_planned, the mean over the feet the plan stands on): the
   estimate's absolute position drifts (odometry, the filter's start), the legs' own geometry
   does not, and balance is a matter of where the CoM is over the soles. The pendulum's tracking
   law reads that DCM instead of the plan's own (:meth:`dcm`): a push or a model error moves the
   planned ZMP, within the supports, the way that brings the robot's DCM back onto the plan. The
   plan's CoM is pulled toward the measured one with time constant ``com_tau`` (and never further
   than ``max_com_offset``), so plan and robot cannot drift apart;
3. lands a foot where it is measured at touch-down relative to the standing foot (``measured_footholds``);
4. feeds forward the torques of the planned motion at the measured configuration and velocity
   (``inverse_dynamics``; else gravity alone): the soles' contact forces
   (:class:`~wbik.core.dynamics.Feedforward` with each sole's corners as contact points, inside
   the friction cones, no corner pulling) carry the base rows of rnea(q, v, a_plan) plus what the
   measured CoM needs beyond the plan's to keep the pendulum's ZMP where it was planned,
   ω²(c − c_plan) horizontally (the height and the trunk's attitude by a PD); the joints get the
   torques that accelerate them as planned with those forces, the base as the forces let it (a
   plan the soles cannot carry tilts the body instead of rolling a sole onto its edge); with
   stance and swing gains (:class:`~wbik.core.dynamics.JointGains`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import pinocchio as pin

from ..dynamics import Feedforward, FeedforwardOptions, GainOptions
from ..estimation import BaseEstimate, BaseEstimator, EstimatorOptions
from ..estimation.contact_trust import planned_progress
from ..measurement import Measurement
from ..robot import Robot
from .footsteps import LEFT, RIGHT, Footstep
from .soles import Sole
from .terrain import Terrain

if TYPE_CHECKING:
    from .biped_gait import BipedScheduler
    from .dcm import LipmPlan

_T = TypeVar("_T")


@dataclass
class BipedFeedbackOptions:
    dcm_feedback: bool = True          # the tracking law reads the measured DCM (else the plan's)
    adjust_to_measured: bool = False   # the steps adjust to the measured DCM (else to the plan's, anchored)
    com_tau: float = 0.5               # s: the plan's CoM pulled toward the measured one (0: never)
    max_com_offset: float = 0.03       # m: largest |plan − measured| CoM in the plane
    measured_footholds: bool = True    # a landed foot stands where it is measured (reached at foothold_speed)
    foothold_speed: float = 0.1        # m/s (rad/s): how fast a standing foot's target moves to where it landed
    # s without any measurement after which the estimate is dropped: the next measurement anchors the plan on
    # the robot again (shorter gaps: the estimate goes on)
    estimate_hold: float = 0.5
    acceleration_tau: float = 0.01     # s: the plan's acceleration (finite differences) low-passed over this
    feedforward: bool = True           # send τ = the motion's torques + the soles' contact forces
    inverse_dynamics: bool = True      # the plan's accelerations in the feedforward (else gravity only)
    # the ankles of the standing feet (the last two joints of each leg): soft, so the sole stays flat
    # on the ground and the feedforward's contact wrench (its centre of pressure inside the sole)
    # sets the ankle torque; a stiff ankle PD pushes the centre of pressure to an edge and rolls the foot
    ankle_kp: float | None = None      # N·m/rad; None: the leg's gain
    ankle_kd: float | None = None      # N·m·s/rad
    # the arms (joints on neither a leg nor the waist) hold their posture with kp = min(arm_kp,
    # effort / arm_saturation) and a critically damped kd = 2·√(kp·M_jj) (M the joint-space inertia at
    # the standing pose): a light arm driven with a leg's gains rings and saturates its motor
    arm_kp: float = 100.0              # N·m/rad
    arm_saturation: float = 0.2        # rad
    kp_height: float = 100.0           # s⁻², the CoM height's PD in the feedforward
    kd_height: float = 20.0
    kp_attitude: float = 100.0         # s⁻², the trunk's attitude
    kd_attitude: float = 20.0
    estimator: EstimatorOptions = field(default_factory=EstimatorOptions)
    # legs: half the quadrupeds' reference gains (scaled by the robot's m·g·h, gains.py): measured in
    # physics on the G1, 100/3 rolled the soles onto their edges (the stiff PD, not the feedforward's
    # contact wrench, set the centre of pressure), 25/0.75 let the knees sag into a fall
    forces: FeedforwardOptions = field(default_factory=lambda: FeedforwardOptions(
        gains=GainOptions(stance_kp=50.0, stance_kd=1.5, swing_kp=50.0, swing_kd=1.5)))


class BipedFeedback:
    """The closed-loop state of one biped controller (see the module docstring)."""

    def __init__(self, robot: Robot, soles: list[Sole], side_foot: list[int], pendulum_height: float,
                 options: BipedFeedbackOptions | None = None):
        """``pendulum_height``: the height of the plan's pendulum (its ω, for the measured DCM)."""
        self.robot = robot
        self.options = o = options or BipedFeedbackOptions()
        self.soles, self.side_foot = soles, side_foot
        self.omega = math.sqrt(-float(robot.model.gravity.linear[2]) / pendulum_height)
        depth = float(np.mean([s.depth for s in soles]))
        est = o.estimator
        if est.foot_height_offset == 0.0 and est.foot_radius == 0.0:
            est = replace(est, foot_height_offset=depth)
        self._estimator_options = est
        self.estimator = BaseEstimator(robot, est)
        # the corners of each sole, in robot.feet order, as the feedforward's contact points
        by_foot: list[np.ndarray] = [np.zeros((0, 3)), np.zeros((0, 3))]
        for s in (LEFT, RIGHT):
            sole = soles[s]
            by_foot[side_foot[s]] = np.column_stack([sole.corners, np.full(len(sole.corners), -sole.depth)])
        self.feedforward = Feedforward(robot, o.forces, by_foot)
        self.data = robot.model.createData()
        self.estimate: BaseEstimate | None = None    # at the tick (propagated)
        self.fused: BaseEstimate | None = None       # at the newest measurement fused
        self.measurement: Measurement | None = None  # the newest measurement fused
        self.age = 0.0                               # from its instant to the tick (s)
        self.last_dcm: np.ndarray | None = None
        self.com = np.zeros(3)
        self._com_robot = np.zeros(3)  # the measured CoM in the estimate's world (before its placement on the plan)
        self.com_velocity = np.zeros(3)
        self._q: np.ndarray | None = None
        self._v: np.ndarray | None = None
        self.offset = np.zeros(2)      # the plan's standing feet − the measured ones (x, y)
        self._fids = [robot.frame_id(robot.feet[side_foot[s]]) for s in (LEFT, RIGHT)]  # per side
        self._ankles = [np.asarray(robot.legs[f], dtype=int)[-2:] for f in robot.feet]   # per foot (robot.feet)
        on_leg = np.zeros(robot.n_joints, dtype=bool)
        for f in robot.feet:
            on_leg[robot.legs[f]] = True
        waist = np.array([any(k in n for k in ("waist", "torso")) for n in robot.joint_names])
        self._arms = np.flatnonzero(~on_leg & ~waist)
        M = pin.crba(robot.model, robot.model.createData(), robot.q_stand)
        inertia = M[robot.idx_v, robot.idx_v][self._arms]
        effort = np.asarray(robot.model.effortLimit, dtype=float)[robot.idx_v][self._arms]
        self._arm_kp = np.minimum(o.arm_kp, np.where(effort > 0, effort / o.arm_saturation, o.arm_kp))
        self._arm_kd = 2.0 * np.sqrt(self._arm_kp * inertia)

    def reset(self, initial_xy: tuple[float, float] | None = None) -> None:
        """Start the estimate again (measurements resumed after a gap), at ``initial_xy`` when given."""
        opts = self._estimator_options
        if initial_xy is not None:
            opts = replace(opts, initial_xy=(float(initial_xy[0]), float(initial_xy[1])))
        self.estimator = BaseEstimator(self.robot, opts)
        self.estimate = self.fused = self.measurement = None
        self.age = 0.0
        self.last_dcm = None

    def _feet(self, per_side: list[_T]) -> list[_T]:
        """Per-side values → robot.feet order."""
        return [per_side[0], per_side[1]] if self.side_foot[LEFT] == 0 else [per_side[1], per_side[0]]

    def estimate_base(self, measurement: Measurement, dt: float, scheduler: BipedScheduler,
                      terrain: Terrain | None, stance: list[Footstep] | None = None, age: float = 0.0) -> BaseEstimate:
        """The base at this tick: ``measurement`` fused when it is newer than the last one fused (a repeat
        is not fused twice), then propagated by ``age`` (the time from its instant to the tick); the
        measured CoM and DCM with it, placed on ``stance`` (the plan's footsteps of the feet it stands on
        now; none: left in the estimate's world)."""
        if self.fused is None or measurement.time > self.fused.time:
            contacts = self._feet(scheduler.contacts)
            progress = planned_progress(scheduler.gait, self._feet(scheduler.leg_phases()), contacts)
            self.fused = self.estimator.update(measurement, dt, contacts, progress, terrain)
            self.measurement = measurement
        self.age = max(0.0, float(age))
        est = self.estimate = self.fused.propagated(self.age)
        r, m, d = self.robot, self.robot.model, self.data
        q = self.measured_configuration()
        v = np.zeros(r.nv)
        v[0:3] = est.rotation.T.dot(est.linear_velocity)
        v[3:6] = est.angular_velocity
        dq = self.measurement.joint_velocities if self.measurement is not None else None
        if dq is not None:
            v[r.idx_v] = dq
        pin.centerOfMass(m, d, q, v)
        self._com_robot, self.com_velocity = d.com[0].copy(), d.vcom[0].copy()
        self._q, self._v = q, v
        self.place(stance)
        return est

    def measured_configuration(self) -> np.ndarray:
        """q (nq) of the robot at the tick: the estimated base and the newest measurement's encoders moved on
        by their velocities over its age, clipped into the joint limits."""
        est, m, r = self.estimate, self.measurement, self.robot
        if est is None or m is None:
            raise RuntimeError("no measurement fused yet")
        joints = np.asarray(m.joint_positions, dtype=float)
        if self.age > 0.0 and m.joint_velocities is not None:
            joints = joints + np.asarray(m.joint_velocities, dtype=float) * self.age
        return r.clip(r.make_q(est.position, est.quat_xyzw, joints))

    def place(self, stance: list[Footstep] | None) -> None:
        """The measured CoM and DCM placed on the plan's standing footsteps ``stance`` (see the module
        docstring; none: in the estimate's world)."""
        m, d = self.robot.model, self.data
        self.offset = np.zeros(2)
        if stance:
            shift = [np.array([f.x, f.y]) - pin.updateFramePlacement(m, d, self._fids[f.side]).translation[:2]
                     for f in stance]
            self.offset = np.mean(shift, axis=0)
        self.com = self._com_robot.copy()
        self.com[:2] += self.offset
        self.last_dcm = self.com[:2] + self.com_velocity[:2] / self.omega

    def measured_feet(self) -> list[Footstep]:
        """Per side: the foot where the last estimate puts it (the frames of estimate_base's kinematics)."""
        out = []
        for side in (LEFT, RIGHT):
            M = pin.updateFramePlacement(self.robot.model, self.data, self._fids[side])
            p, R = M.translation, M.rotation
            out.append(Footstep(side, float(p[0]), float(p[1]), math.atan2(R[1, 0], R[0, 0])))
        return out

    def dcm(self) -> np.ndarray | None:
        """The measured DCM (x, y) for the tracking law, when the options use it."""
        return self.last_dcm if self.options.dcm_feedback else None

    def anchor(self, lipm: LipmPlan, dt: float) -> None:
        """Pull the plan's CoM toward the measured one (``com_tau``), within ``max_com_offset``."""
        o = self.options
        if self.last_dcm is None:
            return
        c = self.com[:2]
        if o.com_tau > 0:
            a = 1.0 - math.exp(-dt / o.com_tau)
            lipm.c = lipm.c + a * (c - lipm.c)
        off = lipm.c - c
        n = float(np.linalg.norm(off))
        if n > o.max_com_offset:
            lipm.c = c + off * (o.max_com_offset / n)

    def measured_footstep(self, planned: Footstep, est: BaseEstimate) -> Footstep:
        """The landed foot where the measured joints put it relative to the standing foot (placed
        on the plan with :attr:`offset`): position and heading."""
        foot = self.side_foot[planned.side]
        p = est.feet_kinematic[foot][:2] + self.offset
        yaw = planned.yaw
        if self._q is not None:   # the frames of the last estimate_base (centerOfMass ran the kinematics)
            fid = self.robot.frame_id(self.robot.feet[foot])
            R = pin.updateFramePlacement(self.robot.model, self.data, fid).rotation
            yaw = math.atan2(R[1, 0], R[0, 0])
        return Footstep(planned.side, float(p[0]), float(p[1]), yaw)

    def torques(self, contacts: list[bool], plan_com: np.ndarray, com_height_target: float, base_target: pin.SE3,
                plan_acceleration: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
        """(tau, kp, kd, status) at the measured configuration (see the module docstring);
        ``plan_acceleration`` (nv): the plan's tangent acceleration this tick (None: gravity only)."""
        o, est = self.options, self.estimate
        if est is None or self._q is None or self._v is None:
            raise RuntimeError("torques() needs an estimate: estimate_base() comes first")
        w2 = self.omega * self.omega
        a = np.zeros(6)       # world: the CoM's extra acceleration, the trunk's angular one
        a[0:2] = w2 * (self.com[:2] - plan_com[:2])
        a[2] = o.kp_height * (com_height_target - self.com[2]) - o.kd_height * self.com_velocity[2]
        R = est.rotation
        e_R = pin.log3(base_target.rotation.dot(R.T))
        a[3:6] = o.kp_attitude * e_R - o.kd_attitude * R.dot(est.angular_velocity)
        if o.inverse_dynamics and plan_acceleration is not None:
            # the feedback folded into the plan's base acceleration (base axes: pinocchio's tangent)
            acc = plan_acceleration.copy()
            acc[0:3] += R.T.dot(a[0:3])
            acc[3:6] += R.T.dot(a[3:6])
            tau, kp, kd, _, info = self.feedforward.compute(self._q, None, contacts, None, None, None, (self._v, acc))
        else:
            tau, kp, kd, _, info = self.feedforward.compute(self._q, None, contacts, None, None, a)
        self._override_gains(kp, kd, contacts)
        return tau, kp, kd, info.status

    def standing_torques(self, q: np.ndarray, contacts: list[bool]) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
        """(tau, kp, kd, status) holding the plan's configuration ``q`` still: gravity on the soles, no
        feedback (measurements lost: the robot, standing, keeps its load without a jump of torque)."""
        tau, kp, kd, _, info = self.feedforward.compute(q, None, contacts)
        self._override_gains(kp, kd, contacts)
        return tau, kp, kd, info.status

    def damping_gains(self) -> np.ndarray:
        """kd of every joint with both feet down (the safe mode after a fall: kp 0, these kd)."""
        kp, kd = self.feedforward.gains([True, True])
        self._override_gains(kp, kd, [True, True])
        return kd

    def _override_gains(self, kp: np.ndarray, kd: np.ndarray, contacts: list[bool]) -> None:
        """The arms' own gains, and the standing ankles' (options) where set."""
        o = self.options
        kp[self._arms], kd[self._arms] = self._arm_kp, self._arm_kd
        if o.ankle_kp is not None or o.ankle_kd is not None:
            for foot, down in enumerate(contacts):
                if down:
                    j = self._ankles[foot]
                    if o.ankle_kp is not None:
                        kp[j] = o.ankle_kp
                    if o.ankle_kd is not None:
                        kd[j] = o.ankle_kd
