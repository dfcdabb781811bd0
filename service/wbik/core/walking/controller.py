"""The walking controller: base command in, whole-body configuration out, once per control tick.

One :meth:`WalkingController.tick` does, in order:

1. base command → base pose target (:mod:`.base_command`: acceleration-limited, integrated);
2. terrain following: a plane z = a + b·x + c·y fitted (least squares) to the ground under the four
   nominal footholds around the base, low-passed with time constant τ; the base stands ``height``
   above the plane and tilts with it (pitch = −atan(slope along the heading), roll = atan(slope
   across it)), plus the commanded roll and pitch;
3. gait scheduling (:mod:`.gait`): lift-offs and touch-downs of this tick;
4. footholds (:mod:`.footholds`, Raibert) for each foot that lifts off, aimed at its hip's ground
   point predicted at touch-down, and a swing trajectory (:mod:`.swing`) to it;
5. foot targets: stance feet stay where they landed, swing feet follow their trajectory, directly
   commanded feet move toward their target at a bounded speed;
6. one closed-loop IK step (:mod:`.tracking`, seed 001 eq. 25) from the last solution, through the
   core's :class:`~wbik.core.solver.IKSolver`; a step whose QP fails keeps the last configuration
   and says so in ``WalkingState.step``.

It is a pure function of its inputs and its own state — no clock, no I/O — so tests and benchmarks
run it faster than real time and the streaming service runs it on a wall-clock schedule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..estimation import BaseEstimate
from ..measurement import Measurement
from ..motor import MotorCommand
from ..robot import Robot
from .base_command import BaseCommand, BaseIntegrator, BaseLimits, BaseState
from .feedback import Feedback, FeedbackOptions
from .footholds import FootholdOptions, foothold
from .gait import GaitScheduler, gait_named
from .swing import SwingTrajectory
from .terrain import FlatTerrain, RaisedTerrain, Terrain
from .tracking import StepInfo, TrackingIK, TrackingOptions


@dataclass
class WalkingOptions:
    gait: str = "trot"                 # the walking gait used when a command moves the base
    stride_duration: float | None = None  # None: the gait's own
    apex_height: float = 0.08          # swing clearance above the higher end / the ground on the way (m)
    auto_stand: bool = True            # switch to standing after a stride at zero command
    terrain_tau: float = 0.15          # low-pass time constant of the terrain estimate (s)
    follow_terrain_attitude: bool = True
    # a swing re-aims its landing point every tick (the velocity of now, the base's predicted) until this share
    # of it has passed; 0: the landing point is chosen at lift-off only
    retarget_until: float = 0.8
    foot_speed: float = 0.4            # max speed of a directly commanded foot target (m/s)
    footholds: FootholdOptions = field(default_factory=FootholdOptions)
    limits: BaseLimits = field(default_factory=BaseLimits)
    tracking: TrackingOptions = field(default_factory=TrackingOptions)
    feedback: FeedbackOptions = field(default_factory=FeedbackOptions)


@dataclass
class WalkingState:
    """Everything one tick decided; arrays are copies the caller may keep."""

    time: float
    q: np.ndarray                      # configuration after the tick (nq)
    joints: np.ndarray                 # actuated joint setpoints (n_joints)
    base_position: np.ndarray          # base pose target
    base_quat_xyzw: np.ndarray
    base_velocity: np.ndarray          # heading-frame (vx, vy, ωz) of the integrator
    feet_targets: np.ndarray           # n_feet × 3
    feet_velocities: np.ndarray        # n_feet × 3 (targets' feedforward velocity)
    feet_positions: np.ndarray         # n_feet × 3, forward kinematics of q
    contacts: list[bool]
    leg_phases: list[float]            # local phase in the running gait
    swing_progress: list[float]
    gait: str
    stride_phase: float
    step: StepInfo
    motor: MotorCommand | None = None  # per joint: q, dq, kp, kd, τ (kp, kd, τ zero in open loop: positions only)
    closed_loop: bool = False          # a measurement was used this tick
    estimate: BaseEstimate | None = None  # the base as estimated (closed loop only)
    # "ok", "unbalanced", "no_stance", "qp_failed" (see core.dynamics); "" in open loop
    feedforward_status: str = ""


def _rot_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    R: np.ndarray = pin.rpy.rpyToMatrix(roll, pitch, yaw)
    return R


class _Landing:
    """Where a swinging foot lands (:func:`.footholds.foothold`) given this tick's base velocity
    ``v`` (world, measured in closed loop), command ``v_cmd`` (world) and yaw rate: its hip's ground
    point after ``horizon`` seconds of the base's current twist, plus the Raibert offset."""

    def __init__(self, ctl: WalkingController, v: tuple[float, float], v_cmd: tuple[float, float], wz: float,
                 stance_duration: float, height: float):
        self.ctl, self.v, self.v_cmd, self.wz = ctl, v, v_cmd, wz
        self.stance_duration, self.height = stance_duration, height

    def at(self, foot: int, horizon: float) -> np.ndarray:
        ctl = self.ctl
        x, y, yaw = ctl.base.predict(horizon)
        u, w = ctl.nominal_offsets[foot].tolist()
        c, s = math.cos(yaw), math.sin(yaw)
        return foothold((x + c * u - s * w, y + s * u + c * w), self.v, self.v_cmd, self.wz, self.stance_duration,
                        self.height, ctl.ground, ctl.options.footholds)


class WalkingController:
    def __init__(self, robot: Robot, terrain: Terrain | None = None,
                 options: WalkingOptions | None = None, start: Sequence[float] = (0.0, 0.0, 0.0)):
        """``start`` = (x, y, yaw) of the base on the terrain."""
        self.robot = robot
        self.terrain = terrain or FlatTerrain()
        # foot frames are the centres of the foot spheres: they stand foot_radius above the ground
        self.ground = RaisedTerrain(self.terrain, robot.foot_radius) if robot.foot_radius > 0 else self.terrain
        self.options = options or WalkingOptions()
        o = self.options
        gait_named(o.gait)  # validates the name
        self.n_feet = len(robot.feet)
        # The gaits are four-legged patterns: a robot with another number of feet (a biped) stands
        # and balances (its CoM held over the middle of its support) and refuses to walk.
        self.can_walk = self.n_feet == 4
        self.ik = TrackingIK(robot, o.tracking)
        self.fk_data = robot.model.createData()
        self.foot_ids = list(self.ik.foot_ids)

        # Nominal geometry from the standing pose: foot offsets from the base in its heading frame.
        q0 = robot.q_stand
        pin.framesForwardKinematics(robot.model, self.fk_data, q0)
        feet0 = np.array([self.fk_data.oMf[f].translation for f in self.foot_ids])
        self.nominal_offsets = feet0[:, :2] - q0[:2]
        self.stand_height = float(q0[2] - feet0[:, 2].mean())
        self._plane_pinv = np.linalg.pinv(np.column_stack([np.ones(self.n_feet), self.nominal_offsets]))
        self._flat_plane: np.ndarray | None = None  # the plane of flat ground, once fitted

        self.base = BaseIntegrator(o.limits, BaseState(x=start[0], y=start[1], yaw=start[2], height=self.stand_height),
                                   self.stand_height)
        self.scheduler = GaitScheduler(self.n_feet, "stand")
        self.time = 0.0
        self._walking_gait = o.gait
        self._still_time = 0.0
        self._plane = self._fit_plane(start[0], start[1], start[2])
        self.base_target = self._base_pose()
        self.feet_targets = self._nominal_footholds(start[0], start[1], start[2])
        self.feet_velocities = np.zeros((self.n_feet, 3))
        self.stance_points = self.feet_targets.copy()
        self.swings: list[SwingTrajectory | None] = [None] * self.n_feet
        self.manual: dict[int, np.ndarray] = {}      # foot index → commanded target
        self._returning: set[int] = set()           # manual feet on their way back to the ground
        self.q = self._settle(q0)
        self.last_step = StepInfo()
        self.feedback = Feedback(robot, o.feedback)

    # -- geometry helpers ---------------------------------------------------------------------
    def _nominal_footholds(self, x: float, y: float, yaw: float) -> np.ndarray:
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        xy = np.array([x, y]) + self.nominal_offsets.dot(R.T)
        return np.array([[px, py, self.ground.height(px, py)] for px, py in xy])

    def _fit_plane(self, x: float, y: float, yaw: float) -> np.ndarray:
        """(height at the base, slope along the heading, slope across it) of the ground plane.

        In the heading frame the sample points sit at the fixed nominal offsets (uᵢ, wᵢ), so the
        least-squares fit of z = a + b·u + c·w is the constant pseudo-inverse of [1 uᵢ wᵢ] applied
        to the heights zᵢ.
        """
        if self._flat_plane is not None:  # flat ground: the same heights everywhere, the same plane
            return self._flat_plane
        c, s = math.cos(yaw), math.sin(yaw)
        off = self.nominal_offsets
        heights = [self.ground.height(x + c * u - s * w, y + s * u + c * w) for u, w in off]
        plane: np.ndarray = self._plane_pinv.dot(np.array(heights))
        if isinstance(self.terrain, FlatTerrain):
            self._flat_plane = plane
        return plane

    def _base_pose(self) -> pin.SE3:
        b = self.base.state
        h0, su, sw = self._plane
        roll_t, pitch_t = 0.0, 0.0
        if self.options.follow_terrain_attitude:
            pitch_t, roll_t = -math.atan(su), math.atan(sw)
        R = _rot_rpy(0.0, 0.0, b.yaw).dot(_rot_rpy(roll_t + b.roll, pitch_t + b.pitch, 0.0))
        return pin.SE3(R, np.array([b.x, b.y, h0 + b.height]))

    def _settle(self, q: np.ndarray) -> np.ndarray:
        """Converge the standing configuration onto the initial targets (a solve, no velocity limit)."""
        return self.ik.settle(q, self.feet_targets, self.base_target)

    # -- the tick -----------------------------------------------------------------------------
    def set_gait(self, name: str) -> None:
        """The walking gait (``stand`` stops); takes effect once every foot is down."""
        g = gait_named(name, self.options.stride_duration if name != "stand" else None)
        if name != "stand":
            if not self.can_walk:
                raise ValueError(f"robot {self.robot.name!r} has {self.n_feet} feet and does not walk (gait "
                                 f"{name!r} is for four legs)")
            self._walking_gait = name
        self.scheduler.request(g)

    def set_feet(self, targets: dict[str, np.ndarray] | None) -> None:
        """Direct foot targets (world frame) by foot name; feet not listed go back to the ground."""
        targets = targets or {}
        names = list(self.robot.feet)
        new = {}
        for name, target in targets.items():
            if name not in names:
                raise KeyError(f"robot {self.robot.name!r} has no foot {name!r}; feet are {names}")
            p = np.asarray(target, dtype=float).reshape(3)
            if not np.all(np.isfinite(p)):
                raise ValueError(f"foot target for {name} is not finite")
            new[names.index(name)] = p
        for i in self.manual:
            if i not in new:
                self._returning.add(i)
        for i in new:
            self._returning.discard(i)
        self.manual = new
        if new:
            self.scheduler.request("stand")

    def check_command(self, cmd: BaseCommand) -> None:
        """Raise ValueError for a command this robot cannot follow (a biped asked to walk)."""
        if not self.can_walk and (not cmd.is_zero or (cmd.gait not in (None, "", "stand"))):
            raise ValueError(f"robot {self.robot.name!r} has {self.n_feet} feet and does not walk: it "
                             "stands and balances; send zero velocities (height, roll and pitch are followed)")

    def _update_gait_request(self, cmd: BaseCommand, dt: float) -> None:
        sch = self.scheduler
        if self.manual or self._returning or not self.can_walk:
            return
        if cmd.gait and cmd.gait != "stand" and cmd.gait != self._walking_gait:
            self._walking_gait = cmd.gait
            if not sch.target_gait.is_stand:
                self.set_gait(cmd.gait)
        still = abs(self.base.state.vx) + abs(self.base.state.vy) + abs(self.base.state.wz) <= 1e-6
        if cmd.gait == "stand":
            # Stop first (the command's velocity is zeroed in tick), then stand once the base is still.
            if still and not sch.target_gait.is_stand:
                self.set_gait("stand")
            return
        moving = not cmd.is_zero or not still
        if moving:
            self._still_time = 0.0
            if sch.target_gait.is_stand:
                self.set_gait(self._walking_gait)
        elif self.options.auto_stand and not sch.target_gait.is_stand:
            self._still_time += dt
            if self._still_time >= sch.gait.period:
                self.set_gait("stand")

    def tick(self, dt: float, command: BaseCommand | None = None,
             measurement: Measurement | None = None) -> WalkingState:
        """Advance the plan by ``dt`` and return the setpoints. With a ``measurement`` the loop is
        closed on the robot (see :mod:`.feedback`); without one the plan is the robot (open loop)."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        cmd = command or BaseCommand()
        if (cmd.gait == "stand" or not self.can_walk) and not cmd.is_zero:
            cmd = BaseCommand(0.0, 0.0, 0.0, cmd.height, cmd.roll, cmd.pitch, "stand")
        o = self.options
        self.time += dt
        fb = self.feedback
        est = None
        if measurement is not None:
            sch = self.scheduler
            est = fb.estimate_base(measurement, dt, sch.gait, sch.leg_phases(), sch.contacts, self.terrain)
            fb.reanchor(self.base.state, dt)
        self._update_gait_request(cmd, dt)

        # 1-2. base target, terrain-following
        b = self.base.step(dt, cmd)
        plane = self._fit_plane(b.x, b.y, b.yaw)
        a = 1.0 - math.exp(-dt / o.terrain_tau) if o.terrain_tau > 0 else 1.0
        self._plane = self._plane + a * (plane - self._plane)
        base_prev, base_next = self.base_target, self._base_pose()

        # 3-4. gait events, footholds, swings
        ev = self.scheduler.step(dt)
        g = self.scheduler.gait
        for i in ev.touch_down:
            sw = self.swings[i]
            if sw is not None:
                # closed loop: the foot stands where it landed, not where it was meant to
                if est is None or not fb.options.measured_footholds:
                    self.stance_points[i] = sw.end
                else:  # where it landed, on the ground (a foot still above it at the planned touch-down is put down)
                    p = est.feet_kinematic[i].copy()
                    p[2] = self.ground.height(float(p[0]), float(p[1]))
                    self.stance_points[i] = p
            self.swings[i] = None
        swinging = [i for i, sw in enumerate(self.swings) if sw is not None and i not in ev.lift_off]
        if ev.lift_off or (swinging and o.retarget_until > 0):
            v = b.velocity_world() if est is None else est.linear_velocity
            c, s = math.cos(b.yaw), math.sin(b.yaw)
            cmd_c = self.base.clamp(cmd)
            landing = _Landing(self, (float(v[0]), float(v[1])),
                               (c * cmd_c.vx - s * cmd_c.vy, s * cmd_c.vx + c * cmd_c.vy), b.wz, g.stance_duration,
                               b.height)
            for i in ev.lift_off:
                leg = self.scheduler.legs[i]
                end = landing.at(i, leg.swing_duration)
                start = self.stance_points[i].copy() if est is None else est.feet_kinematic[i].copy()
                self.swings[i] = SwingTrajectory(start, end, leg.swing_duration, o.apex_height,
                                                 self.ground.max_height_along(start, end))
            # a swing in flight aims again with the velocity of now, until late in the swing (then it lands)
            for i in swinging if o.retarget_until > 0 else ():
                leg, sw = self.scheduler.legs[i], self.swings[i]
                left = leg.swing_duration - (self.scheduler.time - leg.swing_start)
                if sw is not None and left > (1.0 - o.retarget_until) * leg.swing_duration:
                    end = landing.at(i, left)
                    sw.retarget(end, self.ground.max_height_along(sw.start, end))

        # 5. foot targets at t + dt
        feet_prev = self.feet_targets
        feet_next = feet_prev.copy()
        vel = np.zeros((self.n_feet, 3))  # np.zeros_like costs 8× more
        contacts = self.scheduler.contacts
        step_len = o.foot_speed * dt
        for i in range(self.n_feet):
            if i in self.manual or i in self._returning:
                goal = self.manual.get(i, self.stance_points[i])
                d = goal - feet_prev[i]
                n = float(np.linalg.norm(d))
                feet_next[i] = goal if n <= step_len else feet_prev[i] + d * (step_len / n)
                vel[i] = (feet_next[i] - feet_prev[i]) / dt
                if i in self._returning and n <= step_len:
                    self._returning.discard(i)
                contacts[i] = False if (i in self.manual or i in self._returning) else contacts[i]
            elif (sw := self.swings[i]) is not None:
                feet_next[i], vel[i] = sw.evaluate(self.scheduler.time - self.scheduler.legs[i].swing_start)
            else:
                feet_next[i] = self.stance_points[i]

        # 6. the IK step: from the measured robot (or the last solution), toward the targets
        ik_prev, ik_next = base_prev, base_next
        q_from = self.q
        if est is not None:
            dh, drp = fb.correct_posture(b.height, (b.roll, b.pitch), contacts, dt)
            if dh or drp.any():
                ik_prev, ik_next = self._corrected(base_prev, dh, drp), self._corrected(base_next, dh, drp)
            if fb.options.warm_start == "measured" and measurement is not None:
                q_from = fb.measured_configuration(measurement)
        q_prev = self.q
        q_next, self.last_step = self.ik.step(q_from, dt, feet_prev, feet_next, ik_prev, ik_next, contacts)
        if self.last_step.failed:
            q_next = q_prev  # hold the last setpoints: never a step that was not solved
        self.q = q_next
        self.feet_targets, self.feet_velocities, self.base_target = feet_next, vel, base_next
        motor, ff_status = self._motor(q_prev, dt, contacts, measurement, base_next)
        return self._state(contacts, motor, est, ff_status)

    @staticmethod
    def _corrected(pose: pin.SE3, dh: float, drp: np.ndarray) -> pin.SE3:
        """The base target raised by ``dh`` and tilted by (roll, pitch) ``drp`` about its own axes."""
        R = pose.rotation.dot(_rot_rpy(float(drp[0]), float(drp[1]), 0.0))
        return pin.SE3(R, pose.translation + np.array([0.0, 0.0, dh]))

    def _motor(self, q_prev: np.ndarray, dt: float, contacts: list[bool], measurement: Measurement | None,
               plan_pose: pin.SE3) -> tuple[MotorCommand, str]:
        """Per joint: the setpoint, its velocity over the tick, the gains and the feedforward torque."""
        r, fb = self.robot, self.feedback
        joints = self.q[r.idx_q]
        dq = (joints - q_prev[r.idx_q]) / dt
        if not fb.options.feedforward or measurement is None or fb.estimate is None:
            # open loop: positions and velocities only, as a position stream always was (gravity
            # and stance forces on the plan alone, with gains, turned a simulated Go1 by 22° in 8 s)
            zero = np.zeros(r.n_joints)
            return MotorCommand(joints.copy(), dq, zero, zero.copy(), zero.copy()), ""
        q_dyn = fb.measured_configuration(measurement)
        c, s = math.cos(self.base.state.yaw), math.sin(self.base.state.yaw)
        bs = self.base.state
        v_plan = np.array([c * bs.vx - s * bs.vy, s * bs.vx + c * bs.vy, 0.0])
        tau, kp, kd, info = fb.torques(q_dyn, contacts, self.terrain, plan_pose, v_plan)
        return MotorCommand(joints.copy(), dq, kp, kd, tau), info.status

    def _state(self, contacts: list[bool], motor: MotorCommand | None = None,
               est: BaseEstimate | None = None, ff_status: str = "") -> WalkingState:
        r = self.robot
        m, d, place = r.model, self.fk_data, pin.updateFramePlacement
        pin.forwardKinematics(m, d, self.q)  # and the feet's frames alone: every frame, or data.oMf, costs 1.5× more
        feet = np.array([place(m, d, f).translation for f in self.foot_ids])
        quat = pin.Quaternion(self.base_target.rotation).coeffs().copy()  # x y z w
        b = self.base.state
        sch = self.scheduler
        return WalkingState(
            time=self.time, q=self.q.copy(), joints=self.q[r.idx_q].copy(),
            base_position=self.base_target.translation.copy(), base_quat_xyzw=quat,
            base_velocity=np.array([b.vx, b.vy, b.wz]),
            feet_targets=self.feet_targets.copy(), feet_velocities=self.feet_velocities.copy(), feet_positions=feet,
            contacts=list(contacts), leg_phases=sch.leg_phases(),
            swing_progress=[sch.swing_progress(i) for i in range(self.n_feet)],
            gait=sch.gait.name, stride_phase=sch.theta % 1.0, step=self.last_step,
            motor=motor, closed_loop=est is not None, estimate=est, feedforward_status=ff_status,
        )
