"""``wbik info``: a robot's frames, joints with their limits, and feet with their standing positions.

``wbik info --robot R`` reads the model here (it needs the service's part of wbik installed);
``wbik info --remote`` asks a running service on ``wbik/<ns>/info`` instead (eclipse-zenoh and
protobuf only). Both print the same RobotInfo, as text or, with ``--json``, as protobuf JSON.
"""

from __future__ import annotations

import sys
import textwrap

from google.protobuf import json_format

from wbik.v1 import info_pb2

from . import protocol
from .cli_support import CliError, Exit, namespace_of, open_session, session_args


def local_info(robot: str) -> info_pb2.RobotInfo:
    """The RobotInfo of a robot model loaded here."""
    try:
        from wbik.core import load_robot, robot_names
        from wbik.server.info import robot_info
    except ModuleNotFoundError as exc:
        raise CliError(f"reading a model here needs the service's part of wbik (no module {exc.name!r}): pip "
                       "install 'wbik[server]', or ask a running service with `wbik info --remote`",
                       Exit.NOT_INSTALLED) from None
    try:
        return robot_info(load_robot(robot))
    except KeyError:
        raise CliError(
            f"unknown robot {robot!r}: use one of {', '.join(robot_names())} or a path to a .urdf file") from None


def local_walking(robot: str) -> str:
    """The line on what the robot's walking stream follows (its gait and command envelope)."""
    from wbik.core import load_robot
    from wbik.core.walking.factory import walking_envelope

    return f"walking   {walking_envelope(load_robot(robot))}"


def remote_info(session, namespace: str, timeout: float) -> info_pb2.RobotInfo:
    """The RobotInfo a running service answers on ``wbik/<namespace>/info``."""
    key = protocol.info(namespace)
    for reply in session.get(key, timeout=timeout):
        if reply.ok is not None:
            return info_pb2.RobotInfo.FromString(reply.ok.payload.to_bytes())
    raise CliError(f"no wbik service answered on {key!r} within {timeout:g} s (is `wbik serve` running and reachable?)",
                   Exit.UNREACHABLE)


def format_info(info: info_pb2.RobotInfo) -> str:
    """The text ``wbik info`` prints."""
    lines = [f"robot     {info.robot}" + (f" (namespace {info.namespace})" if info.namespace else "")
             + (f", floating base, base frame {info.base_frame}" if info.floating_base else ", fixed base "
                                                                                            f"{info.base_frame}")
             + (f"; from {info.urdf}" if info.urdf else "")]
    if info.floating_base:
        p = info.standing_base.position
        lines.append(f"standing  base at ({p.x:+.4f}, {p.y:+.4f}, {p.z:+.4f}) m")
    lines.append("feet      frame (standing position of the foot's centre, world frame; m) and the joints of its leg")
    width = max((len(f.frame) for f in info.feet), default=5)
    for f in info.feet:
        p = f.standing_position
        lines.append(f"  {f.frame:<{width}}  ({p.x:+.4f}, {p.y:+.4f}, {p.z:+.4f})  {' '.join(f.joints)}")
    lines.append(f"joints    {len(info.joints)}, in the service's order (rad or m; velocity rad/s or m/s; effort "
                 "as the URDF gives it)")
    width = max((len(j.name) for j in info.joints), default=5)
    lines.append(f"  {'name':<{width}}  {'lower':>8} {'upper':>8} {'velocity':>9} {'effort':>8} {'standing':>9}")
    for j in info.joints:
        lines.append(f"  {j.name:<{width}}  {j.lower:+8.3f} {j.upper:+8.3f} {j.velocity:9.3g} "
                     f"{j.effort:8.3g} {j.standing:+9.3f}")
    lines.append(f"frames    {len(info.frames)}:")
    lines += textwrap.wrap(" ".join(info.frames), width=100, initial_indent="  ", subsequent_indent="  ")
    return "\n".join(lines)


def cmd_info(args) -> int:
    if args.remote:
        if not (args.timeout > 0):
            raise CliError(f"--timeout must be positive, got {args.timeout:g}")
        ns = namespace_of(args)
        with open_session(args) as session:
            info = remote_info(session, ns, args.timeout)
    else:
        info = local_info(args.robot)
    if args.json:
        print(json_format.MessageToJson(info, preserving_proto_field_name=True,
                                        always_print_fields_with_no_presence=True))
    else:
        print(format_info(info))
        if not args.remote:
            print(local_walking(args.robot))
    sys.stdout.flush()
    return Exit.OK


def add_parser(sub) -> None:
    p = sub.add_parser("info",
                       help="a robot's frames, joints with limits, feet with standing positions (here, or "
                            "from a running service)")
    p.add_argument("--robot", default="go1", help="robot name or URDF path (default go1)")
    p.add_argument("--json", action="store_true", help="print the RobotInfo as protobuf JSON")
    p.add_argument("--remote", action="store_true",
                   help="ask the running service on wbik/<namespace>/info instead of reading the model here")
    p.add_argument("--namespace", help="with --remote: the service's namespace (default: the robot name)")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="with --remote: seconds to wait for the answer (default 5)")
    session_args(p)
    p.set_defaults(func=cmd_info)
