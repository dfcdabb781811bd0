"""The walking controller and the simulator in lockstep, in one process: deterministic runs.

    sim = Simulation.for_robot("go1")
    run = Lockstep(WalkingController(load_robot("go1")), sim)
    log = run.run(8.0, lambda t: BaseCommand(vx=0.3))       # closed loop: the sim's measurements fed back
    print(log.velocity_heading(last=5.0), log.fell)

Each control tick (``rate`` Hz): the controller ticks on the last measurement (or none, open loop),
its motor command (q, q̇, kp, kd, τ) goes to the simulated motors (``motors="pd"``; ``"position"``
sends the positions alone with the simulator's default servo gains, as a robot driven by a plain
position stream), the physics advances one period, the sensors are read. The same inputs give the
same log, bit for bit. The log keeps the truth, the estimate and the plan at every tick.

With a ``link`` (:class:`~wbik.sim.link.LinkOptions`) the measurements reach the controller as a
network delivers them — late, jittered, repeated, dropped, at a rate of their own — through the same
:class:`~wbik.core.estimation.intake.MeasurementIntake` and freshness rule as ``wbik serve``'s
stream (``measurement_timeout``), in simulated time: still deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from wbik.core.estimation.intake import MeasurementIntake
from wbik.core.measurement import Measurement
from wbik.core.motor import MotorCommand
from wbik.core.walking import BaseCommand, WalkingController

from .analysis import FALL_HEIGHT, FALL_TILT, Trace
from .link import LinkOptions, MeasurementLink
from .simulation import Simulation


@dataclass
class LockstepLog:
    """Per tick: time, commanded (vx, vy, wz) (heading frame), and the truth's / plan's / estimate's base."""

    t: list[float] = field(default_factory=list)
    command: list[tuple[float, float, float]] = field(default_factory=list)
    position: list[np.ndarray] = field(default_factory=list)        # truth, world
    rpy: list[np.ndarray] = field(default_factory=list)             # truth
    velocity: list[np.ndarray] = field(default_factory=list)        # truth, world linear
    yaw_rate: list[float] = field(default_factory=list)             # truth, world z
    plan_position: list[np.ndarray] = field(default_factory=list)
    plan_velocity: list[np.ndarray] = field(default_factory=list)   # heading frame (vx, vy, wz)
    estimate_position: list[np.ndarray] = field(default_factory=list)
    estimate_velocity: list[np.ndarray] = field(default_factory=list)
    ground: list[float] = field(default_factory=list)               # terrain height under the base
    feet: list[np.ndarray] = field(default_factory=list)            # truth: foot centres (n_feet × 3)
    contacts: list[np.ndarray] = field(default_factory=list)        # truth: the ground touches each foot
    fused: list[bool] = field(default_factory=list)                 # the tick fused a new measurement
    ik_failed: int = 0
    fell_at: float | None = None
    fall_detected_at: float | None = None                           # the controller declared the fall

    @property
    def fell(self) -> bool:
        return self.fell_at is not None

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self.__dict__.items() if isinstance(v, list)}

    def trace(self) -> Trace:
        """The truth as a :class:`~wbik.sim.analysis.Trace` (velocity, drift, height, attitude, swings)."""
        return Trace(np.array(self.t), np.array(self.position), np.array(self.rpy), np.array(self.velocity),
                     np.array(self.yaw_rate), np.array(self.feet), np.array(self.contacts), np.array(self.ground))

    def window(self, last: float) -> np.ndarray:
        t = np.array(self.t)
        return t >= t[-1] - last + 1e-9

    def velocity_heading(self, last: float = 5.0) -> np.ndarray:
        """Mean achieved (vx, vy, wz) in the heading frame over the last ``last`` seconds."""
        return self.trace().velocity_heading(last)

    def walk_start(self) -> float:
        """When the first command that moves the base came (s; the log's start if there is none)."""
        moving = np.flatnonzero(np.any(np.array(self.command) != 0.0, axis=1))
        return float(self.t[moving[0]] if len(moving) else self.t[0])

    def lateral_drift(self, last: float = 5.0, per: float = 5.0) -> float:
        """Sideways drift (m) per ``per`` metres travelled over the last ``last`` seconds, across the
        mean commanded direction of that window, taken in the heading the walk started in
        (:meth:`Trace.lateral_drift`)."""
        cmd = np.array(self.command)[self.window(last)].mean(axis=0)[:2]
        tr = self.trace()
        return tr.lateral_drift((float(cmd[0]), float(cmd[1])), last, per, heading=tr.heading_at(self.walk_start()))

    def heading_error(self, last: float = 5.0) -> float:
        """The trunk's mean yaw over the last ``last`` seconds minus the heading the walk started in (rad)."""
        tr = self.trace()
        return tr.heading_error(tr.heading_at(self.walk_start()), last)

    def plan_offset(self) -> np.ndarray:
        """|truth − plan| in the plane (m) at every tick."""
        return np.linalg.norm(np.array(self.position)[:, :2] - np.array(self.plan_position)[:, :2], axis=1)

    def estimate_errors(self, last: float = 5.0) -> tuple[float, float]:
        """(rms velocity error m/s, final position drift m) of the estimate against the truth."""
        w = self.window(last)
        ev = np.array(self.estimate_velocity)[w] - np.array(self.velocity)[w]
        ep = np.array(self.estimate_position) - np.array(self.position)
        return float(np.sqrt(np.mean(np.sum(ev * ev, axis=1)))), float(np.linalg.norm(ep[-1] - ep[0]))


class Lockstep:
    def __init__(self, controller: WalkingController, sim: Simulation, *, rate: float = 500.0, closed_loop: bool = True,
                 motors: str = "pd", link: LinkOptions | None = None, measurement_timeout: float = 0.05,
                 measurement_latency: float = 0.0, place: bool = True):
        """``place``: set the simulated robot down in the controller's configuration (False: leave the
        simulation as it is, e.g. a robot standing elsewhere than the plan). ``measurement_timeout`` and
        ``measurement_latency`` as ``wbik serve``'s (:class:`~wbik.server.stream.StreamOptions`)."""
        if motors not in ("pd", "position"):
            raise ValueError(f"motors must be 'pd' or 'position', got {motors!r}")
        self.controller, self.sim = controller, sim
        self.dt = 1.0 / rate
        self.closed_loop = closed_loop
        self.motors = motors
        self.link: MeasurementLink[tuple[int, Measurement]] | None = MeasurementLink(link) if link is not None else None
        self._sequence = 0
        self.intake = MeasurementIntake(latency_floor=measurement_latency)
        self.measurement_timeout = measurement_timeout
        if place:
            sim.reset(self._start_configuration())

    def _start_configuration(self) -> np.ndarray:
        """The controller's standing configuration, set down on the simulated ground."""
        q = self.controller.q.copy()
        return q

    def run(self, duration: float, command: Callable[[float], BaseCommand] | BaseCommand,
            stop_on_fall: bool = True) -> LockstepLog:
        """Run ``duration`` seconds; ``command`` is a BaseCommand or a function of time giving one."""
        if isinstance(command, BaseCommand):
            command = (lambda c: (lambda t: c))(command)
        ctl, sim, dt = self.controller, self.sim, self.dt
        log = LockstepLog()
        self._measured(sim.measure())
        p = sim.model.params
        for k in range(int(round(duration / dt))):
            t = k * dt
            cmd = command(t)
            m, age = self._delivered(sim.time) if self.closed_loop else (None, None)
            s = ctl.tick(dt, cmd, m, age)
            log.ik_failed += s.step.failed
            log.fused.append(s.measurement_fused)
            if s.fall_reason and log.fall_detected_at is None:
                log.fall_detected_at = t + dt
            if self.motors == "pd" and s.motor is not None:
                sim.command(s.motor)
            else:
                sim.command(MotorCommand.position_only(s.joints,
                                                       s.motor.dq if s.motor is not None else np.zeros(len(s.joints)),
                                                       p.default_kp, p.default_kd))
            sim.step(dt)
            self._measured(sim.measure())
            tr = sim.truth()
            log.t.append(t + dt)
            log.command.append((cmd.vx, cmd.vy, cmd.wz))
            log.position.append(tr.base_position)
            log.rpy.append(tr.rpy)
            log.velocity.append(tr.base_linear_velocity)
            log.yaw_rate.append(float(tr.base_angular_velocity[2]))
            log.feet.append(tr.foot_positions)
            log.contacts.append(tr.contacts)
            log.plan_position.append(s.base_position)
            log.plan_velocity.append(s.base_velocity)
            est = s.estimate
            log.estimate_position.append(est.position.copy() if est is not None else s.base_position)
            log.estimate_velocity.append(est.linear_velocity.copy() if est is not None else np.full(3, np.nan))
            ground = sim.terrain.height(float(tr.base_position[0]), float(tr.base_position[1]))
            log.ground.append(ground)
            if log.fell_at is None and (
                tr.base_position[2] - ground < FALL_HEIGHT or abs(tr.rpy[0]) > FALL_TILT or abs(tr.rpy[1]) > FALL_TILT):
                log.fell_at = t + dt
                if stop_on_fall:
                    break
        return log

    def _measured(self, m: Measurement) -> None:
        """The sensors were read at ``m.time``: straight to the controller, or into the link (numbered)."""
        if self.link is None:
            self.intake.offer(m, 0, m.time)
        elif self.link.wants(m.time):
            self._sequence += 1
            self.link.send((self._sequence, m), m.time)

    def _delivered(self, now: float) -> tuple[Measurement | None, float | None]:
        """The newest measurement at ``now`` and its age (None, None: none fresh), as the stream decides."""
        if self.link is not None:
            for seq, m in self.link.due(now):
                self.intake.offer(m, seq, now)
        m = self.intake.latest
        if m is None:
            return None, None
        age = self.intake.age(now)
        return (m, age) if age <= self.measurement_timeout else (None, None)
