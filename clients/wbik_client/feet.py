"""``wbik feet``: move feet of the walking robot to targets (``wbik/<ns>/cmd/feet``).

``wbik feet --foot FL_foot=0.25,0.13,0.08`` publishes a FeetCommand at ``--rate`` Hz for
``--duration`` seconds: the listed feet leave the ground and move to their targets while the robot
stands on the others. Targets are in the **world frame** (the foot's centre), as the service takes
them: after a walk the robot stands elsewhere, so ``--relative`` takes each target as an offset
DX,DY,DZ from where that foot stands under the current base instead (the base's heading frame: x
forward, y left, z up; ``--foot FL_foot=0.05,0,0.08`` lifts the front-left foot 8 cm, 5 cm ahead).

Then it publishes an empty command, which puts them back down (``--hold`` leaves them up until the
service's command timeout). It prints where each foot got to — in closed loop where the robot's
foot is (its measured joints on the estimated base), in open loop where the plan put it (forward
kinematics of the setpoints), saying which — and exits 0 when every target was reached within
``--within`` metres, 1 when one was not or the robot fell, 130 on Ctrl-C (the feet are put back
first and the positions so far printed).
"""

from __future__ import annotations

import itertools
import math
import signal
import sys
import threading
import time

from wbik.v1 import info_pb2, stream_pb2

from . import protocol
from .cli_support import CliError, Exit, namespace_of, open_session, parse_foot, session_args


def feet_command(targets: dict[str, list[float]], sequence: int) -> stream_pb2.FeetCommand:
    m = stream_pb2.FeetCommand(sequence=sequence)
    m.client_stamp.FromNanoseconds(time.time_ns())
    for frame, (x, y, z) in targets.items():
        t = m.feet.add(frame=frame)
        t.position.x, t.position.y, t.position.z = x, y, z
    return m


def yaw_of(q) -> float:
    """Yaw of a quaternion (x, y, z, w) about the world z axis."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def relative_targets(offsets: dict[str, list[float]], info: info_pb2.RobotInfo,
                     state: stream_pb2.RobotState) -> dict[str, list[float]]:
    """World targets for ``offsets`` (DX, DY, DZ in the base's heading frame) from where each foot
    stands under the current base: the standing pose's foot (``info``) carried with the planned
    base (``state.base``: its x, y and yaw), on the ground the standing feet are on."""
    stand = {f.frame: f.standing_position for f in info.feet}
    unknown = sorted(set(offsets) - set(stand))
    if unknown:
        raise CliError(f"the robot has no foot {', '.join(unknown)}: `wbik info` lists its feet")
    b0, b = info.standing_base.position, state.base.position
    yaw = yaw_of(state.base.orientation) - yaw_of(info.standing_base.orientation)
    c, s = math.cos(yaw), math.sin(yaw)
    down = [f.target.z for f in state.feet if f.contact]
    out = {}
    for frame, (dx, dy, dz) in offsets.items():
        p = stand[frame]
        ground = sum(down) / len(down) if down else p.z
        x, y = p.x - b0.x + dx, p.y - b0.y + dy
        out[frame] = [b.x + c * x - s * y, b.y + s * x + c * y, ground + dz]
    return out


def where_feet_are(state: stream_pb2.RobotState) -> tuple[dict[str, tuple[float, float, float]], str]:
    """Each foot's position and what it is: in closed loop (or fallen) the robot's foot (measured
    joints on the estimated base), in open loop the plan's (forward kinematics of the setpoints)."""
    closed = state.mode in (stream_pb2.LOOP_MODE_CLOSED, stream_pb2.LOOP_MODE_FALLEN)
    where = {}
    for f in state.feet:
        p = f.measured_position if closed else f.position
        where[f.frame] = (p.x, p.y, p.z)
    return where, ("measured: closed loop, the estimate" if closed else "planned: open loop, no measurements")


def cmd_feet(args) -> int:
    targets = dict(parse_foot(spec) for spec in args.foot)
    if not (math.isfinite(args.duration) and args.duration > 0 and math.isfinite(args.rate) and args.rate > 0):
        raise CliError("--duration and --rate must be positive")
    ns = namespace_of(args)
    lock = threading.Lock()
    seen: dict[str, stream_pb2.RobotState] = {}

    def on_state(sample) -> None:
        m = stream_pb2.RobotState.FromString(sample.payload.to_bytes())
        with lock:
            seen.setdefault("first", m)
            seen["last"] = m
            if m.mode == stream_pb2.LOOP_MODE_FALLEN:
                seen.setdefault("fell", m)

    # Ctrl-C (SIGINT) stops the robot, also where it reached us ignored (a job started with `&` by a script)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    interrupted = False
    with open_session(args) as session:
        sub = session.declare_subscriber(protocol.state(ns), on_state)
        pub = session.declare_publisher(protocol.cmd_feet(ns))
        try:
            deadline = time.monotonic() + args.wait
            while "last" not in seen and time.monotonic() < deadline:
                time.sleep(0.02)
            if "last" not in seen:
                raise CliError(f"no state on {protocol.state(ns)} within {args.wait:g} s: is `wbik serve` "
                               "running with the stream on?", Exit.UNREACHABLE)
            if args.relative:
                from .info import remote_info

                with lock:
                    now = seen["last"]
                targets = relative_targets(targets, remote_info(session, ns, args.wait), now)
                for frame, (x, y, z) in targets.items():
                    print(f"wbik feet: {frame} target ({x:+.4f}, {y:+.4f}, {z:+.4f}) m in the world frame")
            seq = itertools.count(1)
            t0 = time.monotonic()
            try:
                for k in itertools.count():
                    pub.put(feet_command(targets, next(seq)).SerializeToString())
                    if time.monotonic() - t0 >= args.duration:
                        break
                    time.sleep(max(0.0, t0 + (k + 1) / args.rate - time.monotonic()))
                time.sleep(0.1)  # the state of the last command on its way
            except KeyboardInterrupt:  # Ctrl-C: the feet go back down, and what they did so far is said
                interrupted = True
                signal.signal(signal.SIGINT, signal.SIG_IGN)
            with lock:
                first, last, fell = seen["first"], seen["last"], seen.get("fell")
            if not args.hold or interrupted:
                pub.put(feet_command({}, next(seq)).SerializeToString())
        finally:
            pub.undeclare()
            sub.undeclare()
    if last.rejected_commands > first.rejected_commands:
        raise CliError(f"the service rejected the command: {last.last_error}")
    worst = 0.0
    where, what = where_feet_are(last)
    for frame, (x, y, z) in where.items():
        if frame in targets:
            err = math.dist(targets[frame], (x, y, z))
            worst = max(worst, err)
            print(f"wbik feet: {frame} at ({x:+.4f}, {y:+.4f}, {z:+.4f}), {err * 1000:.1f} mm from its target "
                  f"({what})")
    missing = sorted(set(targets) - set(where))
    if missing:
        raise CliError(f"the robot has no foot {', '.join(missing)}: `wbik info` lists its feet")
    if fell is not None:
        raise CliError(f"the robot fell ({fell.fall_reason or 'the estimate says so'}): it stands still, damped, "
                       "until `wbik walk --resume`", Exit.NOT_MET)
    if interrupted:
        print("wbik feet: interrupted: the feet were sent back down", file=sys.stderr, flush=True)
        return Exit.INTERRUPTED
    if worst > args.within:
        hint = ("out of reach?" if args.relative else
                "targets are in the world frame: after a walk the robot stands elsewhere (--relative takes offsets "
                "from where each foot stands)")
        raise CliError(f"a foot stayed {worst * 1000:.1f} mm from its target (more than --within "
                       f"{args.within * 1000:g} mm): {hint}", Exit.NOT_MET)
    return Exit.OK


def add_parser(sub) -> None:
    p = sub.add_parser("feet", help="move feet of the walking robot to targets (cmd/feet), then put them back")
    p.add_argument("--foot", action="append", default=[], required=True, metavar="FRAME=X,Y,Z",
                   help="a foot target: the foot's centre in the world frame, or with --relative an offset "
                        "DX,DY,DZ from where it stands; repeatable")
    p.add_argument("--relative", action="store_true",
                   help="each --foot is an offset from where that foot stands under the current base (the base's "
                        "heading frame: x forward, y left, z up)")
    p.add_argument("--robot", default="go1")
    p.add_argument("--namespace", help="wbik/<namespace>/... (default: the robot name)")
    p.add_argument("--duration", type=float, default=2.0, help="seconds to hold the targets (default 2)")
    p.add_argument("--rate", type=float, default=20.0, help="commands per second while holding (default 20)")
    p.add_argument("--hold", action="store_true",
                   help="do not put the feet back at the end (the service's command timeout will)")
    p.add_argument("--within", type=float, default=0.01,
                   help="metres within which a target counts as reached (default 0.01)")
    p.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the stream's state (default 5)")
    session_args(p)
    p.set_defaults(func=cmd_feet)
