"""The streaming walking service: commands in over Zenoh, a fixed-rate control loop, setpoints out.

``StreamService`` subscribes its inputs — ``wbik/<ns>/cmd/base`` (BaseCommand; the latest one
wins) and ``wbik/<ns>/cmd/feet`` (FeetCommand) — and runs
:class:`wbik.core.walking.WalkingController` on its own thread at ``rate`` Hz on a monotonic-clock
schedule: tick k is due at t₀ + k/rate. A tick that starts more than one period late skips the
slots it missed (counted in ``missed``) and advances the controller by the real elapsed time, so
the robot stays on the wall clock. Every tick publishes ``wbik/<ns>/joints`` (JointSetpoints) and
``wbik/<ns>/state`` (RobotState), and both go to the MCAP log through the tap. When no base
command has arrived for ``cmd_timeout`` seconds the controller gets a zero command: it decelerates
within its acceleration limits and stands once still.

**Every input message is logged as received.** An accepted one goes byte for byte to its key's
channel (``/wbik/<ns>/cmd/base``); a refused one (undecodable, non-finite, out of range, outside
the workspace, or a command the controller refuses — a biped asked to walk: it stands and
balances) goes to ``/wbik/<ns>/cmd/base/rejected`` as a ``RejectedMessage``: the bytes as they
arrived and the reason. Refusals are counted in ``RobotState.rejected_commands``; the loop goes on.

**Idle.** When nobody subscribes to ``joints`` or ``state`` (Zenoh's matching status of the two
publishers), no command is in force and the plan is at rest (standing, every foot down, base
still), the loop drops to ``idle_rate`` ticks per second: it still ticks the controller (by the
real elapsed time), publishes nothing, and logs a tick only when something in it changed or
``IDLE_LOG_INTERVAL_S`` has passed since the last logged one (a heartbeat). A subscriber or a
command wakes it at once; the full-rate schedule restarts from that moment, so the idle time
counts as no missed ticks.

**Faults.** An exception in a tick (the controller, building or publishing the messages) is a
*tick fault*: counted in ``RobotState.tick_faults`` with ``last_fault``, apart from rejected
commands, logged with its traceback (the first, then at most one a second), and the loop goes on
with the last setpoints. If every tick fails for ``FAULT_LIMIT_S`` the loop is declared dead: it
logs why, withdraws its liveliness token ``wbik/<ns>/alive/<instance>/stream`` and calls
``on_fault`` (in ``wbik serve`` the stream worker process then exits and its supervisor restarts
it). An exception in a subscriber's receive path is a fault too, never silent.

**Setpoints.** ``JointSetpoints`` carries, per joint, the controller's
:class:`~wbik.core.motor.MotorCommand`: position, velocity over the tick, and — when the controller
computed a feedforward — the feedforward torque and the suggested kp, kd. A tick whose IK step
failed keeps the last setpoints and says so (``RobotState.ik_failed``, ``ik_message``).

**Measured state.** ``wbik/<ns>/measured`` (RobotMeasurement: encoders, IMU, optional contacts
and external base) closes the loop: a measurement received within ``measurement_timeout`` of a
tick is handed to ``controller.tick`` (``RobotState.mode`` CLOSED, with the base estimate);
without one the loop runs open as it always did (mode OPEN). Undecodable, non-finite, partial,
out-of-order or attitude-less measurements are counted in ``RobotState.measurement`` and logged
on ``/wbik/<ns>/measured/rejected``; stale ones are counted per tick. Neither stops the loop.
Measurements back within ``estimate_hold`` of going stale continue the estimate; after a longer
gap, as the first time, it starts where the plan is.

Adding an input is one :class:`Input` in ``_inputs`` with its
``accept`` function (decode, validate, store; raise :class:`CommandError` to refuse), and what the
tick takes from it goes into :class:`TickInputs` in ``_tick_inputs`` — the one place the loop
gathers what it hands to ``controller.tick``; adding a RobotState field is a line in
:meth:`stream_messages.TickMessages.state` (and its reference in tests/test_stream_messages.py).
"""

from __future__ import annotations

import logging
import math
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from wbik.core import Robot
from wbik.core.estimation.intake import MeasurementIntake
from wbik.core.measurement import Measurement
from wbik.core.walking import BaseCommand, WalkingOptions, gait_named, terrain_from_spec
from wbik.core.walking.controller import WalkingState
from wbik.core.walking.factory import Controller, make_controller
from wbik.v1 import log_pb2, measurement_pb2, stream_pb2

from wbik_client import protocol as keyexprs

from .codec import stamp_ns
from .cpu_latency import CpuLatency
from .mcaplog import McapLog
from .measurement_codec import MeasurementDecoder, MeasurementError
from .stream_messages import LoopCounters, TickMessages, Timing
from .undeclare import undeclare

log = logging.getLogger("wbik.stream")

IDLE_LOG_INTERVAL_S = 2.0   # idle: a tick is logged at least this often (a heartbeat), besides every change
FAULT_LIMIT_S = 1.0         # every tick failing for this long: the loop is dead
WARN_INTERVAL_S = 1.0       # rejected commands and tick faults: at most one log line per this interval
# the loop missing more than MISSED_WARN_SHARE of its ticks over a window of MISSED_WINDOW_S says so (at most
# once per MISSED_WARN_INTERVAL_S): on a biped a missed tick is a lost correction, and the remedy is the host's
MISSED_WINDOW_S = 5.0
MISSED_WARN_SHARE = 0.01
MISSED_WARN_INTERVAL_S = 30.0


@dataclass
class StreamOptions:
    rate: float = 500.0         # control ticks per second
    cmd_timeout: float = 0.5    # seconds without a command before decelerating and standing
    gait: str = "trot"          # walking gait used when a command moves the base
    terrain: str = "flat"       # see wbik.core.walking.terrain_from_spec
    # swing clearance (m) above the higher end of a step / the ground on the way; None: the robot's own
    # (anymal_c 0.06), else 0.08 (WalkingOptions.apex_height)
    apex_height: float | None = WalkingOptions.apex_height
    stride_duration: float | None = None  # seconds per stride; None: the gait's own (trot 0.5, walk 0.8, ...)
    idle_rate: float = 5.0      # ticks per second while idle (no subscriber, no command, at rest); 0: never idle
    # s from a measurement's instant: an older newest one is stale (the loop stands, open, until a fresh one)
    measurement_timeout: float = 0.05
    # s: the least time a measurement takes from the robot's sampling to the service (its transport and
    # driver), which the robot's clock cannot show; added to every measurement's age, so the estimate is
    # propagated over it and the plan of the measurement's instant is found (0: not known)
    measurement_latency: float = 0.0
    # s: measurements back within this of stopping continue the estimate; after a longer gap (or the first
    # time) the plan is anchored again on the robot where it stands
    estimate_hold: float = 0.5
    # for simulators: every tick waits for the measurement that answers the previous setpoints (no wall-clock
    # schedule, no idle, no staleness; setpoints published with blocking congestion control), so that a
    # simulator over Zenoh in lockstep (`wbik sim --lockstep`) is the same run bit for bit. Never on a robot.
    lockstep: bool = False

    def validate(self) -> None:
        if not (math.isfinite(self.rate) and 1.0 <= self.rate <= 5000.0):
            raise ValueError(f"stream rate must be in [1, 5000] Hz, got {self.rate!r}")
        if not (math.isfinite(self.cmd_timeout) and self.cmd_timeout > 0):
            raise ValueError(f"command timeout must be positive, got {self.cmd_timeout!r}")
        gait_named(self.gait, self.stride_duration)
        if self.apex_height is not None and not (math.isfinite(self.apex_height) and 0.0 <= self.apex_height <= 0.3):
            raise ValueError(f"apex height must be in [0, 0.3] m, got {self.apex_height!r}")
        if not (math.isfinite(self.idle_rate) and (self.idle_rate == 0 or 0.1 <= self.idle_rate <= self.rate)):
            raise ValueError(f"idle rate must be 0 (never idle) or in [0.1, rate] Hz, got {self.idle_rate!r}")
        if not (math.isfinite(self.measurement_timeout) and self.measurement_timeout > 0):
            raise ValueError(f"measurement timeout must be positive, got {self.measurement_timeout!r}")
        if not (math.isfinite(self.measurement_latency) and 0.0 <= self.measurement_latency < self.measurement_timeout):
            raise ValueError("measurement latency must be >= 0 s and below the measurement timeout "
                             f"({self.measurement_timeout:g} s), got {self.measurement_latency!r}")
        if not (math.isfinite(self.estimate_hold) and self.estimate_hold >= 0):
            raise ValueError(f"estimate hold must be >= 0 s, got {self.estimate_hold!r}")


class CommandError(ValueError):
    """A refused input message; ``sequence`` is its sequence number when it decoded that far."""

    def __init__(self, message: str, sequence: int = 0):
        super().__init__(message)
        self.sequence = sequence


def decode_base_command(data: bytes) -> tuple[stream_pb2.BaseCommand, BaseCommand]:
    """Wire bytes → (message, core command); raises CommandError on garbage or non-finite values."""
    msg = stream_pb2.BaseCommand()
    try:
        msg.ParseFromString(data)
    except Exception as exc:
        raise CommandError(f"BaseCommand does not decode: {exc}") from None
    cmd = BaseCommand(
        msg.vx, msg.vy, msg.wz,
        msg.height if msg.HasField("height") else None,
        msg.roll if msg.HasField("roll") else None,
        msg.pitch if msg.HasField("pitch") else None,
        msg.gait or None,
    )
    try:
        cmd.validate()
        if cmd.gait:
            gait_named(cmd.gait)
    except ValueError as exc:
        raise CommandError(str(exc), msg.sequence) from None
    return msg, cmd


def decode_feet_command(data: bytes, feet: tuple[str, ...]) -> tuple[stream_pb2.FeetCommand, dict[str, np.ndarray]]:
    msg = stream_pb2.FeetCommand()
    try:
        msg.ParseFromString(data)
    except Exception as exc:
        raise CommandError(f"FeetCommand does not decode: {exc}") from None
    out = {}
    for i, t in enumerate(msg.feet):
        if t.frame not in feet:
            raise CommandError(f"feet[{i}].frame: unknown foot {t.frame!r}; feet are {list(feet)}", msg.sequence)
        p = np.array([t.position.x, t.position.y, t.position.z])
        if not np.all(np.isfinite(p)):
            raise CommandError(f"feet[{i}].position is not finite", msg.sequence)
        out[t.frame] = p
    return msg, out


@dataclass
class Input:
    """One subscribed key: ``accept(bytes)`` decodes, validates and stores a message (returning it,
    for its client stamp) or raises CommandError; the counts are of messages received on it."""

    key: str
    message_class: Any
    accept: Callable[[bytes], Any]
    received: int = 0
    rejected: int = 0
    command: bool = True   # refusals count as rejected commands (False: as rejected measurements)


class _RateLimited:
    """At most one log line per ``interval``; the lines held back are counted into the next one."""

    def __init__(self, interval: float = WARN_INTERVAL_S):
        self.interval, self.last, self.held = interval, -math.inf, 0

    def __call__(self, emit: Callable[[str], None], text: str) -> None:
        now = time.monotonic()
        if now - self.last >= self.interval:
            emit(text + (f" ({self.held} more since the last report)" if self.held else ""))
            self.last, self.held = now, 0
        else:
            self.held += 1


@dataclass
class TickInputs:
    """What one tick hands to ``controller.tick``: the base command in force (a zero or stand
    command once the last one timed out), its sequence number, whether it timed out, and the
    measurement to close the loop on (None: open loop)."""

    command: BaseCommand
    sequence: int
    timed_out: bool
    measurement: Measurement | None = None
    measurement_age: float = 0.0   # s from the measurement's instant to the tick


@dataclass
class _Tick:
    """What one tick produced, for the messages: the controller's state and the loop's timing."""

    state: WalkingState
    seq: int
    timed_out: bool
    dt: float
    period: float
    compute: float
    lateness: float
    missed: int


class _LoopDead(Exception):
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class _MissedWindow:
    """The walking loop's missed ticks over windows of MISSED_WINDOW_S; a warning when a window missed
    more than MISSED_WARN_SHARE of them, with the tick's compute time, at most once per MISSED_WARN_INTERVAL_S."""

    def __init__(self, namespace: str, period: float):
        self.namespace, self.period = namespace, period
        self.warned_at = -math.inf
        self.restart(None)

    def restart(self, now: float | None) -> None:
        """A new window from ``now`` (None: from the next tick, whose own lateness is not counted)."""
        self.start, self.ticks, self.missed = now, 0, 0
        self.compute: list[float] = []

    def add(self, now: float, missed: int, compute: float) -> None:
        if self.start is None:  # the first tick of the loop or after idling: its slot is where the window starts
            self.start = now
            return
        self.ticks += 1
        self.missed += missed
        self.compute.append(compute)
        if now - self.start < MISSED_WINDOW_S:
            return
        share = self.missed / (self.ticks + self.missed)
        if share > MISSED_WARN_SHARE and now - self.warned_at >= MISSED_WARN_INTERVAL_S:
            self.warned_at = now
            p50, p90 = np.percentile(self.compute, [50, 90]) * 1e3
            log.warning("walking loop of %s missed %.1f %% of its ticks over the last %.1f s (a tick took %.2f ms, "
                        "%.2f ms at the 90th percentile, of the %.2f ms period): give the loop a CPU of its own or "
                        "a real-time priority (wbik serve --stream-cpus, --stream-priority)", self.namespace,
                        100.0 * share, now - self.start, p50, p90, self.period * 1e3)
        self.restart(now)


class StreamService:
    def __init__(self, session: zenoh.Session, robot: Robot, mcap: McapLog | None = None,
                 *, namespace: str | None = None, options: StreamOptions | None = None,
                 controller: Controller | None = None, instance: str | None = None,
                 on_fault: Callable[[str], None] | None = None, cpu_latency: CpuLatency | None = None):
        self.options = options or StreamOptions()
        self.cpu_latency = cpu_latency  # touched on every tick at full rate: the CPUs stay awake (cpu_latency.py)
        self.options.validate()
        self.robot = robot
        self.mcap = mcap
        ns = keyexprs.check_robot_name(namespace or robot.name)
        self.namespace = ns
        # the robot's controller: the biped gait for two flat soles (walking.factory), else the four-legged gaits
        self.controller = controller or make_controller(robot, terrain_from_spec(self.options.terrain),
                                                        WalkingOptions(gait=self.options.gait,
                                                                       stride_duration=self.options.stride_duration,
                                                                       apex_height=self.options.apex_height))
        self.period = 1.0 / self.options.rate
        self.idle_period = 1.0 / self.options.idle_rate if self.options.idle_rate > 0 else 0.0
        self.key_cmd_base, self.key_cmd_feet = keyexprs.cmd_base(ns), keyexprs.cmd_feet(ns)
        self.key_joints, self.key_state = keyexprs.joints(ns), keyexprs.state(ns)
        self.key_alive = keyexprs.alive_stream(ns, instance) if instance else None
        self.key_measured = keyexprs.measured(ns)
        self._decoder = MeasurementDecoder(robot.joint_names, robot.feet)
        # the newest measurement and the robot's clock (under _lock)
        self._intake = MeasurementIntake(latency_floor=self.options.measurement_latency)
        self.controller.feedback.options.estimate_hold = self.options.estimate_hold
        self.measurement_rejected = 0
        self.measurement_stale = 0
        self.measurement_error = ""
        self.fused_ticks = 0
        self.propagated_ticks = 0
        self._closed_loop = False              # the newest measurement was fresh at the last tick
        self._was_closed = False               # the last tick was closed loop
        self._open_since = time.monotonic()    # when the measurements last stopped
        self._fallen = ""
        self._resume = False                   # a command asked to leave the fall's safe mode
        self._new_measurement = threading.Event()  # lockstep: the measurement answering the last setpoints came
        self._lock = threading.Lock()
        self._base: tuple[float, int, BaseCommand] | None = None   # (monotonic receive time, sequence, command)
        self._feet: tuple[float, dict[str, np.ndarray]] | None = None
        self._feet_dirty = False
        # a server.workspace.WorkspaceBox (ServiceApp sets it): cmd/feet targets outside are rejected
        self.workspace = None
        self.rejected = 0
        self.last_error = ""
        self.tick_faults = 0
        self.last_fault = ""
        self.ticks = 0
        self.missed = 0
        self.idle = False
        self.last_tick_at = time.monotonic()   # the loop's progress, for a watchdog
        self.failed: str | None = None         # the traceback that ended the loop, if one did
        self._on_fault = on_fault
        self._warn_reject, self._warn_fault = _RateLimited(), _RateLimited()
        self._stop = threading.Event()
        self._wake = threading.Event()         # a command or a subscriber arrived: leave idle now
        self._token = None
        congestion = zenoh.CongestionControl.BLOCK if self.options.lockstep else zenoh.CongestionControl.DROP
        self._pub_joints = session.declare_publisher(self.key_joints, congestion_control=congestion)
        self._pub_state = session.declare_publisher(self.key_state)
        self._matching = [p.declare_matching_listener(self._on_matching) for p in (self._pub_joints, self._pub_state)]
        self._subscribed = self._pub_joints.matching_status.matching or self._pub_state.matching_status.matching
        self._inputs = [
            Input(self.key_cmd_base, stream_pb2.BaseCommand, self._accept_base),
            Input(self.key_cmd_feet, stream_pb2.FeetCommand, self._accept_feet),
            Input(self.key_measured, measurement_pb2.RobotMeasurement, self._accept_measured, command=False),
        ]
        self._measurements = next(i for i in self._inputs if not i.command)
        self._subs = [session.declare_subscriber(i.key, self._receiver(i)) for i in self._inputs]
        self._session = session
        self._messages = TickMessages(list(robot.joint_names), list(robot.feet), self.options.terrain)
        self._thread = threading.Thread(target=self._run, name=f"wbik-stream-{ns}", daemon=True)
        self._thread.start()
        log.info("streaming %s at %g Hz (gait %s, terrain %s)", self.key_joints,
                 self.options.rate, self.options.gait, self.options.terrain)

    # -- subscribers (Zenoh threads): decode, validate, store; never touch the controller ------
    def _receiver(self, inp: Input) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            recv = time.time_ns()
            try:
                data = sample.payload.to_bytes()
                inp.received += 1
                try:
                    msg = inp.accept(data)
                except CommandError as err:
                    return self._reject(inp, data, recv, err)
                self._tap(inp.key, inp.message_class, data, recv, stamp_ns(msg))
                self._wake.set()
            except Exception as exc:  # a bug on the receive path: counted and logged, never silent
                self._tick_fault(f"receiving on {inp.key}", exc)

        return on_sample

    def _reject(self, inp: Input, data: bytes, recv_ns: int, err: CommandError) -> None:
        with self._lock:
            inp.rejected += 1
            if inp.command:
                self.rejected += 1
                self.last_error = str(err)
            else:
                self.measurement_rejected += 1
                self.measurement_error = str(err)
        rec = log_pb2.RejectedMessage(key=inp.key, payload=data, reason=str(err), sequence=err.sequence)
        self._tap(f"{inp.key}/rejected", log_pb2.RejectedMessage, rec.SerializeToString(), recv_ns)
        self._warn_reject(log.warning, f"rejected a message on {inp.key}: {err}")

    def _accept_base(self, data: bytes) -> stream_pb2.BaseCommand:
        msg, cmd = decode_base_command(data)
        try:
            self.controller.check_command(cmd)  # e.g. a biped asked to walk
        except ValueError as exc:
            raise CommandError(str(exc), msg.sequence) from None
        with self._lock:
            self._base = (time.monotonic(), msg.sequence, cmd)
            self._resume = self._resume or msg.resume
        return msg

    def _accept_measured(self, data: bytes) -> measurement_pb2.RobotMeasurement:
        try:
            msg = self._decoder.parse(data)
            m, seq = self._decoder.from_message(msg)
        except MeasurementError as exc:
            raise CommandError(str(exc)) from None
        if m.imu_quat_xyzw is None and m.base_quat_xyzw is None:
            raise CommandError("no attitude (imu.orientation or base_pose): a measurement without one "
                               "cannot close the loop", seq)
        with self._lock:  # repeated, overtaken and lost ones are counted there, not refused
            if self._intake.offer(m, seq, time.monotonic()) == "new":
                self._new_measurement.set()
        return msg

    def _check_workspace(self, feet: dict[str, np.ndarray], seq: int) -> None:
        """Refuse foot targets outside the workspace boxes (base frame: the current base target)."""
        from .workspace import OutsideWorkspace

        b = self.controller.base_target  # read once: the loop swaps in a new pose, never mutates it
        try:
            self.workspace.check_points(feet.items(), (b.translation.copy(), b.rotation.copy()))
        except OutsideWorkspace as exc:
            raise CommandError(f"feet[{exc.index}]: {exc}", seq) from None

    def _accept_feet(self, data: bytes) -> stream_pb2.FeetCommand:
        msg, feet = decode_feet_command(data, self.robot.feet)
        if self.workspace is not None and feet:
            self._check_workspace(feet, msg.sequence)
        with self._lock:
            self._feet = (time.monotonic(), feet) if feet else None
            self._feet_dirty = True
        return msg

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        try:
            self._subscribed = self._pub_joints.matching_status.matching or self._pub_state.matching_status.matching
        except Exception:  # undeclared while closing
            self._subscribed = bool(status.matching)
        self._wake.set()

    def _tap(self, key: str, cls, data: bytes, log_ns: int, publish_ns: int | None = None) -> None:
        if self.mcap is not None:
            self.mcap.log(f"/{key}", cls, data, log_ns, publish_ns)

    # -- faults -------------------------------------------------------------------------------
    def _tick_fault(self, where: str, exc: BaseException) -> None:
        text = f"{where}: {type(exc).__name__}: {exc}"
        with self._lock:
            self.tick_faults += 1
            self.last_fault = text
        tb = traceback.format_exc()
        self._warn_fault(log.error, f"walking loop of {self.namespace}, tick fault #{self.tick_faults}: {text}\n{tb}")

    @property
    def loop_thread(self) -> threading.Thread:
        """The thread of the control loop."""
        return self._thread

    def _withdraw(self) -> None:
        token, self._token = self._token, None
        undeclare(token)

    # -- the control loop ---------------------------------------------------------------------
    def _tick_inputs(self, now: float) -> TickInputs:
        """The latest inputs, as this tick hands them to the controller (feet commands are applied
        here, on the loop's thread)."""
        ctl = self.controller
        with self._lock:
            base, feet, dirty = self._base, self._feet, self._feet_dirty
            self._feet_dirty = False
            if feet is not None and now - feet[0] > self.options.cmd_timeout:
                self._feet, feet, dirty = None, None, True
        if dirty:
            ctl.set_feet(feet[1] if feet else None)
        measurement, age = self._fresh_measurement(now)
        if base is None or now - base[0] > self.options.cmd_timeout:
            b = ctl.base.state
            still = abs(b.vx) + abs(b.vy) + abs(b.wz) < 1e-9
            return TickInputs(BaseCommand(gait="stand" if still else None), base[1] if base else 0, True,
                              measurement, age)
        return TickInputs(base[2], base[1], False, measurement, age)

    def _fresh_measurement(self, now: float) -> tuple[Measurement | None, float]:
        """The newest measurement and its age at ``now`` if it is younger than ``measurement_timeout``
        (the controller fuses it once and propagates it over its age; see WalkingController.tick)."""
        with self._lock:
            meas, age = self._intake.latest, self._intake.age(now)
        if self.options.lockstep:  # the measurement answers the previous setpoints: it is of this tick
            return (meas, 0.0) if meas is not None else (None, 0.0)
        fresh = meas is not None and age <= self.options.measurement_timeout
        if meas is not None and not fresh:
            self.measurement_stale += 1
        if self._closed_loop and not fresh:
            self._open_since = now
            log.warning("walking loop of %s: measurements stopped (none younger than %g s): the robot stands, "
                        "open loop, until they return", self.namespace, self.options.measurement_timeout)
        self._closed_loop = fresh
        return (meas, age) if fresh else (None, 0.0)

    def _loop_events(self, s: WalkingState, now: float) -> None:
        """Log the loop closing (anchored on the robot, or its estimate going on), a fall, and count."""
        if s.anchored:
            log.info("walking loop of %s: closed loop on %s, the plan anchored on the robot where it stands",
                     self.namespace, self.key_measured)
        elif s.closed_loop and not self._was_closed:
            log.info("walking loop of %s: measurements back after %.0f ms: closed loop, the estimate goes on",
                     self.namespace, 1e3 * (now - self._open_since))
        self._was_closed = s.closed_loop
        if s.fall_reason and not self._fallen:
            log.error("walking loop of %s: the robot fell (%s): walking stopped, the motors only damp until a base "
                      "command with resume", self.namespace, s.fall_reason)
        self._fallen = s.fall_reason
        if s.closed_loop and s.estimate is not None and not s.fall_reason:
            if s.measurement_fused:
                self.fused_ticks += 1
            else:
                self.propagated_ticks += 1

    def _may_idle(self, now: float, last: WalkingState | None) -> bool:
        """Nobody listens, no command is in force and the plan is at rest."""
        if not self.idle_period or self._subscribed or last is None:
            return False
        with self._lock:
            base, feet = self._base, self._feet
        if feet is not None or (base is not None and now - base[0] <= self.options.cmd_timeout):
            return False
        return (last.gait == "stand" and all(last.contacts) and not np.any(last.base_velocity)
                and self.controller.scheduler.pending is None)

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # the loop is dead: say why, withdraw the token, tell the owner
            reason = exc.reason if isinstance(exc, _LoopDead) else f"{type(exc).__name__}: {exc}"
            tb = traceback.format_exc()
            self.failed = f"{reason}\n{tb}"
            log.error("walking loop of %s died: %s\n%s", self.namespace, reason, tb)
            self._withdraw()
            if self._on_fault is not None:
                self._on_fault(self.failed)

    def _loop(self) -> None:
        period, idle_period = self.period, self.idle_period
        t0 = time.monotonic()
        k = 0
        prev_q = self.controller.q.copy()
        last_state: WalkingState | None = None
        last_tick = t0
        failing_since: float | None = None
        idle_logged: tuple | None = None
        idle_logged_at = -math.inf
        window = _MissedWindow(self.namespace, period)
        while not self._stop.is_set():
            now = time.monotonic()
            if self.options.lockstep:  # the next tick is due when the measurement answering this one comes
                if not self._new_measurement.wait(0.1):
                    self.last_tick_at = time.monotonic()  # waiting for the simulator is no stall
                    if self.ticks == 0:  # say that the stream is there (its state only: setpoints would step the sim)
                        self._waiting_state()
                    continue
                self._new_measurement.clear()
                now = time.monotonic()
                dt, lateness, missed, slot = period, 0.0, 0, period
            elif self._may_idle(now, last_state):
                if not self.idle:
                    self.idle = True
                    self._wake.clear()  # set by every command while active: only what comes from now on wakes
                    log.info("walking loop of %s idle: no subscriber, no command, standing (%g Hz)",
                             self.namespace, self.options.idle_rate)
                self._wake.wait(max(0.0, last_tick + idle_period - now))
                self._wake.clear()
                now = time.monotonic()
                if self._stop.is_set() or not self._may_idle(now, last_state):
                    continue  # woken: run at full rate from the next pass
                dt, lateness, missed, slot = now - last_tick, 0.0, 0, idle_period
            else:
                if self.idle:  # woken: the full-rate schedule starts now, the idle time is no missed tick
                    self.idle = False
                    log.info("walking loop of %s active", self.namespace)
                    t0, k = now, 0
                    first_dt = max(period, now - last_tick)
                    window.restart(None)
                else:
                    first_dt = None
                due = t0 + k * period
                if now < due:
                    time.sleep(due - now)
                    now = time.monotonic()
                lateness = now - due
                missed = int(lateness // period) if lateness >= period else 0
                k += missed + 1
                self.missed += missed
                dt = first_dt if first_dt is not None else period * (1 + missed)
                slot = period
            if self.cpu_latency is not None and not self.idle:
                self.cpu_latency.touch()
            start = time.perf_counter()
            try:
                inputs = self._tick_inputs(now)
                with self._lock:
                    resume, self._resume = self._resume, False
                if resume and self.controller.resume():
                    log.warning("walking loop of %s: resumed after the fall: the plan starts where the robot stands",
                                self.namespace)
                s = self.controller.tick(dt, inputs.command, inputs.measurement, inputs.measurement_age)
                self._loop_events(s, now)
            except Exception as exc:  # keep the last setpoints, count, report, go on
                self._tick_fault("control tick", exc)
                failing_since = now if failing_since is None else failing_since
                if now - failing_since >= FAULT_LIMIT_S:
                    raise _LoopDead(
                        f"every tick failed for {now - failing_since:.1f} s (last: {self.last_fault})") from exc
                last_tick = self.last_tick_at = now
                continue
            failing_since = None
            compute = time.perf_counter() - start
            self.ticks += 1
            last_tick = self.last_tick_at = now
            last_state = s
            tick = _Tick(s, inputs.sequence, inputs.timed_out, dt, slot, compute, lateness, missed)
            if self.idle:
                key = self._idle_key(s, inputs.sequence, inputs.timed_out)
                if key != idle_logged or now - idle_logged_at >= IDLE_LOG_INTERVAL_S:
                    self._emit(tick, prev_q, publish=False)
                    idle_logged, idle_logged_at = key, now
            else:
                idle_logged = None
                self._emit(tick, prev_q, publish=True)
                if not self.options.lockstep:   # after the setpoints are out: a warning may be logged
                    window.add(now, missed, compute)
            prev_q = s.q
            if self._token is None and self.key_alive is not None and not self._stop.is_set():
                self._token = self._session.liveliness().declare_token(self.key_alive)  # the loop runs: say so

    def _waiting_state(self) -> None:
        """Lockstep, before the first measurement: the plan's state at rest, published (so clients that wait
        for the stream, as `wbik walk` does, send their commands before the simulation starts)."""
        s = self.controller.state()
        with self._lock:
            base = self._base
        seq = base[1] if base is not None and time.monotonic() - base[0] <= self.options.cmd_timeout else 0
        t = _Tick(s, seq, seq == 0, self.period, self.period, 0.0, 0.0, 0)
        try:
            self._pub_state.put(self._state_msg(t, time.time_ns()))
        except Exception as exc:
            if not self._stop.is_set():
                self._tick_fault("publishing the waiting state", exc)

    def _idle_key(self, s: WalkingState, seq: int, timed_out: bool) -> tuple:
        """What makes an idle tick worth logging when it differs from the last one logged."""
        with self._lock:
            counts = (self.rejected, self.tick_faults)
        return (s.gait, tuple(s.contacts), seq, timed_out, counts, np.round(s.joints, 6).tobytes())

    def _emit(self, t: _Tick, prev_q: np.ndarray, publish: bool) -> None:
        """Build, publish (unless idle) and log the tick's two messages; a failure is a tick fault. The
        setpoints go out before the state is built: the robot waits for them, the state is a report."""
        try:
            stamp = time.time_ns()
            joints = self._joints_msg(t.state, prev_q, t.dt, stamp)
        except Exception as exc:
            return self._tick_fault("building the tick's messages", exc)
        if publish and not self._put(self._pub_joints, joints):
            publish = False  # one fault per tick: the state is not tried after the setpoints failed
        try:
            state = self._state_msg(t, stamp)
        except Exception as exc:
            self._tap(self.key_joints, stream_pb2.JointSetpoints, joints, stamp)
            return self._tick_fault("building the tick's messages", exc)
        if publish:
            self._put(self._pub_state, state)
        self._tap(self.key_joints, stream_pb2.JointSetpoints, joints, stamp)
        self._tap(self.key_state, stream_pb2.RobotState, state, stamp)

    def _put(self, publisher: zenoh.Publisher, data: bytes) -> bool:
        """Publish ``data``; a failure is a tick fault (unless the session is closing under us): False."""
        try:
            publisher.put(data)
            return True
        except Exception as exc:
            if not self._stop.is_set():
                self._tick_fault("publishing", exc)
            return False

    def _joints_msg(self, s: WalkingState, prev_q: np.ndarray, dt: float, stamp: int) -> bytes:
        """JointSetpoints bytes: positions and velocities per joint, the feedforward when computed."""
        r, motor = self.robot, s.motor
        dq = motor.dq if motor is not None else (s.q[r.idx_q] - prev_q[r.idx_q]) / dt
        return self._messages.joints(self.ticks, s, dq, dt, stamp)

    def _state_msg(self, t: _Tick, stamp: int) -> bytes:
        """RobotState bytes of the tick (stream_messages.py fills every field)."""
        sch = self.controller.scheduler
        with self._lock:
            n = self._intake.counts
            c = LoopCounters(self.rejected, self.last_error, self.tick_faults, self.last_fault,
                             self._measurements.received - self.measurement_rejected,
                             self.measurement_rejected, self.measurement_stale, self.measurement_error,
                             repeated=n.repeated, out_of_order=n.out_of_order, lost=n.gaps,
                             fused_ticks=self.fused_ticks, propagated_ticks=self.propagated_ticks,
                             latency=self._intake.latency())
        if t.state.closed_loop:
            c.measurement_age = self.controller.feedback.age
        timing = Timing(t.period, t.dt, t.compute, t.lateness, t.missed, self.missed, self.ticks)
        return self._messages.state(self.ticks, t.state, sch.pending.name if sch.pending else "", t.seq, t.timed_out,
                                    c, timing, stamp)

    # -- status -------------------------------------------------------------------------------
    def stalled(self, limit_s: float = 2.0) -> str | None:
        """Why the loop looks stuck (no tick for ``limit_s`` beyond its period), or None."""
        if not self._thread.is_alive() or self._stop.is_set():
            return None
        quiet = time.monotonic() - self.last_tick_at
        expected = self.idle_period if self.idle else self.period
        return f"no tick for {quiet:.1f} s" if quiet > limit_s + expected else None

    def counters(self) -> dict[str, int]:
        with self._lock:
            out = {"ticks": self.ticks, "missed": self.missed,
                   "rejected": self.rejected, "tick_faults": self.tick_faults}
        out.update({f"received {i.key}": i.received for i in self._inputs})
        return out

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5)
        self._withdraw()
        undeclare(*self._subs, *self._matching, self._pub_joints, self._pub_state)

