"""The ``wbik`` command-line tool.

The client's own commands (``solve``, ``feet``, ``info``) need eclipse-zenoh and protobuf only. The
others (``serve``, ``demo``, ``walk``, ``teleop``, ``view``, ``plot``, ``replay``, ``log`` from
``wbik.server.cli``, ``sim`` from ``wbik.sim``) need the service's part of wbik; where it is not
installed they answer in one line what is missing (exit code 4). Exit codes:
:mod:`wbik_client.cli_support`.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import math
import os
import sys

from google.protobuf import json_format

from .cli_support import (
    CliError,
    Exit,
    OneLineParser,
    first_line,
    namespace_of,
    parse_floats,
    parse_foot,
    robot_name,
    session_args,
)

# modules of wbik_client besides `solve` below, each with add_parser(subparsers)
CLIENT_COMMANDS: tuple[str, ...] = ("feet", "info")
# The commands of the service's part, each a module with add_parser(subparsers), named here so a
# client-only install can say what they need.
SERVER_COMMAND_MODULES: dict[str, str] = {name: f"wbik.server.cli.{name}" for name in ("serve", "demo", "walk",
                                                                                       "teleop", "view", "plot",
                                                                                       "replay", "log")}
SERVER_COMMAND_MODULES["sim"] = "wbik.sim.cli"
SERVER_COMMANDS: tuple[str, ...] = tuple(SERVER_COMMAND_MODULES)
SERVER_EXTRA = "pip install 'wbik[server]'"
# Commands that need neither the service's part nor only the client: `wbik ros2` needs rclpy (ROS 2) and says so
# when it runs; registering it imports nothing of ROS.
OPTIONAL_COMMAND_MODULES: dict[str, str] = {"ros2": "wbik.ros2.cli"}


# -- wbik solve ----------------------------------------------------------------------------------
def read_request(path: str):
    """A SolveRequest from a protobuf JSON file, with a request id and a client stamp."""
    from wbik.v1 import solve_pb2

    from .client import make_request

    try:
        with open(path) as f:
            text = f.read()
    except OSError as exc:
        raise CliError(f"--request {path}: {exc.strerror}") from None
    try:
        req = json_format.Parse(text, solve_pb2.SolveRequest())
    except json_format.ParseError as exc:
        raise CliError(f"--request {path} is not a SolveRequest in protobuf JSON: {first_line(exc)}") from None
    if not req.request_id:
        req.request_id = make_request().request_id
    if not req.HasField("client_stamp"):
        req.client_stamp.GetCurrentTime()
    return req


def cmd_solve(args) -> int:
    from wbik.v1 import solve_pb2

    from .client import ServiceUnavailable, WbikClient, WbikError, make_request

    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CliError(f"--timeout must be a positive number of seconds, got {args.timeout:g}")
    if args.request:
        req = read_request(args.request)
    else:
        feet = dict(parse_foot(spec) for spec in args.foot)
        base = None
        if args.base:
            vals = parse_floats(args.base, "--base", (3, 7))
            base = (vals[:3], vals[3:7] if len(vals) == 7 else [0, 0, 0, 1])
        opts = {k: v for k, v in (("method", args.method), ("backend", args.backend),
                                  ("max_iterations", args.max_iterations),
                                  ("tolerance", args.tolerance), ("restarts", args.restarts)) if v}
        req = make_request(feet, base, robot=robot_name(args.robot), **opts)
    ns = namespace_of(args)
    from .cli_support import open_session

    with open_session(args) as session, WbikClient(robot_name(args.robot), namespace=ns, session=session,
                                                   timeout=args.timeout) as client:
        try:
            reply = client.call(req)
        except ServiceUnavailable as exc:
            raise CliError(str(exc), Exit.UNREACHABLE) from None
        except WbikError as exc:
            raise CliError(str(exc), Exit.USAGE) from None
    print(json_format.MessageToJson(reply, preserving_proto_field_name=True))
    return Exit.OK if reply.status == solve_pb2.SOLVE_STATUS_CONVERGED else Exit.NOT_MET


def add_solve_parser(sub) -> None:
    s = sub.add_parser("solve", help="send one solve request and print the reply as JSON")
    s.add_argument("--robot", default="go1")
    s.add_argument("--namespace", help="the service's namespace (default: the robot name)")
    s.add_argument("--request", metavar="JSON",
                   help="a SolveRequest in protobuf JSON (see README); the target and option flags are then ignored")
    s.add_argument("--foot", action="append", default=[], metavar="FRAME=X,Y,Z",
                   help="a foot target (world frame, the centre of the foot's sphere); repeatable")
    s.add_argument("--base", metavar="X,Y,Z[,QX,QY,QZ,QW]", help="base pose target")
    s.add_argument("--method", default="",
                   help="qp (default), pinv, weighted_pinv, dls, nullspace, jacobian_transpose, "
                        "gauss_newton, newton, placo")
    s.add_argument("--backend", default="", help="QP backend of the qp method (proxqp, osqp, daqp)")
    s.add_argument("--max-iterations", type=int, default=0, help="default 100")
    s.add_argument("--tolerance", type=float, default=0.0,
                   help="residual every target must reach (m, rad; default 1e-6)")
    s.add_argument("--restarts", type=int, default=0, help="multistart: restarts while not converged (default 0)")
    s.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the reply (default 5)")
    session_args(s)
    s.set_defaults(func=cmd_solve)


# -- the service's commands ----------------------------------------------------------------------
def add_server_parsers(sub, only: str | None = None) -> None:
    """Register the service's commands (``only``: that one alone), or, where its part of wbik is not
    installed, one stub each that says so."""
    names = [only] if only is not None else list(SERVER_COMMANDS)
    try:
        server_cli = importlib.import_module("wbik.server.cli")
        server_cli.require()
        modules = [importlib.import_module(SERVER_COMMAND_MODULES[name]) for name in names]
    except ModuleNotFoundError as exc:
        missing = exc.name or str(exc)
        for name in names:
            p = sub.add_parser(name, help=f"(needs the service: {SERVER_EXTRA})", add_help=False, prefix_chars="\0")
            p.add_argument("rest", nargs=argparse.REMAINDER)
            p.set_defaults(func=_not_installed(name, missing))
        return
    for module in modules:
        module.add_parser(sub)


def _not_installed(name: str, missing: str):
    def run(args) -> int:
        raise CliError(f"`wbik {name}` needs the service's part of wbik, which is not installed here (no module "
                       f"{missing!r}): {SERVER_EXTRA}",
                       Exit.NOT_INSTALLED)
    return run


# -- the tool ------------------------------------------------------------------------------------
def command_of(argv: list[str]) -> str | None:
    """The command ``argv`` names, if it names one: the first word that is not an option of ``wbik`` itself."""
    for word in argv:
        if word in ("-v", "--verbose"):
            continue
        if word in ("solve", *CLIENT_COMMANDS, *SERVER_COMMANDS, *OPTIONAL_COMMAND_MODULES):
            return word
        return None  # --help, a mistake: every command is registered, so that argparse lists them
    return None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``wbik`` parser; given the ``argv`` it will parse, only the command they name is registered
    with its arguments (importing every command's module, the IK core and MuJoCo among them, took
    a second before `wbik solve` could send its request)."""
    p = OneLineParser(prog="wbik", description="Whole-body IK for legged robots over Zenoh")
    p.add_argument("-v", "--verbose", action="store_true")
    sub = p.add_subparsers(dest="command", required=True)
    only = command_of(argv) if argv is not None else None
    if only in (None, "solve"):
        add_solve_parser(sub)
    for name in CLIENT_COMMANDS:
        if only in (None, name):
            importlib.import_module(f"wbik_client.{name}").add_parser(sub)
    if only is None or only in SERVER_COMMANDS:
        add_server_parsers(sub, only)
    for name, module in OPTIONAL_COMMAND_MODULES.items():
        if only in (None, name):
            importlib.import_module(module).add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        args = build_parser(argv).parse_args(argv)
    except CliError as exc:  # e.g. a --config file that is not valid
        name = command_of(argv)
        print(f"wbik{f' {name}' if name else ''}: error: {exc}", file=sys.stderr)
        return int(exc.code)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return int(args.func(args))
    except CliError as exc:
        print(f"wbik {args.command}: error: {exc}", file=sys.stderr)
        return int(exc.code)
    except KeyboardInterrupt:
        return int(Exit.INTERRUPTED)
    except BrokenPipeError:  # the reader of our output went away (`wbik info | head`): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return int(Exit.OK)


if __name__ == "__main__":
    sys.exit(main())
