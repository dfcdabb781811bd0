"""The biped walking controller: base command in, a balanced two-footed gait out, once per control tick.

It offers what :class:`~wbik.core.walking.controller.WalkingController` offers the streaming
service and the simulator (``tick(dt, command, measurement, measurement_age)``, ``state``,
``resume``, ``fall_reason``, ``check_command``, ``set_feet``, ``base``, ``scheduler``,
``base_target``, ``feedback``, ``q``), for a robot with two flat soles (:mod:`.soles`), and closes
the loop by the same rules: a measurement fused once and propagated over its age, the plan anchored
on the robot where it stands when the loop closes, standing while measurements are lost, a fall
(:class:`~wbik.core.walking.controller.FallOptions`) leaving the motors only damping until
:meth:`BipedController.resume`. One :meth:`BipedController.tick`:

1. the command, clamped to the robot's envelope (:class:`BipedEnvelope`), ramps the base
   integrator's velocity (acceleration-limited, :mod:`.base_command`);
2. walk or stop: a moving command opens a walk (:mod:`.biped_gait`), so does a zero one naming the
   ``walk`` gait (stepping in place); a ``stand`` command stops it at the next touch-down; a zero
   command without a gait, once the base is still and a step has brought the feet back side by side,
   stops it too (``auto_stand``);
3. at a lift-off, the swing foot's landing is the first footstep of :mod:`.footsteps` (planned at
   the integrator's velocity) and its flat swing (:mod:`.sole_swing`) starts;
4. the footsteps ahead and the phases of the gait make the ZMP plan; the pendulum (:mod:`.dcm`)
   advances under the ZMP of the DCM tracking law, inside the support polygon shrunk by the margin;
5. one IK step (:mod:`.biped_tracking`): soles on their stance or swing poses, the CoM on the
   pendulum at its height, the trunk upright at the feet's heading, arms and waist at rest;
6. with a measurement (closed loop, :mod:`.biped_feedback`), the base is estimated, the tracking
   law reads the estimated DCM and the setpoints carry the feedforward torques of the soles'
   contact wrenches and suggested gains.

Like the quadrupeds' controller it is a pure function of its inputs and its own state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import pinocchio as pin

from ..estimation import BaseEstimate
from ..measurement import Measurement
from ..motor import MotorCommand
from ..robot import Robot
from .arm_swing import ArmSwing, ArmSwingOptions
from .base_command import BaseCommand, BaseIntegrator, BaseLimits, BaseState
from .biped_feedback import BipedFeedback, BipedFeedbackOptions
from .biped_gait import BipedScheduler, BipedTiming
from .biped_tracking import BipedIK, BipedTrackingOptions
from .controller import FallOptions, WalkingState
from .dcm import LipmPlan, ZmpPhase, phase_end_dcm, reference, start_zmp
from .fall import fall_reason
from .footsteps import LEFT, RIGHT, Footstep, FootstepOptions, FootstepPlanner, compose, first_side, offsets_from_stance
from .pivot import leg_pivot
from .sole_swing import SoleSwing
from .soles import Sole, margin, robot_soles, shrink, shrunk, support_polygon
from .terrain import FlatTerrain, Terrain
from .tracking import StepInfo

T = TypeVar("T")
WALK_GAITS = ("walk",)   # the names a biped's command may carry besides "stand" (and none)


@dataclass
class BipedEnvelope:
    """The commands a biped follows: |vy| ≤ max_vy, −max_vx_backward ≤ vx ≤ max_vx, |ωz| ≤ max_wz."""

    max_vx: float = 0.4            # m/s
    max_vx_backward: float = 0.2   # m/s
    max_vy: float = 0.15           # m/s
    max_wz: float = 0.5            # rad/s

    def contains(self, vx: float, vy: float, wz: float, tol: float = 1e-9) -> bool:
        return (-self.max_vx_backward - tol <= vx <= self.max_vx + tol and abs(vy) <= self.max_vy + tol
                and abs(wz) <= self.max_wz + tol)

    def clamp(self, vx: float, vy: float, wz: float) -> tuple[float, float, float]:
        return (min(max(vx, -self.max_vx_backward), self.max_vx), min(max(vy, -self.max_vy), self.max_vy),
                min(max(wz, -self.max_wz), self.max_wz))

    def describe(self) -> str:
        return (f"vx {-self.max_vx_backward:+.2f} to {self.max_vx:+.2f} m/s, |vy| <= {self.max_vy:.2f} m/s, "
                f"|wz| <= {self.max_wz:.2f} rad/s")


@dataclass
class BipedOptions:
    timing: BipedTiming = field(default_factory=BipedTiming)
    envelope: BipedEnvelope = field(default_factory=BipedEnvelope)
    apex_height: float = 0.05        # m, the sole's clearance at mid-swing
    swing_rise: float = 0.0          # share of a swing at each end with the sole moving straight up or down
    com_lowering: float = 0.0        # m, the walking CoM below the standing pose's
    # m, added to the CoM's height for the pendulum's ω (the legs leaning about the ankles as the pelvis
    # moves the CoM: :mod:`.pivot`); None: computed from the model at the standing pose, 0: the plain LIPM
    leg_pivot: float | None = None
    spacing: float | None = None     # m, the feet's lateral distance while walking (None: the standing pose's)
    zmp_margin: float = 0.015        # m, the planned ZMP keeps this far inside the support polygon
    # m: the plan's supports and the feedforward's contact points are the model's soles shrunk by this much
    # (the centre of pressure is asked no nearer an edge than that): a model's sole is not the robot's
    # (rounded or rubber edges, capsules or a mesh that touch where the URDF's corners do not), and a foot
    # asked for its very edge rolls onto it (docs/walking-bipeds.md). The footsteps keep the full soles apart.
    sole_margin: float = 0.01
    dcm_gain: float = 3.0            # k (1/s) of the DCM tracking law
    horizon: int = 4                 # footsteps planned ahead for the ZMP plan
    max_step_adjust: float = 0.08    # m: how far a landing may move from its nominal place (step adjustment)
    adjust_until: float = 0.75       # share of a swing after which its landing is kept
    adjust_speed: float = 0.5        # m/s: how fast an adjusted landing may move during a swing
    auto_stand: bool = True          # a zero command without a gait: stop once still, the feet side by side
    # per step: the share of the last landing's shortfall (where the foot was measured to land against where
    # the command alone would put it) added to the footsteps' velocity; 0: off
    stride_feedback: float = 0.1
    max_stride_correction: float = 0.5   # the correction's bound, as a share of the commanded velocity
    max_lin_acc: float = 0.2         # m/s², the base integrator's ramp (faster: the DCM cannot follow within a step)
    max_ang_acc: float = 0.4         # rad/s²
    footsteps: FootstepOptions = field(default_factory=FootstepOptions)
    tracking: BipedTrackingOptions = field(default_factory=BipedTrackingOptions)
    # the upper body swings against the legs' yaw momentum (:mod:`.arm_swing`; gain 0: off)
    arm_swing: ArmSwingOptions = field(default_factory=ArmSwingOptions)
    feedback: BipedFeedbackOptions = field(default_factory=BipedFeedbackOptions)
    fall: FallOptions = field(default_factory=FallOptions)


@dataclass
class BipedPlan:
    """What a biped's tick planned (world frame; the state message reports it)."""

    phase: str                       # stand, start, left, right (the stance foot of a single support), double, stop
    zmp: np.ndarray                  # (x, y, z) the ZMP held over the tick
    zmp_margin: float                # signed distance of the ZMP to the support polygon's edge (m)
    com: np.ndarray                  # (x, y, z) planned
    dcm: np.ndarray                  # (x, y, z) planned capture point
    footsteps: list[tuple[str, np.ndarray, float, float]]  # (frame, ground position, heading, time to touch-down)
    dcm_measured: np.ndarray | None = None  # closed loop: the estimated capture point


@dataclass
class BipedWalkingState(WalkingState):
    biped: BipedPlan | None = None


def _se3(x: float, y: float, z: float, yaw: float) -> pin.SE3:
    c, s = math.cos(yaw), math.sin(yaw)
    return pin.SE3(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([x, y, z]))


def _yaw(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


# Per-robot gait settings measured on the named bipeds (docs/walking-bipeds.md); other URDFs get the defaults.
PRESETS: dict[str, dict[str, object]] = {
    "g1": {"envelope": BipedEnvelope(0.4, 0.2, 0.15, 0.5)},
    "talos": {"envelope": BipedEnvelope(0.3, 0.15, 0.1, 0.4), "timing": BipedTiming(0.6, 0.15, 0.8, 0.8),
              "spacing": 0.2, "apex_height": 0.06},
}


def biped_options(robot: Robot) -> BipedOptions:
    """The options a robot walks with by default: :data:`PRESETS` for the named bipeds."""
    return BipedOptions(**PRESETS.get(robot.name, {}))  # type: ignore[arg-type]


class BipedController:
    def __init__(self, robot: Robot, terrain: Terrain | None = None, options: BipedOptions | None = None,
                 start: Sequence[float] = (0.0, 0.0, 0.0)):
        """``start`` = (x, y, yaw) of the base on the terrain."""
        soles = robot_soles(robot)
        if soles is None or len(soles) != 2:
            raise ValueError(f"robot {robot.name!r} has no two flat soles: the biped gait needs them")
        self.robot = robot
        self.terrain = terrain or FlatTerrain()
        self.options = o = options or biped_options(robot)
        o.timing.validate()
        self.n_feet = 2
        self.can_walk = True
        self.time = 0.0
        m = robot.model
        self.fk_data = m.createData()
        self.foot_ids = [robot.frame_id(f) for f in robot.feet]
        # sides: which of robot.feet is the left one (larger y in the standing pose)
        q0 = robot.q_stand
        pin.framesForwardKinematics(m, self.fk_data, q0)
        feet0 = [self.fk_data.oMf[f] for f in self.foot_ids]
        left = 0 if feet0[0].translation[1] >= feet0[1].translation[1] else 1
        self.side_foot = [left, 1 - left]                  # side → index into robot.feet
        full = [soles[self.side_foot[s]] for s in (LEFT, RIGHT)]
        self.soles: list[Sole] = [shrunk(sole, o.sole_margin) for sole in full]
        feet_xy = np.array([feet0[self.side_foot[s]].translation[:2] for s in (LEFT, RIGHT)])
        feet_yaw = [_yaw(feet0[self.side_foot[s]].rotation) for s in (LEFT, RIGHT)]
        offsets = offsets_from_stance(feet_xy, feet_yaw, q0[:2], 0.0, o.spacing)
        self.planner = FootstepPlanner(offsets, [s.box[:4] for s in full], o.footsteps)

        # heights: the CoM and the base above the soles in the standing pose
        pin.centerOfMass(m, self.fk_data, q0)
        com0 = self.fk_data.com[0].copy()
        sole_z = float(np.mean([feet0[self.side_foot[s]].translation[2] - self.soles[s].depth for s in (LEFT, RIGHT)]))
        self.com_height = float(com0[2] - sole_z) - o.com_lowering
        self.stand_height = float(q0[2] - sole_z)
        self.com_offset = com0[:2] - q0[:2]                # CoM − base in the base's heading frame (yaw 0)
        # the pendulum's height: the CoM's plus the legs' pivot (the ZMP of the whole body under the plan's
        # CoM accelerations, :mod:`.pivot`)
        self.leg_pivot = float(o.leg_pivot) if o.leg_pivot is not None else leg_pivot(robot, q0)
        self.pendulum_height = self.com_height + self.leg_pivot
        self.mass = float(pin.computeTotalMass(m))

        limits = BaseLimits(max_vx=max(o.envelope.max_vx, o.envelope.max_vx_backward), max_vy=o.envelope.max_vy,
                            max_wz=o.envelope.max_wz, max_lin_acc=o.max_lin_acc, max_ang_acc=o.max_ang_acc,
                            height_range=(self.stand_height - 0.1 * self.com_height, self.stand_height))
        self.base = BaseIntegrator(limits, BaseState(x=start[0], y=start[1], yaw=start[2], height=self.stand_height),
                                   self.stand_height)
        self.scheduler = BipedScheduler(o.timing)
        frame0 = (float(start[0]), float(start[1]), float(start[2]))
        self.stance = [Footstep(s, *compose(frame0, offsets[s])) for s in (LEFT, RIGHT)]
        self.swing: SoleSwing | None = None
        self.swing_target: Footstep | None = None
        self._dt = 0.002
        self._centres: dict[Footstep, np.ndarray] = {}
        self._betas: dict[tuple[float, ...], float] = {}
        self._adjusted = 0.0      # m, how far the last swing's landing was moved from its nominal place
        self._v_corr = np.zeros(2)                     # the stride feedback's velocity correction (heading frame)
        self._liftoff_support: Footstep | None = None  # the support of the swing in progress
        self._liftoff_nominal: Footstep | None = None  # its landing at the command alone, planned at its lift-off
        self.adjustment = np.zeros(2)
        self._gravity = float(-m.gravity.linear[2])
        self._v_plan: np.ndarray | None = None       # the plan's tangent velocity over the last tick
        self._a_plan: np.ndarray | None = None       # its acceleration, low-passed
        self._landed: list[Footstep | None] = [None, None]  # closed loop: where each foot was measured to land
        self._nominal_memo: dict[tuple[object, ...], tuple[list[Footstep], list[ZmpPhase], np.ndarray]] = {}
        self._support_memo: dict[tuple[object, ...], tuple[np.ndarray, np.ndarray]] = {}
        self._frozen_memo: dict[tuple[object, ...], tuple[list[Footstep], list[ZmpPhase]]] = {}
        centre = self._stance_midpoint()
        self.lipm = LipmPlan(centre, self.pendulum_height, o.dcm_gain, o.zmp_margin, float(-m.gravity.linear[2]))
        self._start_zmp: np.ndarray | None = None   # the ZMP a walk starts from (dcm.start_zmp)
        self._stop_from: np.ndarray | None = None    # the ZMP a stop starts from
        self.arm_swing = ArmSwing(robot, o.arm_swing)
        self.tracker = BipedIK(robot, o.tracking,
                               (self.arm_swing.upper, o.arm_swing.weight) if self.arm_swing.enabled else None)
        self.feedback = BipedFeedback(robot, self.soles, self.side_foot, self.pendulum_height, o.feedback)
        self._report_plan: BipedPlan | None = None
        self.sole_targets = self._sole_poses(0.0)[0]
        self.com_target = self._com_target()
        self.base_target = self._base_pose()
        self.q = self.tracker.settle(q0.copy(), self._feet_order(self.sole_targets), self.com_target, self.base_target)
        self.last_step = StepInfo()
        self.feedback.reset(initial_xy=(float(self.base_target.translation[0]), float(self.base_target.translation[1])))
        self._contacts = [True, True]   # robot.feet order, of the last tick
        self._vels = [np.zeros(3), np.zeros(3)]  # per side, the soles' target velocities of the last tick
        self.fall_reason = ""           # set when a fall is detected; cleared by resume()
        self._fall_time = 0.0           # how long the estimate has been beyond a fall limit (s)
        self._was_closed = False        # a measurement closed the loop once
        self._measured_at = -math.inf   # controller time of the last tick with a measurement
        self._fused_at = -math.inf      # controller time the newest fused measurement was first handed
        self._fused_now = False         # this tick fused a new measurement
        self._anchored_now = False      # this tick anchored the plan on the robot

    # -- geometry -------------------------------------------------------------------------------
    def _ground(self, x: float, y: float) -> float:
        return self.terrain.height(x, y)

    def _sole_center(self, step: Footstep) -> np.ndarray:
        """The centre of ``step``'s sole on the ground (memoised: a tick asks for each several times)."""
        c = self._centres.get(step)
        if c is None:
            if len(self._centres) > 64:
                self._centres.clear()
            c = self._centres[step] = self.soles[step.side].world_center(step.x, step.y, step.yaw)
        return c

    def _stance_midpoint(self) -> np.ndarray:
        out: np.ndarray = 0.5 * (self._sole_center(self.stance[LEFT]) + self._sole_center(self.stance[RIGHT]))
        return out

    def _feet_order(self, by_side: list[T]) -> list[T]:
        """Per-side values → robot.feet order."""
        return [by_side[0], by_side[1]] if self.side_foot[LEFT] == 0 else [by_side[1], by_side[0]]

    def _sole_pose(self, step: Footstep) -> pin.SE3:
        return _se3(step.x, step.y, self._ground(step.x, step.y) + self.soles[step.side].depth, step.yaw)

    def _sole_poses(self, t_swing: float) -> tuple[list[pin.SE3], list[np.ndarray]]:
        """Per side: the foot frame's pose target, and its linear velocity, at ``t_swing`` into the swing."""
        poses, vels = [], []
        sw = self.scheduler.swing
        for s in (LEFT, RIGHT):
            if s == sw and self.swing is not None:
                p, yaw, v, _ = self.swing.evaluate(t_swing)
                poses.append(_se3(p[0], p[1], p[2], yaw))
                vels.append(v)
            else:
                poses.append(self._sole_pose(self.stance[s]))
                vels.append(np.zeros(3))
        return poses, vels

    def _heading(self, poses: list[pin.SE3]) -> float:
        a, b = _yaw(poses[0].rotation), _yaw(poses[1].rotation)
        return a + 0.5 * math.remainder(b - a, math.tau)

    def _com_target(self) -> np.ndarray:
        c = self.lipm.c
        ground = self._ground(*self._stance_midpoint())
        dh = self.base.state.height - self.stand_height
        return np.array([c[0], c[1], ground + self.com_height + dh])

    def _base_pose(self) -> pin.SE3:
        b = self.base.state
        yaw = self._heading(self.sole_targets)
        cy, sy = math.cos(yaw), math.sin(yaw)
        off = self.com_offset
        x = self.com_target[0] - (cy * off[0] - sy * off[1])
        y = self.com_target[1] - (sy * off[0] + cy * off[1])
        z = self._ground(*self._stance_midpoint()) + b.height
        R = pin.rpy.rpyToMatrix(0.0, 0.0, yaw).dot(pin.rpy.rpyToMatrix(b.roll, b.pitch, 0.0))
        return pin.SE3(R, np.array([x, y, z]))

    # -- commands -------------------------------------------------------------------------------
    def check_command(self, cmd: BaseCommand) -> None:
        """Raise ValueError for a command this biped does not follow: a quadruped's gait, or a
        velocity outside its envelope."""
        if cmd.gait not in (None, "", "stand", *WALK_GAITS):
            raise ValueError(f"robot {self.robot.name!r} is a biped: gait {cmd.gait!r} is for four legs (use "
                             "'walk', 'stand' or none)")
        env = self.options.envelope
        if not env.contains(cmd.vx, cmd.vy, cmd.wz):
            raise ValueError(f"command (vx {cmd.vx:g}, vy {cmd.vy:g}, wz {cmd.wz:g}) is outside the walking "
                             f"envelope of robot {self.robot.name!r}: {env.describe()}")

    def set_gait(self, name: str) -> None:
        """``walk`` steps (in place at a zero command); ``stand`` stops at the next touch-down."""
        if name == "stand":
            self.scheduler.request_stop()
        elif name in WALK_GAITS:
            self._request_walk(self.base.state)
        else:
            raise ValueError(f"robot {self.robot.name!r} is a biped: use gait 'walk' or 'stand', not {name!r}")

    def set_feet(self, targets: dict[str, np.ndarray] | None) -> None:
        """Direct foot targets are not offered for bipeds yet: an empty request is accepted, any
        other raises ValueError."""
        if targets:
            raise ValueError(f"robot {self.robot.name!r} is a biped: direct foot targets are not supported; "
                             "send base commands")

    def _request_walk(self, b: BaseState) -> None:
        sch = self.scheduler
        if sch.phase == "stand":
            sch.request_walk(first_side(b.vy, b.wz))
            self._start_zmp = None
        else:
            sch.request_walk(first_side(b.vy, b.wz))

    def _update_requests(self, cmd: BaseCommand, b: BaseState) -> None:
        sch = self.scheduler
        still = abs(b.vx) + abs(b.vy) + abs(b.wz) <= 1e-6
        if cmd.gait == "stand":
            if sch.walking and not sch.stopping:
                sch.request_stop()
            return
        if not cmd.is_zero or not still or cmd.gait in WALK_GAITS:   # naming the walk at zero: in place
            if not sch.walking or sch.stopping:
                self._request_walk(b)
            return
        # still and commanded to stay: stop after the next step, decided in double support (the step's
        # whole swing then plans toward the stop), once a step has brought the feet back side by side
        if self.options.auto_stand and sch.phase == "double" and not sch.stopping:
            a, b_ = self.stance[LEFT], self.stance[RIGHT]
            if self._adjusted < 0.01 and self.planner.is_nominal(a, b_, tol=0.02, yaw_tol=0.03):
                sch.request_stop()

    # -- the plan ---------------------------------------------------------------------------
    def _velocity(self) -> tuple[float, float, float]:
        b = self.base.state
        c = self._v_corr
        return (b.vx + float(c[0]), b.vy + float(c[1]), b.wz)

    def _stride_feedback(self, side: int, landed: Footstep) -> None:
        """At a touch-down: correct the footsteps' velocity by the share ``stride_feedback`` of how far
        the foot landed short of (or beyond) where the command alone put it at its lift-off (the
        footstep from the same support at the integrator's velocity then), in the support's heading frame."""
        o, b = self.options, self.base.state
        k, nominal = o.stride_feedback, self._liftoff_nominal
        if k <= 0.0 or nominal is None or nominal.side != side:
            return
        v = np.array([b.vx, b.vy])
        if not np.any(v):
            self._v_corr[:] = 0.0
            return
        yaw = self._liftoff_support.yaw if self._liftoff_support is not None else nominal.yaw
        c, s_ = math.cos(yaw), math.sin(yaw)
        dx, dy = nominal.x - landed.x, nominal.y - landed.y
        short = np.array([c * dx + s_ * dy, -s_ * dx + c * dy])
        self._v_corr += k * short / o.timing.step
        bound = o.max_stride_correction * np.abs(v)
        np.clip(self._v_corr, -bound, bound, out=self._v_corr)

    def _nominal(self, support: Footstep, side: int, n: int) -> tuple[list[Footstep], list[ZmpPhase], np.ndarray]:
        """``n`` footsteps after ``support`` at the integrator's velocity, the ZMP plan through them
        and its DCM at the end of the current phase (memoised: in a steady walk they do not change
        from tick to tick)."""
        v = self._velocity()
        sch = self.scheduler
        key = (self._key(support), side, v, n, sch.phase, sch.support, self._start_zmp_key(), self._centre_key())
        hit = self._nominal_memo.get(key)
        if hit is None:
            steps = self.planner.plan(support, side, v, self.options.timing.step, n)
            phases = self._phases(steps)
            if len(self._nominal_memo) > 32:
                self._nominal_memo.clear()
            hit = self._nominal_memo[key] = (steps, phases, phase_end_dcm(phases, self.lipm.omega))
        return hit

    def _start_zmp_key(self) -> tuple[float, ...] | None:
        return None if self._start_zmp is None else tuple(self._start_zmp.tolist())

    @staticmethod
    def _key(step: Footstep) -> tuple[int, float, float, float]:
        """A footstep as a memo key, to 1 mm and 1 mrad: in closed loop a standing foot's target creeps
        toward where it landed, and plans whose feet differ by less than that are the same plan
        (their ZMP references differ by under a millimetre, against a margin of 15)."""
        return (step.side, round(step.x, 3), round(step.y, 3), round(step.yaw, 3))

    def _centre_key(self) -> tuple[object, ...]:
        return (self._key(self.stance[LEFT]), self._key(self.stance[RIGHT]))

    def _plan(self, dcm: np.ndarray) -> tuple[list[Footstep], list[ZmpPhase], np.ndarray, np.ndarray]:
        """(footsteps ahead, ZMP phases, p_ref, ξ_ref) now. In single support until ``adjust_until``
        of the swing, the swing's landing and the footsteps after it are shifted by the step
        adjustment (:meth:`_adjustment`) for ``dcm``, the plan's or the measured one."""
        sch, o = self.scheduler, self.options
        w = self.lipm.omega
        tau = 0.0 if sch.phase == "stop" else sch.t
        if sch.phase in ("stand", "stop") or (sch.phase == "single" and self.swing_target is None):
            phases = self._phases([])
            p, xi = reference(phases, tau, w)
            return [], phases, p, xi
        n = 1 if sch.stopping else o.horizon
        if sch.phase in ("start", "double"):
            side = sch.first if sch.phase == "start" else 1 - sch.support
            steps, phases, _ = self._nominal(self.stance[sch.support], side, n)
            p, xi = reference(phases, tau, w)
            return steps, phases, p, xi
        support = self.stance[sch.support]
        assert self.swing_target is not None
        if sch.t >= o.adjust_until * o.timing.single_support:   # the landing is kept from here on
            key = (self._key(self.swing_target), self._velocity(), n, sch.support, self._centre_key())
            hit = self._frozen_memo.get(key)
            if hit is None:
                v, T = self._velocity(), o.timing.step
                steps = [self.swing_target, *self.planner.plan(self.swing_target, sch.support, v, T, n - 1)]
                self._frozen_memo.clear()
                hit = self._frozen_memo[key] = (steps, self._phases(steps))
            steps, phases = hit
            p, xi = reference(phases, tau, w)
            return steps, phases, p, xi
        nominal, phases, xi_end = self._nominal(support, 1 - sch.support, n)
        delta, beta = self._adjustment(nominal, phases, xi_end, dcm)
        self._adjusted = float(math.hypot(delta[0], delta[1]))
        self.adjustment = delta
        first = nominal[0]
        if self._adjusted > 0.0:
            first = self.planner.landing(support, (first.x + delta[0], first.y + delta[1], first.yaw), first.side,
                                         frame_given=False)
        landing = self._rate_limited(first)
        if landing != self.swing_target and self.swing is not None:
            self.swing.retarget(self._sole_pose(landing).translation, landing.yaw)
            self.swing_target = landing
        # every footstep ahead moves with the landing (by what it moved after the outward clearance and
        # the rate limit), so the reference at touch-down moves by β times that: no recursion to redo
        dx, dy = landing.x - nominal[0].x, landing.y - nominal[0].y
        if dx or dy:
            steps = [landing, *(Footstep(f.side, f.x + dx, f.y + dy, f.yaw) for f in nominal[1:])]
            xi_end = xi_end + beta * np.array((dx, dy))
        else:
            steps = nominal
        p_c = phases[0].end
        xi = p_c + (xi_end - p_c) * math.exp(-w * sch.remaining)   # the single support's ZMP stays on p_c
        return steps, phases, p_c.copy(), xi

    def _settle_footholds(self, dt: float) -> None:
        """Move each standing foot's target toward where it was measured at touch-down, at most
        ``foothold_speed`` (m/s, and rad/s for the heading) per second."""
        step = self.options.feedback.foothold_speed * dt
        for side in (LEFT, RIGHT):
            goal = self._landed[side]
            if goal is None or self.scheduler.swing == side:
                continue
            cur = self.stance[side]
            dx, dy, dyaw = goal.x - cur.x, goal.y - cur.y, math.remainder(goal.yaw - cur.yaw, math.tau)
            n = math.hypot(dx, dy)
            a = 1.0 if n <= step else step / n
            yaw = cur.yaw + max(min(dyaw, step), -step)
            self.stance[side] = Footstep(side, cur.x + a * dx, cur.y + a * dy, yaw)
            if a == 1.0 and abs(dyaw) <= step:
                self._landed[side] = None

    def _rate_limited(self, landing: Footstep) -> Footstep:
        """``landing`` no further than ``adjust_speed``·dt from the swing's current one (no foot jumps in the air)."""
        cur = self.swing_target
        if cur is None:
            return landing
        dx, dy = landing.x - cur.x, landing.y - cur.y
        n = math.hypot(dx, dy)
        step = self.options.adjust_speed * self._dt
        if n <= step:
            return landing
        return Footstep(landing.side, cur.x + dx * step / n, cur.y + dy * step / n, landing.yaw)

    def _adjustment(self, nominal: list[Footstep], phases: list[ZmpPhase], xi_end: np.ndarray,
                    dcm: np.ndarray) -> tuple[np.ndarray, float]:
        """(δ, β): δ (x, y) the shift of every footstep ahead that makes the plan's DCM at this
        touch-down the one the robot reaches with the ZMP held on the stance sole's centre,

            ξ_T = p_c + (ξ − p_c)·e^{ωτ},   δ = (ξ_T − ξ_T,ref) / β,

        ξ_T,ref (``xi_end``) the reference at touch-down for the ``nominal`` footsteps and β its
        sensitivity to a uniform shift of them (the double support after touch-down starts from
        p_c, which stays); bounded by ``max_step_adjust``."""
        w = self.lipm.omega
        key = tuple(ph.duration for ph in phases[1:])   # β depends on the timing ahead only
        beta = self._betas.get(key)
        if beta is None:
            unit = [Footstep(f.side, f.x + 1.0, f.y, f.yaw) for f in nominal]
            beta = self._betas[key] = float(phase_end_dcm(self._phases(unit), w)[0] - xi_end[0])
        if beta <= 1e-6:
            return np.zeros(2), beta
        p_c = phases[0].end
        xi_T = p_c + (dcm - p_c) * math.exp(w * self.scheduler.remaining)
        delta: np.ndarray = (xi_T - xi_end) / beta
        n = float(math.hypot(delta[0], delta[1]))
        if n < 1e-9:
            return np.zeros(2), beta
        limit = self.options.max_step_adjust
        if n > limit:
            delta *= limit / n
        return delta, beta

    def _phases(self, future: list[Footstep]) -> list[ZmpPhase]:
        """The ZMP plan from now (``phases[0]`` the current phase): a single support on the stance
        sole and a double support to the next sole per footstep ahead, the last double support a
        stop between the last two feet, then standing there."""
        sch, t = self.scheduler, self.options.timing
        centre = {s: self._sole_center(self.stance[s]) for s in (LEFT, RIGHT)}
        if sch.phase == "stand":
            mid = self._stance_midpoint()
            return [ZmpPhase(math.inf, mid, mid)]
        if sch.phase == "stop":
            mid = self._stance_midpoint()
            p0 = self._stop_from if self._stop_from is not None else centre[1 - sch.support]
            if sch.previous == "single":  # after a step: the weight onto the foot that landed, then between the feet
                return self._stop_phases(p0, centre[sch.support], mid, sch.t)
            return self._stop_phases(p0, p0, mid, t.double_support + sch.t)
        out: list[ZmpPhase] = []
        last = centre[sch.support]
        if sch.phase == "start":
            p0 = self._start_zmp if self._start_zmp is not None else self._stance_midpoint()
            out.append(ZmpPhase(t.start, p0, last))
        elif sch.phase == "double":
            out.append(ZmpPhase(t.double_support, centre[1 - sch.support], last))
        n = len(future)
        for k, step in enumerate(future):
            out.append(ZmpPhase(t.single_support, last, last))
            nxt = self._sole_center(step)
            if k < n - 1:
                out.append(ZmpPhase(t.double_support, last, nxt))
                last = nxt
            else:
                return out + self._stop_phases(last, nxt, 0.5 * (last + nxt), 0.0)
        out.append(ZmpPhase(math.inf, last, last))
        return out

    def _stop_phases(self, p_from: np.ndarray, p_new: np.ndarray, mid: np.ndarray, elapsed: float) -> list[ZmpPhase]:
        """A stop after a step, ``elapsed`` seconds into it: the ZMP onto the sole that landed within a
        double support (as when walking on: the DCM at touch-down is a walking one), then between the
        feet over the rest of the stop's time, then standing there."""
        t = self.options.timing
        ds, settle = t.double_support, max(t.stop - t.double_support, t.double_support)
        out = []
        if elapsed < ds:
            out.append(ZmpPhase(ds - elapsed, p_from + (p_new - p_from) * (elapsed / ds), p_new))
            elapsed = ds
        if elapsed < ds + settle:
            a = (elapsed - ds) / settle
            out.append(ZmpPhase(ds + settle - elapsed, p_new + (mid - p_new) * a, mid))
        out.append(ZmpPhase(math.inf, mid, mid))
        return out

    def _support(self) -> tuple[np.ndarray, np.ndarray]:
        """The support polygon now, and the same shrunk by the margin (memoised per stance)."""
        sch = self.scheduler
        single = sch.phase == "single"
        key = (self._key(self.stance[sch.support]),) if single else self._centre_key()
        hit = self._support_memo.get(key)
        if hit is None:
            if single:
                s = self.stance[sch.support]
                poly = self.soles[s.side].world_corners(s.x, s.y, s.yaw)
            else:
                poly = support_polygon(self.soles, [self.stance[LEFT].pose, self.stance[RIGHT].pose])
            if len(self._support_memo) > 16:
                self._support_memo.clear()
            hit = self._support_memo[key] = (poly, shrink(poly, self.options.zmp_margin))
        return hit

    # -- the tick -------------------------------------------------------------------------------
    def tick(self, dt: float, command: BaseCommand | None = None, measurement: Measurement | None = None,
             measurement_age: float | None = None) -> BipedWalkingState:
        """Advance the plan by ``dt`` and return the setpoints (see the module docstring).

        As :meth:`WalkingController.tick <wbik.core.walking.controller.WalkingController.tick>`: a
        ``measurement`` is fused once and the estimate propagated by ``measurement_age`` (None: the
        controller's own time since it was first handed); the first one, or the first after
        ``feedback.estimate_hold`` without any, anchors the plan on the robot where it stands; once the
        loop was closed, ticks without one stand the robot; a fall seen in the estimate
        (:class:`~wbik.core.walking.controller.FallOptions`) leaves the motors only damping until
        :meth:`resume`."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        o, fb = self.options, self.feedback
        cmd = command or BaseCommand()
        self.time += dt
        self._dt = dt
        est = None
        if measurement is not None:
            est = self._observe(measurement, dt, measurement_age)
            if self.fall_reason or self._fallen(est, dt):
                return self._safe_tick(est)
            fb.anchor(self.lipm, dt)
        elif self.fall_reason:
            return self._safe_tick(None)  # fallen and unmeasured: still only damping
        elif fb.fused is not None and self.time - self._measured_at > fb.options.estimate_hold:
            fb.reset()  # measurements gone for longer than the hold: the next one anchors the plan again
        lost = est is None and self._was_closed
        sch = self.scheduler
        vx, vy, wz = o.envelope.clamp(cmd.vx, cmd.vy, cmd.wz) if cmd.gait != "stand" and not lost else (0.0, 0.0, 0.0)
        if sch.phase in ("stop", "stand") and cmd.gait == "stand":
            vx = vy = wz = 0.0
        cmd_c = BaseCommand(vx, vy, wz, cmd.height, cmd.roll, cmd.pitch, "stand" if lost else cmd.gait)
        b = self.base.step(dt, cmd_c)
        self._update_requests(cmd_c, b)

        # gait events
        ev = sch.step(dt)
        if ev.touch_down is not None and self.swing_target is not None:
            self.stance[ev.touch_down] = self.swing_target
            # closed loop: the foot stands where it is measured, reached from the plan's landing at a
            # bounded speed over its stance (a jump of the target would jerk the whole body)
            self._landed[ev.touch_down] = (self.feedback.measured_footstep(self.swing_target, est)
                                           if est is not None and o.feedback.measured_footholds else None)
            landed = self._landed[ev.touch_down] or self.swing_target
            self._stride_feedback(ev.touch_down, landed)
            self.swing, self.swing_target = None, None
        self._settle_footholds(dt)
        if ev.lift_off is not None:
            side = ev.lift_off
            support = self.stance[1 - side]
            target = self.planner.plan(support, side, self._velocity(), o.timing.step, 1)[0]
            self._liftoff_support = support
            b0 = self.base.state
            self._liftoff_nominal = self.planner.plan(support, side, (b0.vx, b0.vy, b0.wz), o.timing.step, 1)[0]
            start = self.stance[side]
            p0 = self._sole_pose(start).translation
            p1 = self._sole_pose(target).translation
            self.swing = SoleSwing(p0, start.yaw, p1, target.yaw, o.timing.single_support, o.apex_height,
                                   o.swing_rise)
            self.swing_target = target

        # the ZMP plan and the pendulum
        if sch.phase != "stop":
            self._stop_from = None
        elif self._stop_from is None:
            self._stop_from = self.lipm.zmp.copy()  # where the weight is when the stop begins
        dcm_in = self.feedback.dcm() if est is not None else None
        if sch.phase == "start" and self._start_zmp is None:
            # the walk opens from the ZMP for which the reference DCM is the robot's own (dcm.start_zmp)
            self._start_zmp = self._stance_midpoint()
            _, phases, _ = self._nominal(self.stance[sch.support], sch.first, o.horizon)
            self._start_zmp = start_zmp(self.lipm.dcm if dcm_in is None else dcm_in, phases[0].end,
                                        phase_end_dcm(phases, self.lipm.omega), o.timing.start, self.lipm.omega)
        if sch.phase == "stand":
            self._start_zmp = None
        step_dcm = self.lipm.dcm if dcm_in is None or not o.feedback.adjust_to_measured else dcm_in
        future, phases, p_ref, xi_ref = self._plan(step_dcm)
        poly, allowed = self._support()
        p = self.lipm.track(p_ref, xi_ref, allowed, dcm_in)
        sole_prev, com_prev, base_prev = self.sole_targets, self.com_target, self.base_target
        self.lipm.advance(dt, p)

        # targets at t + dt
        t_sw = sch.t if sch.phase == "single" else 0.0
        self.sole_targets, vels = self._sole_poses(t_sw)
        self.com_target = self._com_target()
        self.base_target = self._base_pose()
        b.x, b.y, b.yaw = float(self.base_target.translation[0]), float(self.base_target.translation[1]), \
            self._heading(self.sole_targets)

        contacts_side = sch.contacts
        contacts = [contacts_side[LEFT], contacts_side[RIGHT]] if self.side_foot[LEFT] == 0 else \
            [contacts_side[RIGHT], contacts_side[LEFT]]
        q_from = self.q
        q_prev = self.q
        q_next, self.last_step = self.tracker.step(
            q_from, dt, self._feet_order(sole_prev), self._feet_order(self.sole_targets), com_prev,
            self.com_target, base_prev, self.base_target, contacts)
        if self.last_step.failed:
            q_next = q_prev
        self.q = q_next
        v_plan = pin.difference(self.robot.model, q_prev, q_next) / dt
        if self._v_plan is not None:   # the plan's acceleration, low-passed (finite differences of a QP's output)
            raw = (v_plan - self._v_plan) / dt
            tau = o.feedback.acceleration_tau
            a = 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0
            self._a_plan = a * raw if self._a_plan is None else self._a_plan + a * (raw - self._a_plan)
        # the tick that anchored the plan steps the IK from the measured configuration onto the plan's
        # targets: a correction, not a motion (its velocity would read as an acceleration spike next tick)
        self._v_plan = None if self._anchored_now else v_plan
        if self.arm_swing.enabled:   # the upper body's target for the next tick, against the legs' yaw momentum
            self.tracker.set_upper_body(self.arm_swing.step(q_next, v_plan if self._v_plan is not None else
                                                            np.zeros_like(v_plan), dt))
        accel = self._a_plan
        q_from_motor = q_next if self._anchored_now else q_prev  # anchored: no setpoint velocity for the correction
        motor, ff_status = self._motor(q_from_motor, dt, contacts, est, lost, com_prev, accel)
        self._report_plan = self._report(p, poly, future)
        self._contacts, self._vels = contacts, vels
        state = self._state(contacts, vels, motor, est, ff_status)
        state.measurements_lost, state.anchored = lost, self._anchored_now
        state.measurement_fused = est is not None and self._fused_now
        return state

    # -- the closed loop's events: anchoring, falls ----------------------------------------------
    def _observe(self, measurement: Measurement, dt: float, age: float | None) -> BaseEstimate:
        """Fuse ``measurement`` (once) and propagate the estimate to this tick; anchor the plan on the
        robot when the loop closes (for the first time, after a gap, after a resume)."""
        fb, sch = self.feedback, self.scheduler
        anchor = fb.fused is None
        if anchor:  # the estimate starts where the plan is (the robot's absolute position is not observable)
            fb.reset(initial_xy=(self.base.state.x, self.base.state.y))
        new = fb.fused is None or measurement.time > fb.fused.time
        if new:
            self._fused_at = self.time
        self._fused_now = new
        if age is None:  # no clock given: a repeat has aged since it was fused
            age = self.time - self._fused_at
        standing = [self.stance[side] for side, down in zip((LEFT, RIGHT), sch.contacts) if down]
        est = fb.estimate_base(measurement, dt, sch, self.terrain, standing, age)
        self._measured_at = self.time
        self._was_closed = True
        if anchor:
            self._anchor_on_robot()
        self._anchored_now = anchor
        return est

    def _anchor_on_robot(self) -> None:
        """Start the plan where the robot stands, at rest: both feet down where they are measured, the
        pendulum at the measured CoM, still, the IK from the measured configuration (the first setpoints
        are the measured joints). A walk in progress is dropped; a command in force walks from standing."""
        fb, o = self.feedback, self.options
        self.stance = fb.measured_feet()
        self.scheduler = BipedScheduler(o.timing)
        self.swing = self.swing_target = None
        self._landed = [None, None]
        self._start_zmp = self._stop_from = None
        self._v_plan = self._a_plan = None
        self.arm_swing.reset()
        self.tracker.set_upper_body(self.arm_swing.offset)
        self._v_corr[:] = 0.0
        self._liftoff_support = self._liftoff_nominal = None
        fb.place(self.stance)
        self.lipm = LipmPlan(fb.com[:2], self.pendulum_height, o.dcm_gain, o.zmp_margin, self._gravity)
        b = self.base.state
        b.vx = b.vy = b.wz = 0.0
        self.sole_targets, self._vels = self._sole_poses(0.0)
        self.com_target = self._com_target()
        self.base_target = self._base_pose()
        b.x, b.y = float(self.base_target.translation[0]), float(self.base_target.translation[1])
        b.yaw = self._heading(self.sole_targets)
        self.q = fb.measured_configuration()

    def _fallen(self, est: BaseEstimate, dt: float) -> bool:
        """True once the estimate has been beyond a fall limit (``options.fall``) for its ``persist``."""
        f = self.options.fall
        if not f.enabled:
            return False
        why = fall_reason(est, self.terrain, float(self.base_target.translation[2]), f.tilt, f.height_share)
        self._fall_time = self._fall_time + dt if why else 0.0
        if why and (self._fall_time >= f.persist or self._anchored_now):  # closing on a fallen robot: at once
            self.fall_reason = why
            self.swing = self.swing_target = None
            self.scheduler = BipedScheduler(self.options.timing)
            b = self.base.state
            b.vx = b.vy = b.wz = 0.0
            return True
        return False

    def resume(self) -> bool:
        """Leave the fall's safe mode: the next measured tick anchors the plan on the robot as it stands.
        False when the robot had not fallen."""
        if not self.fall_reason:
            return False
        self.fall_reason = ""
        self._fall_time = 0.0
        self.feedback.reset()
        return True

    def _safe_tick(self, est: BaseEstimate | None) -> BipedWalkingState:
        """After a fall: every motor damps (kp 0, its standing kd, q̇ 0, τ 0) around the measured joints
        (the last ones, without a measurement); commands wait for resume()."""
        r = self.robot
        if est is not None:
            self.q = self.feedback.measured_configuration()
        joints = self.q[r.idx_q].copy()
        zero = np.zeros(r.n_joints)
        motor = MotorCommand(joints, zero, zero.copy(), self.feedback.damping_gains(), zero.copy())
        self.last_step = StepInfo()
        self._vels = [np.zeros(3), np.zeros(3)]
        state = self._state(self._contacts, self._vels, motor, est, "")
        state.fall_reason, state.anchored = self.fall_reason, self._anchored_now
        state.measurement_fused = est is not None and self._fused_now
        return state

    def state(self) -> BipedWalkingState:
        """The controller's state now, without a tick (the setpoints of the last one)."""
        return self._state(self._contacts, self._vels, None, None, "")

    def _motor(self, q_prev: np.ndarray, dt: float, contacts: list[bool], est: BaseEstimate | None, lost: bool,
               plan_com: np.ndarray, accel: np.ndarray | None) -> tuple[MotorCommand, str]:
        """Per joint: the setpoint, its velocity, the gains and the feedforward torque. Closed loop: the
        feedforward on the measured robot; measurements lost: gravity on the plan's configuration; never
        measured: positions and velocities only."""
        r = self.robot
        joints = self.q[r.idx_q]
        dq = (joints - q_prev[r.idx_q]) / dt
        if not self.options.feedback.feedforward or (est is None and not lost):
            zero = np.zeros(r.n_joints)
            return MotorCommand(joints.copy(), dq, zero, zero.copy(), zero.copy()), ""
        if est is None:
            tau, kp, kd, status = self.feedback.standing_torques(self.q, contacts)
        else:
            tau, kp, kd, status = self.feedback.torques(contacts, plan_com, float(self.com_target[2]),
                                                        self.base_target, accel)
        return MotorCommand(joints.copy(), dq, kp, kd, tau), status

    def _report(self, p: np.ndarray, poly: np.ndarray, future: list[Footstep]) -> BipedPlan:
        sch = self.scheduler
        ground = self._ground(float(p[0]), float(p[1]))
        phase = sch.phase
        if phase == "single":
            phase = "left" if sch.support == LEFT else "right"
        steps = []
        t = self.options.timing
        if sch.phase == "single":
            first = sch.remaining
        elif sch.phase == "double":
            first = sch.remaining + t.single_support
        elif sch.phase == "start":
            first = sch.remaining + t.single_support
        else:
            first = 0.0
        for k, st in enumerate(future):
            pos = np.array([st.x, st.y, self._ground(st.x, st.y)])
            steps.append((self.robot.feet[self.side_foot[st.side]], pos, st.yaw, first + k * t.step))
        c = self.com_target
        xi = self.lipm.dcm
        return BipedPlan(phase, np.array([p[0], p[1], ground]), margin(p, poly), c.copy(),
                         np.array([xi[0], xi[1], ground]), steps,
                         None if self.feedback.last_dcm is None else
                         np.array([*self.feedback.last_dcm, ground]))

    def _state(self, contacts: list[bool], vels_side: list[np.ndarray], motor: MotorCommand | None,
               est: BaseEstimate | None, ff_status: str) -> BipedWalkingState:
        r = self.robot
        m, d, place = r.model, self.fk_data, pin.updateFramePlacement
        pin.forwardKinematics(m, d, self.q)
        feet = np.array([place(m, d, f).translation for f in self.foot_ids])
        targets = np.array([p.translation for p in self._feet_order(self.sole_targets)])
        vels = np.array(self._feet_order(vels_side))
        quat = pin.Quaternion(self.base_target.rotation).coeffs().copy()
        b, sch = self.base.state, self.scheduler
        phases_side = sch.leg_phases()
        progress_side = [sch.swing_progress(s) for s in (LEFT, RIGHT)]
        order = self.side_foot
        leg_phases = [0.0, 0.0]
        progress = [1.0, 1.0]
        for s in (LEFT, RIGHT):
            leg_phases[order[s]] = phases_side[s]
            progress[order[s]] = progress_side[s]
        stride = 0.0 if sch.gait.is_stand else (sch.time - sch.touchdown_time[LEFT]) / sch.gait.period % 1.0
        return BipedWalkingState(
            time=self.time, q=self.q.copy(), joints=self.q[r.idx_q].copy(),
            base_position=self.base_target.translation.copy(), base_quat_xyzw=quat,
            base_velocity=np.array([b.vx, b.vy, b.wz]), feet_targets=targets, feet_velocities=vels,
            feet_positions=feet, contacts=list(contacts), leg_phases=leg_phases, swing_progress=progress,
            gait=sch.gait.name, stride_phase=stride, step=self.last_step, motor=motor,
            closed_loop=est is not None, estimate=est, feedforward_status=ff_status, biped=self._report_plan,
        )
