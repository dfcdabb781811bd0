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
6. one closed-loop IK step (:mod:`.tracking`, the closed-loop IK law) from the last solution, through the
   core's :class:`~wbik.core.solver.IKSolver`; a step whose QP fails keeps the last configuration
   and says so in ``WalkingState.step``.

It is a pure function of its inputs and its own state — no clock, no I/O — so tests and benchmarks
run it faster than real time and the streaming service runs it on a wall-clock schedule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from ..estimation import BaseEstimate
from ..measurement import Measurement
from ..motor import MotorCommand
from ..robot import Robot
from .base_command import BaseCommand, BaseIntegrator, BaseLimits, BaseState
from .feedback import Feedback, FeedbackOptions
from .footholds import FootholdOptions, foothold
from .gait import GaitScheduler, command_scale, gait_named
from .plan_history import PlanHistory
from .swing import SwingTrajectory
from .terrain import FlatTerrain, RaisedTerrain, Terrain
from .tracking import StepInfo, TrackingIK, TrackingOptions


@dataclass
class FallOptions:
    """When the closed loop declares the robot fallen: the estimated trunk tilted more than ``tilt``
    from the ground's normal under it, or lower than ``height_share`` of its planned height above
    that ground, for ``persist`` seconds. (After the loop closes on a robot lying on its belly, the
    plan starts at its height and rises at the base limits' rate: it stands up, or is declared fallen
    when it cannot follow.)"""

    enabled: bool = True
    tilt: float = 0.7              # rad (40°): far beyond any commanded attitude (±0.35) or gait's rocking
    height_share: float = 0.5      # of the planned height (standing Go1: 0.14 m)
    persist: float = 0.05          # s


#: the swing clearance of a robot that names none (m): what the Go1 needs trotting sideways on soft feet
DEFAULT_APEX_HEIGHT = 0.08


@dataclass
class WalkingOptions:
    gait: str = "trot"                 # the walking gait used when a command moves the base
    stride_duration: float | None = None  # None: the gait's own
    # swing clearance above the higher end / the ground on the way (m); None: the robot's own
    # (Robot.swing_apex, measured for it in physics), else DEFAULT_APEX_HEIGHT
    apex_height: float | None = None
    auto_stand: bool = True            # switch to standing after a stride at zero command
    terrain_tau: float = 0.15          # low-pass time constant of the terrain estimate (s)
    follow_terrain_attitude: bool = True
    # a swing re-aims its landing point every tick (the velocity of now, the base's predicted) until this share
    # of it has passed; 0: the landing point is chosen at lift-off only
    retarget_until: float = 0.8
    # closed loop: each foot's apex is raised by this share of the clearance its last swing missed (measured),
    # up to max_apex_boost, so the swings reach apex_height on legs that lag (0: the planned apex, as is)
    apex_learning: float = 0.5
    max_apex_boost: float = 0.06       # m
    foot_speed: float = 0.4            # max speed of a directly commanded foot target (m/s)
    footholds: FootholdOptions = field(default_factory=FootholdOptions)
    limits: BaseLimits = field(default_factory=BaseLimits)
    tracking: TrackingOptions = field(default_factory=TrackingOptions)
    feedback: FeedbackOptions = field(default_factory=FeedbackOptions)
    fall: FallOptions = field(default_factory=FallOptions)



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
    estimate: BaseEstimate | None = None  # the base as estimated at this tick (closed loop only; what the loop used)
    # the estimate at the newest measurement's instant (the same, before its propagation over the measurement's age)
    measured_estimate: BaseEstimate | None = None
    # "ok", "unbalanced", "no_stance", "qp_failed" (see core.dynamics); "" in open loop
    feedforward_status: str = ""
    fall_reason: str = ""              # the robot fell (safe mode until resume()): why; "" otherwise
    measurements_lost: bool = False    # the loop was closed and its measurements stopped: standing, no walking
    measurement_fused: bool = False    # closed loop: this tick fused a new measurement (else it propagated the last)
    anchored: bool = False             # this tick anchored the plan on the robot (the loop closed, or closed again)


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
        self._hips = [tuple(p) for p in self.nominal_offsets.tolist()]  # the feet's standing offsets, heading frame
        self.command_scale = 1.0  # the last command's scaling into the gait's envelope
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
        self.fall_reason = ""          # set when a fall is detected; cleared by resume()
        self._fall_time = 0.0          # how long the estimate has been beyond a fall limit (s)
        self._was_closed = False       # a measurement closed the loop once
        self._measured_at = -math.inf  # controller time of the last tick with a measurement
        self._fused_at = -math.inf     # controller time the newest fused measurement was first handed
        self._fused_now = False        # this tick fused a new measurement
        self._anchored_now = False     # this tick anchored the plan on the robot
        self._plan_history = PlanHistory()  # the gait schedule of the last ticks: the plan at a measurement's instant
        self._apex_boost = np.zeros(self.n_feet)           # per foot, added to the apex (apex_learning)
        self._swing_peak = np.full(self.n_feet, -math.inf)  # each swing's highest point so far, measured (base frame)
        self._swing_plan_peak = np.full(self.n_feet, -math.inf)  # and planned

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
             measurement: Measurement | None = None, measurement_age: float | None = None) -> WalkingState:
        """Advance the plan by ``dt`` and return the setpoints.

        With a ``measurement`` the loop is closed on the robot (see :mod:`.feedback`): it is fused once
        (handed again on later ticks, it is not fused again) and the estimate is propagated by
        ``measurement_age``, the time from its instant to this tick (None: the controller's own time
        since it was first handed). The first one, or the first after ``estimate_hold`` without any,
        anchors the plan on the robot (:meth:`_anchor_on_robot`). Without one the plan is the robot
        (open loop); once the loop was closed, ticks without one stand the robot (no walking until
        measurements return). A fall seen in the estimate (:class:`FallOptions`) stops everything:
        the motors only damp until :meth:`resume`."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        cmd = command or BaseCommand()
        o = self.options
        self.time += dt
        fb = self.feedback
        est = None
        if measurement is not None:
            est = self._observe(measurement, dt, measurement_age)
            if self.fall_reason or self._fallen(est, dt):
                return self._safe_tick(est)
            fb.reanchor(self.base.state, dt)
        elif self.fall_reason:
            return self._safe_tick(None)  # fallen and unmeasured: still only damping
        elif fb.fused is not None and self.time - self._measured_at > fb.options.estimate_hold:
            fb.reset()  # measurements gone for longer than the hold: the next one anchors the plan again
        lost = est is None and self._was_closed
        if (cmd.gait == "stand" or not self.can_walk or lost) and not cmd.is_zero:
            cmd = BaseCommand(0.0, 0.0, 0.0, cmd.height, cmd.roll, cmd.pitch, "stand")
        self._update_gait_request(cmd, dt)
        cmd = self._inside_envelope(cmd)

        # 1-2. base target, terrain-following
        b = self.base.step(dt, cmd)
        plane = self._fit_plane(b.x, b.y, b.yaw)
        a = 1.0 - math.exp(-dt / o.terrain_tau) if o.terrain_tau > 0 else 1.0
        self._plane = self._plane + a * (plane - self._plane)
        base_prev, base_next = self.base_target, self._base_pose()

        # 3-4. gait events, footholds, swings
        ev = self.scheduler.step(dt)
        g = self.scheduler.gait
        self._plan_history.record(self.time, g, self.scheduler.leg_phases(), self.scheduler.contacts)
        if est is not None and any(sw is not None for sw in self.swings):
            # each swing's highest point under the base, planned and measured: the leg's own lag, whatever
            # the body's rocking (a world height would count the body's roll as the leg's)
            up_est, up_plan = est.rotation[:, 2], self.base_target.rotation[:, 2]
            for i, sw in enumerate(self.swings):
                if sw is not None:
                    measured = float(up_est.dot(est.feet_kinematic[i] - est.position))
                    planned = float(up_plan.dot(self.feet_targets[i] - self.base_target.translation))
                    self._swing_peak[i] = max(self._swing_peak[i], measured)
                    self._swing_plan_peak[i] = max(self._swing_plan_peak[i], planned)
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
                self._learn_clearance(i, sw)
            self.swings[i] = None
        swinging = [i for i, sw in enumerate(self.swings) if sw is not None and i not in ev.lift_off]
        if ev.lift_off or (swinging and o.retarget_until > 0):
            v = b.velocity_world() if est is None else est.linear_velocity
            c, s = math.cos(b.yaw), math.sin(b.yaw)
            landing = _Landing(self, (float(v[0]), float(v[1])),  # cmd is inside the limits already
                               (c * cmd.vx - s * cmd.vy, s * cmd.vx + c * cmd.vy), b.wz, g.stance_duration,
                               b.height)
            for i in ev.lift_off:
                leg = self.scheduler.legs[i]
                end = landing.at(i, leg.swing_duration)
                start = self.stance_points[i].copy() if est is None else est.feet_kinematic[i].copy()
                self.swings[i] = SwingTrajectory(start, end, leg.swing_duration, self.apex_height + self._apex_boost[i],
                                                 self.ground.max_height_along(start, end))
                self._swing_peak[i] = self._swing_plan_peak[i] = -math.inf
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
            if fb.options.warm_start == "measured":
                q_from = fb.measured_configuration()
        q_prev = self.q
        q_next, self.last_step = self.ik.step(q_from, dt, feet_prev, feet_next, ik_prev, ik_next, contacts)
        if self.last_step.failed:
            q_next = q_prev  # hold the last setpoints: never a step that was not solved
        self.q = q_next
        self.feet_targets, self.feet_velocities, self.base_target = feet_next, vel, base_next
        motor, ff_status = self._motor(q_prev, dt, contacts, est is not None, lost, base_next)
        state = self._state(contacts, motor, est, ff_status)
        state.measurements_lost, state.measurement_fused = lost, est is not None and self._fused_now
        state.anchored = est is not None and self._anchored_now
        return state

    # -- the measured robot: closing the loop, losing it, falling ------------------------------
    def _observe(self, measurement: Measurement, dt: float, age: float | None) -> BaseEstimate:
        """The base estimate at this tick; the plan anchored on the robot when the loop (re)closes."""
        fb, sch = self.feedback, self.scheduler
        anchor = fb.fused is None
        new = anchor or measurement.time > fb.fused.time  # type: ignore[union-attr]
        if new:
            self._fused_at = self.time
        self._fused_now = new
        if age is None:  # no clock given: a repeat has aged since it was fused
            age = self.time - self._fused_at
        if anchor:  # the estimate starts where the plan is (the robot's absolute position is not observable)
            fb.reset(initial_xy=(self.base.state.x, self.base.state.y))
        # the measurement is judged against the plan of its own instant, not the tick's (plan_history.py)
        then = self._plan_history.at(self.time - age)
        est = fb.estimate_base(measurement, dt, sch.gait, sch.leg_phases(), sch.contacts, self.terrain, age,
                               plan_at_measurement=then)
        self._measured_at = self.time
        self._was_closed = True
        if anchor:
            self._anchor_on_robot(est)
        self._anchored_now = anchor
        return est

    def _anchor_on_robot(self, est: BaseEstimate) -> None:
        """Start the plan where the robot is, at rest: the loop closes for the first time, after a gap,
        after a resume or on a restarted service, on a robot that may stand anywhere. The planned base
        takes the estimated pose (heading included), still; every foot is down where it is measured,
        on the ground; the IK starts from the measured configuration, so the first setpoints are the
        measured joints; height and attitude then move to the commanded ones at the base limits' rates
        and a command in force walks from standing. Nothing is pulled toward where the plan was."""
        b, fb = self.base.state, self.feedback
        roll, pitch, yaw = pin.rpy.matrixToRpy(est.rotation).tolist()
        b.x, b.y, b.yaw = float(est.position[0]), float(est.position[1]), yaw
        b.vx = b.vy = b.wz = 0.0
        self._plane = self._fit_plane(b.x, b.y, b.yaw)
        h0, su, sw = self._plane.tolist()
        follow = self.options.follow_terrain_attitude
        b.height = float(est.position[2]) - h0
        b.roll = roll - (math.atan(sw) if follow else 0.0)
        b.pitch = pitch - (-math.atan(su) if follow else 0.0)
        self.scheduler.put_down()
        feet = est.feet_kinematic.copy()
        for p in feet:
            p[2] = self.ground.height(float(p[0]), float(p[1]))
        self.stance_points, self.feet_targets = feet, feet.copy()
        self.feet_velocities = np.zeros((self.n_feet, 3))
        self.swings = [None] * self.n_feet
        self.manual, self._returning = {}, set()
        self._still_time = 0.0
        self.base_target = self._base_pose()
        self.q = fb.measured_configuration()

    def _fallen(self, est: BaseEstimate, dt: float) -> bool:
        """True once the estimate has been beyond a fall limit (:class:`FallOptions`) for ``persist`` s."""
        f = self.options.fall
        if not f.enabled:
            return False
        x, y = float(est.position[0]), float(est.position[1])
        gx, gy = self.terrain.gradient(x, y)
        up = est.rotation[:, 2].tolist()  # the trunk's z axis against the ground's normal (−gx, −gy, 1)/n
        tilt = math.acos(max(-1.0, min(1.0, (up[2] - gx * up[0] - gy * up[1]) / math.sqrt(1.0 + gx * gx + gy * gy))))
        ground = self.terrain.height(x, y)
        height = float(est.position[2]) - ground
        low = f.height_share * (float(self.base_target.translation[2]) - ground)  # of the planned height
        why = (f"the trunk is tilted {tilt:.2f} rad from the ground's normal (limit {f.tilt:g})" if tilt > f.tilt else
               f"the trunk is {height:.3f} m above the ground (limit {low:.3f})" if height < low else "")
        self._fall_time = self._fall_time + dt if why else 0.0
        if why and (self._fall_time >= f.persist or self._anchored_now):  # closing on a fallen robot: at once
            self.fall_reason = why
            self.swings = [None] * self.n_feet
            self.base.state.vx = self.base.state.vy = self.base.state.wz = 0.0
            return True
        return False

    def resume(self) -> bool:
        """Leave the fall's safe mode: the next measured tick anchors the plan on the robot as it stands
        (standing; a command in force then walks). False when the robot had not fallen."""
        if not self.fall_reason:
            return False
        self.fall_reason = ""
        self._fall_time = 0.0
        self.feedback.reset()
        return True

    def _safe_tick(self, est: BaseEstimate | None) -> WalkingState:
        """After a fall: no stiff position targets. Every motor damps (kp 0, its stance kd, q̇ 0, τ 0)
        around the measured joints (the last ones, without a measurement); the plan stands still where
        it was; commands wait for resume()."""
        r, fb = self.robot, self.feedback
        if est is not None:
            self.q = fb.measured_configuration()
        joints = self.q[r.idx_q].copy()
        zero = np.zeros(r.n_joints)
        _kp, kd = fb.feedforward.gains([True] * self.n_feet)
        motor = MotorCommand(joints, zero, zero.copy(), kd, zero.copy())
        self.last_step = StepInfo()
        state = self._state(self.scheduler.contacts, motor, est, "")
        state.fall_reason, state.anchored = self.fall_reason, self._anchored_now
        state.measurement_fused = est is not None and self._fused_now
        return state

    def _inside_envelope(self, cmd: BaseCommand) -> BaseCommand:
        """The command scaled into the walking gait's envelope (:func:`.gait.command_scale`), after the
        base limits; ``command_scale`` in the state says by how much."""
        c = self.base.clamp(cmd)
        g = self.scheduler.target_gait
        g = g if not g.is_stand else gait_named(self._walking_gait, self.options.stride_duration)
        k = command_scale(g, c.vx, c.vy, c.wz, self._hips)
        self.command_scale = k
        return c if k >= 1.0 else replace(c, vx=c.vx * k, vy=c.vy * k, wz=c.wz * k)

    def _learn_clearance(self, i: int, sw: SwingTrajectory) -> None:
        """After a measured swing of foot ``i``: raise (or lower) its next swings' apex by ``apex_learning``
        of the clearance it missed, so that what it reaches is the planned ``apex_height`` (legs whose
        joints are damped or rub lag their swing, and the lag is the robot's, not the plan's)."""
        o = self.options
        peak, self._swing_peak[i] = self._swing_peak[i], -math.inf
        planned, self._swing_plan_peak[i] = self._swing_plan_peak[i], -math.inf
        if o.apex_learning <= 0 or not (math.isfinite(peak) and math.isfinite(planned)):
            return
        missed = (planned - self._apex_boost[i]) - peak  # the apex asked for minus the one reached (base frame)
        self._apex_boost[i] = min(max(self._apex_boost[i] + o.apex_learning * missed, 0.0), o.max_apex_boost)

    @property
    def apex_height(self) -> float:
        """The swing clearance in force (m): ``options.apex_height``, or the robot's own when that is None,
        or :data:`DEFAULT_APEX_HEIGHT`. Read at each lift-off, so a change of the option applies to the next swing."""
        h = self.options.apex_height
        if h is None:
            h = self.robot.swing_apex if self.robot.swing_apex is not None else DEFAULT_APEX_HEIGHT
        return h

    def state(self) -> WalkingState:
        """The controller's state now, without a tick (the setpoints of the last one)."""
        return self._state(self.scheduler.contacts)

    @staticmethod
    def _corrected(pose: pin.SE3, dh: float, drp: np.ndarray) -> pin.SE3:
        """The base target raised by ``dh`` and tilted by (roll, pitch) ``drp`` about its own axes."""
        R = pose.rotation.dot(_rot_rpy(float(drp[0]), float(drp[1]), 0.0))
        return pin.SE3(R, pose.translation + np.array([0.0, 0.0, dh]))

    def _motor(self, q_prev: np.ndarray, dt: float, contacts: list[bool], closed: bool, lost: bool,
               plan_pose: pin.SE3) -> tuple[MotorCommand, str]:
        """Per joint: the setpoint, its velocity over the tick, the gains and the feedforward torque.
        Closed loop: the feedforward on the measured robot, with the base PD toward the plan. Measurements
        lost: on the plan's configuration, no base PD (the robot, standing, keeps its load; no jump of
        torque). Never measured: positions and velocities only, as a position stream always was (gravity
        and stance forces on the plan alone, with gains, turned a walking simulated Go1 by 22° in 8 s)."""
        r, fb = self.robot, self.feedback
        joints = self.q[r.idx_q]
        dq = (joints - q_prev[r.idx_q]) / dt
        if not fb.options.feedforward or not (closed or lost):
            zero = np.zeros(r.n_joints)
            return MotorCommand(joints.copy(), dq, zero, zero.copy(), zero.copy()), ""
        if lost:
            tau, kp, kd, info = fb.torques(self.q, contacts, self.terrain, None, None)
            return MotorCommand(joints.copy(), dq, kp, kd, tau), info.status
        q_dyn = fb.measured_configuration()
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
            measured_estimate=self.feedback.fused if est is not None else None,
        )
