"""``wbik ros2``: a ROS 2 node for one wbik namespace (:mod:`wbik.ros2.node`).

::

    wbik ros2                                  # the service of go1 at tcp/127.0.0.1:7447, node /wbik
    wbik ros2 --namespace go1-007 --ros-args -r __ns:=/go1_007 -r cmd_vel:=/teleop/cmd_vel

Everything after ``--ros-args`` goes to ROS 2 (remappings, node name, log level). Discovery: where neither
``ROS_AUTOMATIC_DISCOVERY_RANGE`` nor ``ROS_LOCALHOST_ONLY`` is set, the node discovers on this machine only
(``LOCALHOST``), as ``wbik serve`` listens on 127.0.0.1 only; ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` reaches
other machines. ``ROS_DOMAIN_ID`` and ``RMW_IMPLEMENTATION`` are ROS 2's own.

Exit codes (those of every ``wbik`` command): 0 stopped (Ctrl-C, SIGTERM); 1 a callback of the node failed
(its traceback is logged); 2 a bad flag, ROS argument or file; 3 no router reachable, or no service answers on
``wbik/<ns>/info`` within ``--wait``; 4 rclpy (ROS 2) is not importable here.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import sys
import tempfile
import threading
import time

from wbik_client.cli_support import CliError, Exit, first_line, session_args

ROS2_EXTRA = "pip install 'wbik[ros2]' (the ROS 2 Jazzy wheels for Python 3.11), or `make ros2` in the repository"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "ros2",
        help="a ROS 2 node for one wbik namespace: cmd_vel, joint_states, imu in; joint_commands, odom, "
             "robot_description out",
        description="Present one wbik namespace to a ROS 2 graph (see the README's ROS 2 section). Everything after "
                    "--ros-args goes to ROS 2. Exit codes: 0 stopped, 1 a callback failed, 2 bad argument, 3 no router "
                    "or no service, 4 no rclpy.",
    )
    p.add_argument("--robot", default="go1", help="robot name (default go1); the namespace defaults to it")
    p.add_argument("--namespace", help="the service's namespace, wbik/<namespace>/... (default: the robot name)")
    p.add_argument("--odom-rate", type=float, default=50.0,
                   help="odom (and /tf) messages per second (default 50; 0: every RobotState, the stream's rate)")
    p.add_argument("--twist-stamped", action="store_true", help="cmd_vel is geometry_msgs/TwistStamped, not Twist")
    p.add_argument("--publish-joint-states", action="store_true",
                   help="publish the setpoints on joint_states too (a graph without a robot driver, e.g. with wbik "
                        "sim); joint_states is then not read")
    p.add_argument("--imu-timeout", type=float, default=0.1,
                   help="seconds after which an Imu is left out of the measurement (default 0.1)")
    p.add_argument("--urdf", metavar="FILE",
                   help="the URDF to publish on robot_description (default: the file the service loaded, when this "
                        "machine can read it)")
    p.add_argument("--wait", type=float, default=30.0,
                   help="seconds to wait for the service's wbik/<ns>/info before giving up (default 30)")
    session_args(p)
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                   help="ROS 2 arguments, to the end of the line (-r remappings, -p parameters, --log-level)")
    p.set_defaults(func=cmd_ros2)


def import_rclpy():
    """rclpy, or CliError (NOT_INSTALLED) in one line saying what to install."""
    try:
        import rclpy
    except ImportError as exc:
        why = f"no module {exc.name!r}" if isinstance(exc, ModuleNotFoundError) and exc.name else first_line(exc)
        raise CliError(f"`wbik ros2` needs ROS 2's rclpy, which is not importable here ({why}): {ROS2_EXTRA}",
                       Exit.NOT_INSTALLED) from None
    return rclpy


def make_executor(context):
    """rclpy's EventsExecutor where this rclpy has it (Jazzy's 7.1 does, as experimental): its wait and
    dispatch are C++, several times the messages per second of the SingleThreadedExecutor, which
    runs them in Python and, on a loaded machine, let the robot's joint_states and imu at 250 Hz
    overflow their queues. Else the SingleThreadedExecutor."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def default_discovery(environ=os.environ) -> str:
    """Set ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` where the user chose no range; return the range in force."""
    if "ROS_AUTOMATIC_DISCOVERY_RANGE" not in environ and "ROS_LOCALHOST_ONLY" not in environ:
        environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if "ROS_AUTOMATIC_DISCOVERY_RANGE" in environ:
        return environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    return "LOCALHOST (ROS_LOCALHOST_ONLY)" if environ.get("ROS_LOCALHOST_ONLY") == "1" else "SUBNET"


def fetch_info(session, ns: str, wait_s: float):
    """The service's RobotInfo from ``wbik/<ns>/info``, asked again every second for ``wait_s``; None if none."""
    from wbik.v1 import info_pb2

    from wbik_client import protocol as keyexprs

    deadline = time.monotonic() + wait_s
    while True:
        for reply in session.get(keyexprs.info(ns), timeout=min(1.0, max(wait_s, 0.1))):
            if reply.ok is not None:
                return info_pb2.RobotInfo.FromString(reply.ok.payload.to_bytes())
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.2)


def read_urdf(args, info) -> tuple[str | None, str]:
    """(URDF text or None, where it came from or why there is none)."""
    path = args.urdf or info.urdf
    if not path:
        return None, "the service names no URDF file (give --urdf FILE)"
    try:
        with open(path) as f:
            return f.read(), path
    except OSError as exc:
        if args.urdf:
            raise CliError(f"--urdf {args.urdf}: {exc.strerror}") from None
        return None, f"cannot read the service's URDF {path} here ({exc.strerror}; give --urdf FILE)"


@contextlib.contextmanager
def _stderr_of_c():
    """What the C libraries (rcl) write on file descriptor 2 meanwhile, kept: rcl logs its own line for an
    argument it refuses, and the command says it once, in its own words. Yields a callable returning it."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        text = ""
        try:
            yield lambda: text
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")


def _rcl_reason(exc: BaseException) -> str:
    """rcl's message without its source locations: ``Couldn't parse remap rule: '-r x'``."""
    text = first_line(exc).removeprefix("failed to initialize rcl: ")
    return re.split(r"\. Error: |, at /", text)[0]


def cmd_ros2(args) -> int:
    import math

    from wbik_client import protocol as keyexprs
    from wbik_client.cli_support import open_session

    try:
        ns = keyexprs.check_robot_name(args.namespace or args.robot)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if not (math.isfinite(args.wait) and args.wait > 0):
        raise CliError(f"--wait must be a positive number of seconds, got {args.wait:g}")
    from .options import BridgeOptions

    try:
        options = BridgeOptions(odom_rate=args.odom_rate, twist_stamped=args.twist_stamped,
                                publish_joint_states=args.publish_joint_states, imu_timeout=args.imu_timeout)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.urdf and not os.path.isfile(args.urdf):
        raise CliError(f"--urdf {args.urdf!r} does not exist")
    discovery = default_discovery()
    rclpy = import_rclpy()
    from rclpy.signals import SignalHandlerOptions

    from .node import RosBridge
    from .topics import NODE_NAME

    ros_argv = ["wbik", "--ros-args", *args.ros_args] if args.ros_args else ["wbik"]
    context = rclpy.Context()
    with _stderr_of_c() as said:
        try:
            rclpy.init(args=ros_argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
            failure = None
        except Exception as exc:  # rclpy's RCLError for a malformed --ros-args
            failure = exc
    if failure is not None:
        given = " ".join(args.ros_args or [])
        raise CliError(f"ROS 2 refused the arguments {given!r}: {_rcl_reason(failure)}") from None
    if said():
        print(said(), end="", file=sys.stderr, flush=True)
    session = None
    node = bridge = None
    try:
        session = open_session(args)
        info = fetch_info(session, ns, args.wait)
        if info is None:
            raise CliError(f"no wbik service answers on {keyexprs.info(ns)} (waited {args.wait:g} s); is `wbik serve "
                           f"--robot {args.robot}` running there?", Exit.UNREACHABLE)
        urdf, urdf_from = read_urdf(args, info)
        try:
            node = rclpy.create_node(NODE_NAME, context=context)
        except Exception as exc:
            raise CliError(f"ROS 2 could not create the node: {first_line(exc)}") from None
        bridge = RosBridge(node, session, ns, info, urdf, options)
        executor = make_executor(context)
        executor.add_node(node)
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        tf = "odom → base on /tf" if bridge.pub_tf is not None else "no /tf (tf2_msgs is not installed)"
        described = f"robot_description from {urdf_from}" if urdf is not None else f"no robot_description: {urdf_from}"
        domain = os.environ.get("ROS_DOMAIN_ID", "0")
        print(f"wbik ros2: node {node.get_fully_qualified_name()} (ROS_DOMAIN_ID {domain}, "
              f"{rclpy.get_rmw_implementation_identifier()}, discovery {discovery}) ↔ wbik/{ns} "
              f"({info.robot}, {len(info.joints)} joints, feet {', '.join(bridge.feet)}); {described}; {tf}",
              flush=True)
        while not stop.is_set() and not bridge.failed.is_set():
            executor.spin_once(timeout_sec=0.1)
        if bridge.failed.is_set():
            print(f"wbik ros2: stopped: a callback failed ({type(bridge.error).__name__}: {bridge.error}); its "
                  "traceback is in the log above", flush=True)
            return int(Exit.NOT_MET)
        refused = sum(c.refused for c in bridge.counts.values())
        print(f"wbik ros2: stopped; {bridge.setpoints_forwarded} setpoints and {bridge.odom_published} odom published, "
              f"{sum(c.forwarded for c in bridge.counts.values())} ROS messages forwarded, {refused} refused",
              flush=True)
        return int(Exit.OK)
    finally:
        if bridge is not None:
            bridge.close()
        if node is not None:
            node.destroy_node()
        try:
            rclpy.shutdown(context=context)
        except Exception:  # already shut down
            pass
        if session is not None:
            session.close()
