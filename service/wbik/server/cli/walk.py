"""``wbik walk``: drive the streaming controller through a scripted command sequence.

The script is a JSON file — a list of segments, or ``{"gait": ..., "segments": [...]}`` — each
segment ``{"duration": s, "vx": m/s, "vy": m/s, "wz": rad/s, "gait": ..., "height": m, "roll": rad,
"pitch": rad}`` (all but ``duration`` optional), or one segment from the flags
(``--vx 0.3 --duration 5``), or by default the 20 s reference walk (trot forward at 0.5 m/s, turn,
step sideways, stop). Commands go to ``wbik/<ns>/cmd/base`` at ``--rate`` Hz; the robot's state on
``wbik/<ns>/state`` feeds a progress bar. A stop (zero command, gait ``stand``) is sent at the end,
and on Ctrl-C (then the summary so far, exit 130).

The summary says what the robot did: in closed loop how far the estimate of the base
(``RobotState.base_estimate``) moved and turned, in open loop how far the plan did (no
measurement: the plan is all there is), saying which. A fall (``LOOP_MODE_FALLEN``) is exit 1;
``wbik walk --resume`` sends the explicit command after which the robot walks again.

:class:`CommandPublisher` is the small publisher ``wbik teleop`` shares.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from wbik.core.walking import BaseCommand, Segment, gait_named, scripted_walk
from wbik.core.walking.script import total_duration
from wbik.v1 import stream_pb2

from wbik_client import protocol


# -- publishing commands -------------------------------------------------------------------------
class CommandPublisher:
    """Publishes BaseCommand on ``wbik/<ns>/cmd/base``, keeps the latest RobotState, and counts what
    comes back: states and joint setpoints received, the path the base travelled — the estimate's
    in closed loop, the plan's in open loop —, the ticks the loop missed while it was watched, and
    the first fallen state."""

    def __init__(self, namespace: str = "go1", *, connect: list[str] | None = None,
                 config_file: str | None = None, session: zenoh.Session | None = None):
        ns = protocol.check_robot_name(namespace)
        self._own = session is None
        self.session = session if session is not None else zenoh.open(protocol.client_config(connect, config_file))
        self._pub = self.session.declare_publisher(protocol.cmd_base(ns))
        self._seq = itertools.count(1)
        self._lock = threading.Lock()
        self.state: stream_pb2.RobotState | None = None
        self.first_state: stream_pb2.RobotState | None = None
        self.states = 0
        self.setpoints = 0
        self.sent = 0
        self.path = {"closed": 0.0, "open": 0.0}    # metres the base travelled (x, y): estimate, plan
        # radians it turned about z, net (signed, unwrapped: a trot's yaw rocking cancels; two full circles are 4π)
        self.turns = {"closed": 0.0, "open": 0.0}
        self.fell: stream_pb2.RobotState | None = None  # the first state that says the robot fell
        self._subs = [self.session.declare_subscriber(protocol.state(ns), self._on_state),
                      self.session.declare_subscriber(protocol.joints(ns), self._on_joints)]

    def _on_state(self, sample) -> None:
        m = stream_pb2.RobotState()
        m.ParseFromString(sample.payload.to_bytes())
        with self._lock:
            prev = self.state
            if prev is not None:
                loop = _loop(m)
                if loop is not None and loop == _loop(prev):  # no sum across a change of loop (re-anchoring)
                    a, b = _base(prev, loop), _base(m, loop)
                    self.path[loop] += math.hypot(b.position.x - a.position.x, b.position.y - a.position.y)
                    turn = _yaw(b.orientation) - _yaw(a.orientation)
                    self.turns[loop] += math.remainder(turn, math.tau)
            else:
                self.first_state = m
            if m.mode == stream_pb2.LOOP_MODE_FALLEN and self.fell is None:
                self.fell = m
            self.state = m
            self.states += 1

    def _on_joints(self, sample) -> None:
        with self._lock:
            self.setpoints += 1

    def latest(self) -> stream_pb2.RobotState | None:
        with self._lock:
            return self.state

    def send(self, cmd: BaseCommand, *, resume: bool = False) -> stream_pb2.BaseCommand:
        m = to_message(cmd, next(self._seq))
        m.resume = resume
        self._pub.put(m.SerializeToString())
        self.sent += 1
        return m

    def wait_for_state(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.latest() is not None:
                return True
            time.sleep(0.02)
        return False

    def missed_before(self) -> int:
        """The loop's missed ticks in the first state this publisher saw."""
        with self._lock:
            return self.first_state.timing.missed_total if self.first_state is not None else 0

    def summary(self) -> WalkSummary:
        with self._lock:
            first, last = self.first_state, self.state
            missed = last.timing.missed_total - first.timing.missed_total if first is not None else 0
            rejected = last.rejected_commands - first.rejected_commands if first is not None else 0
            return WalkSummary(self.sent, self.states, self.setpoints, self.path["closed"], self.turns["closed"],
                               self.path["open"], self.turns["open"], missed, rejected,
                               last.last_error if last is not None else "",
                               self.fell.fall_reason or "the estimate says so" if self.fell is not None else "")

    def close(self) -> None:
        for h in (*self._subs, self._pub):
            try:
                h.undeclare()
            except Exception:  # the session may be gone already
                pass
        if self._own:
            self.session.close()

    def __enter__(self) -> CommandPublisher:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _loop(m: stream_pb2.RobotState) -> str | None:
    """Which base a state's travel is read from: "closed" (the estimate), "open" (the plan), or
    None (fallen: the robot does not walk)."""
    if m.mode == stream_pb2.LOOP_MODE_CLOSED and m.HasField("base_estimate"):
        return "closed"
    if m.mode == stream_pb2.LOOP_MODE_FALLEN:
        return None
    return "open"


def _base(m: stream_pb2.RobotState, loop: str):
    return m.base_estimate if loop == "closed" else m.base


def _yaw(q) -> float:
    """Yaw of a quaternion (x, y, z, w) about the world z axis."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


@dataclass
class WalkSummary:
    """What a walk sent and what came back while it ran."""

    commands: int            # BaseCommands published
    states: int              # RobotStates received
    setpoints: int           # JointSetpoints received
    measured_distance: float  # metres the estimated base travelled in closed loop
    measured_turned: float   # radians it turned about z (net, counter-clockwise positive)
    planned_distance: float  # metres the planned base travelled in open loop (no measurements)
    planned_turned: float
    missed_ticks: int        # control ticks the loop missed during the walk (not since the service started)
    rejected: int            # commands the service rejected during the walk
    last_error: str = ""     # why the last one was rejected
    fell: str = ""           # why the robot fell, when it did

    @property
    def distance(self) -> float:
        return self.measured_distance + self.planned_distance

    @property
    def turned(self) -> float:
        return self.measured_turned + self.planned_turned

    def format(self) -> str:
        closed = self.measured_distance > 0 or self.measured_turned != 0
        opened = self.planned_distance > 0 or self.planned_turned != 0 or not closed
        moved = []
        if closed:
            moved.append(f"the robot moved the base {self.measured_distance:.2f} m and turned it "
                         f"{math.degrees(self.measured_turned):.0f}° (measured: closed loop, the estimate)")
        if opened:
            moved.append(f"the plan moved the base {self.planned_distance:.2f} m and turned it "
                         f"{math.degrees(self.planned_turned):.0f}° (open loop: no measurements, the plan only)")
        line = (f"wbik walk: {self.commands} commands sent, {self.setpoints} setpoints and "
                f"{self.states} states received, {' and '.join(moved)}, {self.missed_ticks} missed ticks")
        if self.rejected:
            line += f", {self.rejected} commands rejected ({self.last_error})"
        if self.fell:
            line += f"; the robot fell ({self.fell})"
        return line


def to_message(cmd: BaseCommand, sequence: int) -> stream_pb2.BaseCommand:
    m = stream_pb2.BaseCommand(sequence=sequence, vx=cmd.vx, vy=cmd.vy, wz=cmd.wz, gait=cmd.gait or "")
    for name in ("height", "roll", "pitch"):
        v = getattr(cmd, name)
        if v is not None:
            setattr(m, name, v)
    m.client_stamp.FromNanoseconds(time.time_ns())
    return m


# -- scripts -------------------------------------------------------------------------------------
_FIELDS = {"vx", "vy", "wz", "height", "roll", "pitch", "gait"}


def load_script(path: str | Path) -> list[Segment]:
    """Segments from a JSON script (see the module docstring); raises ValueError with the culprit."""
    with open(path) as f:
        try:
            doc = json.load(f)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not JSON: {exc}") from None
    default_gait = None
    if isinstance(doc, dict):
        default_gait = doc.get("gait")
        doc = doc.get("segments")
    if not isinstance(doc, list) or not doc:
        raise ValueError(f"{path}: expected a non-empty list of segments")
    out = []
    for i, seg in enumerate(doc):
        if not isinstance(seg, dict) or "duration" not in seg:
            raise ValueError(f"{path}: segment {i} needs a duration")
        unknown = set(seg) - _FIELDS - {"duration"}
        if unknown:
            raise ValueError(f"{path}: segment {i} has unknown fields {sorted(unknown)}")
        try:
            d = float(seg["duration"])
            if not (math.isfinite(d) and d > 0):
                raise ValueError("duration must be a positive number of seconds")
            gait = seg.get("gait", default_gait)
            if gait:
                gait_named(gait)
            opt = {k: (float(seg[k]) if seg.get(k) is not None else None) for k in ("height", "roll", "pitch")}
            cmd = BaseCommand(float(seg.get("vx", 0)), float(seg.get("vy", 0)),
                              float(seg.get("wz", 0)), gait=gait, **opt)
            cmd.validate()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: segment {i}: {exc}") from None
        out.append(Segment(d, cmd))
    return out


def script_from_args(args) -> list[Segment]:
    if args.script:
        return load_script(args.script)
    if args.gait:
        try:
            gait_named(args.gait)
        except (KeyError, ValueError) as exc:
            raise ValueError(f"--gait: {exc.args[0] if exc.args else exc}") from None
    if any(v is not None for v in (args.vx, args.vy, args.wz, args.duration)):
        cmd = BaseCommand(args.vx or 0.0, args.vy or 0.0, args.wz or 0.0, args.height, gait=args.gait)
        cmd.validate()
        return [Segment(args.duration or 5.0, cmd)]
    if getattr(args, "resume", False):
        return []  # --resume alone: the resume command, no walk
    return scripted_walk(args.gait or "trot")


RESUME_SETTLE_S = 0.5  # a resumed robot that is fallen again within this long could not stand up


def resume(publisher: CommandPublisher, timeout: float, period: float = 0.02) -> stream_pb2.RobotState | None:
    """Send the explicit resume a fallen robot waits for (``BaseCommand.resume`` on a standing zero
    command) at 1/``period`` Hz until states say it is no longer fallen for ``RESUME_SETTLE_S`` (a
    robot resumed while it lies is declared fallen again at once), at most ``timeout`` s; the last
    state then, or None."""
    deadline = time.monotonic() + timeout
    up_since = None
    sent = 0
    while True:
        state = publisher.latest()
        fallen = state is None or state.mode == stream_pb2.LOOP_MODE_FALLEN
        if fallen or sent < 3:
            publisher.send(BaseCommand(gait="stand"), resume=True)
            sent += 1
            up_since = None
        elif up_since is None:
            up_since = time.monotonic()
        elif time.monotonic() - up_since >= RESUME_SETTLE_S:
            return state
        if time.monotonic() >= deadline:
            return None
        time.sleep(period)


def progress_line(t: float, total: float, seg_index: int, n_segs: int, cmd: BaseCommand,
                  state, width: int = 30, missed_before: int = 0) -> str:
    """The progress bar; ``missed_before``: the loop's missed ticks when the walk began (the line
    shows the walk's own)."""
    frac = min(max(t / total, 0.0), 1.0)
    bar = "#" * int(round(frac * width))
    line = (f"[{bar:<{width}}] {frac * 100:5.1f}% {t:5.1f}/{total:.1f} s  seg {seg_index + 1}/{n_segs}  "
            f"cmd vx={cmd.vx:+.2f} vy={cmd.vy:+.2f} wz={cmd.wz:+.2f}")
    if state is not None:
        p = state.base.position
        feet = "".join("■" if f.contact else "□" for f in state.feet)
        missed = state.timing.missed_total - missed_before
        line += f"  | {state.gait:<5} {feet} base ({p.x:+.2f}, {p.y:+.2f}) missed {missed}"
    return line


def run_walk(segments: list[Segment], publisher: CommandPublisher, *,
             rate: float = 50.0, out=None, progress: bool = True) -> int:
    out = out or sys.stderr
    total = total_duration(segments)
    period = 1.0 / rate
    t0 = time.monotonic()
    ends = list(itertools.accumulate(seg.duration for seg in segments))  # each segment's end time
    k, t = 0, 0.0
    try:
        while True:
            t = time.monotonic() - t0
            if t >= total:
                break
            idx = next((i for i, end in enumerate(ends) if t < end), len(segments) - 1)
            cmd = segments[idx].command
            publisher.send(cmd)
            if progress and k % max(1, int(rate / 10)) == 0:
                out.write("\r" + progress_line(t, total, idx, len(segments), cmd, publisher.latest(),
                                               missed_before=publisher.missed_before()))
                out.flush()
            k += 1
            time.sleep(max(0.0, t0 + k * period - time.monotonic()))
    except KeyboardInterrupt:  # Ctrl-C: the robot is stopped before anything else is said
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second one must not cut the stop short
        send_stop(publisher, period)
        if progress:
            out.write("\n")
            out.flush()
        raise
    send_stop(publisher, period)
    if progress:
        out.write("\r" + progress_line(total, total, len(segments) - 1, len(segments), BaseCommand(),
                                       publisher.latest(), missed_before=publisher.missed_before()) + "\n")
        out.flush()
    return 0


def send_stop(publisher: CommandPublisher, period: float = 0.02) -> None:
    """The stop: a zero command with gait ``stand``, three times (one lost on the way is no matter)."""
    for _ in range(3):
        publisher.send(BaseCommand(gait="stand"))
        time.sleep(period)


def moves(segments: list[Segment]) -> bool:
    """True when some segment asks the base to move."""
    return any(not seg.command.is_zero for seg in segments)


def cmd_walk(args) -> int:
    from wbik_client.cli_support import CliError, Exit, namespace_of, open_session

    try:
        segments = script_from_args(args)
    except OSError as exc:
        raise CliError(f"{exc.filename}: {exc.strerror}") from None
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise CliError(f"--rate must be a positive number of commands per second, got {args.rate:g}")
    ns = namespace_of(args)
    # Ctrl-C (SIGINT) stops the robot, also where it reached us ignored (a job started with `&` by a script)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    interrupted = False
    with open_session(args) as session, CommandPublisher(ns, session=session) as pub:
        if not pub.wait_for_state(args.wait):
            raise CliError(f"no state on {protocol.state(ns)} within {args.wait:g} s: is `wbik serve` running "
                           "with the stream on, and may this user subscribe to it?", Exit.UNREACHABLE)
        progress = args.progress if args.progress is not None else sys.stderr.isatty()
        try:
            if args.resume:
                state = resume(pub, args.wait, 1.0 / args.rate)
                if state is None:
                    raise CliError(f"the robot still says it fell after {args.wait:g} s of resume commands "
                                   f"({pub.latest().fall_reason or 'no reason given'})", Exit.NOT_MET)
                print(f"wbik walk: resumed: the loop is {_mode_name(state)}", flush=True)
                pub.fell = None  # the fall before the resume is not this walk's
            if segments:
                run_walk(segments, pub, rate=args.rate, progress=progress)
            time.sleep(0.1)  # the last states on their way
        except KeyboardInterrupt:  # run_walk has sent the stop
            interrupted = True
            time.sleep(0.1)
        summary = pub.summary()
        rejected_error = pub.latest().last_error
    if not segments:
        return Exit.OK
    print(summary.format(), flush=True)
    if summary.setpoints == 0:
        raise CliError(f"no joint setpoints came back on {protocol.joints(ns)}", Exit.UNREACHABLE)
    if summary.fell:
        raise CliError(f"the robot fell ({summary.fell}): it stands still, damped, until `wbik walk --resume`",
                       Exit.NOT_MET)
    if interrupted:
        print("wbik walk: interrupted: the robot was sent a stop", file=sys.stderr, flush=True)
        return Exit.INTERRUPTED
    if summary.rejected:
        raise CliError(f"the service rejected {summary.rejected} of the commands: {rejected_error}", Exit.USAGE)
    if moves(segments) and summary.distance < 0.01 and summary.turned < 0.01:
        raise CliError("the robot never moved: no command reached the walking loop (an access policy that drops "
                       "this user's commands? `wbik serve --acl-audit FILE` shows refusals)", Exit.NOT_MET)
    return Exit.OK


def _mode_name(state: stream_pb2.RobotState) -> str:
    return stream_pb2.LoopMode.Name(state.mode).removeprefix("LOOP_MODE_").lower()


def add_parser(sub) -> None:
    from wbik_client.cli_support import session_args

    p = sub.add_parser("walk", help="send a scripted base-command sequence to the walking stream, with a progress bar")
    p.add_argument("script", nargs="?",
                   help="JSON script (default: the 20 s reference walk, or one segment from the flags)")
    p.add_argument("--robot", default="go1")
    p.add_argument("--namespace", help="wbik/<namespace>/... (default: the robot name)")
    p.add_argument("--vx", type=float, help="forward speed (m/s) of a one-segment script")
    p.add_argument("--vy", type=float, help="sideways speed (m/s)")
    p.add_argument("--wz", type=float, help="yaw rate (rad/s)")
    p.add_argument("--height", type=float, help="base height above the terrain (m)")
    p.add_argument("--duration", type=float, help="seconds of the one-segment script (default 5)")
    p.add_argument("--gait", help="trot, walk, pace, bound or stand")
    p.add_argument("--rate", type=float, default=50.0, help="commands per second (default 50)")
    p.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the stream's state (default 5)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when a terminal)")
    p.add_argument("--resume", action="store_true",
                   help="after a fall: send the explicit resume (BaseCommand.resume) first, then walk the script if "
                        "one is given")
    session_args(p)
    p.set_defaults(func=cmd_walk, script=None)
