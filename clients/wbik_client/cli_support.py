"""What every ``wbik`` command shares: exit codes, the one-line error, and the session flags.

A command answers a mistake by raising :class:`CliError` with one line saying what is wrong and
what to do, and one of the exit codes below; ``wbik_client.cli.main`` prints it and exits with it.

=====  =============  ==========================================================================
code   name           meaning
=====  =============  ==========================================================================
0      OK             done: a solve converged, a walk moved the robot, a replay matched, ...
1      NOT_MET        the command ran but its outcome is not the good one: a solve that did not
                      converge, a walk that never moved the robot, replay differences, ``log info``
                      on an unfinished file, a ``wbik serve`` whose worker kept failing
2      USAGE          a mistake in the command or its input: a bad flag or value, a missing or
                      malformed file, an unknown robot, a port in use, an error reply (ErrorReply)
3      UNREACHABLE    nothing answered, or nothing to work on: no router reachable, no service on
                      the key expression, no walking-stream state or setpoints, nothing to plot or
                      replay in a log
4      NOT_INSTALLED  the command needs the service's part of wbik (``pip install 'wbik[server]'``), or for
                      ``wbik ros2`` ROS 2's rclpy (``pip install 'wbik[ros2]'``)
5      DISPLACED      ``wbik serve`` stopped because another one took its robot over (``--take-over``)
130    INTERRUPTED    Ctrl-C (SIGINT): ``walk`` and ``feet`` first send their stop and print what
                      the robot did so far
=====  =============  ==========================================================================
"""

from __future__ import annotations

import argparse
import enum
import math
import re
from pathlib import Path
from typing import NoReturn

import zenoh

from . import protocol


class Exit(enum.IntEnum):
    OK = 0
    NOT_MET = 1
    USAGE = 2
    UNREACHABLE = 3
    NOT_INSTALLED = 4
    DISPLACED = 5
    INTERRUPTED = 130


def exit_codes_help(meanings: dict[Exit, str]) -> str:
    """The ``exit codes:`` section of a command's ``--help``: its own words for the codes of the one
    table above (a command names only the codes it uses)."""
    return "exit codes:\n" + "\n".join(f"  {int(code)}  {text}" for code, text in sorted(meanings.items()))


class CliError(Exception):
    """A mistake or a failure a user can act on: one line, one exit code."""

    def __init__(self, message: str, code: Exit = Exit.USAGE):
        super().__init__(message)
        self.code = Exit(code)


# -- values on the command line ------------------------------------------------------------------
def parse_floats(text: str, what: str, sizes: tuple[int, ...]) -> list[float]:
    """Comma-separated finite numbers, as many as one of ``sizes``; CliError naming ``what`` otherwise."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise CliError(f"{what}: {text!r} is not a list of numbers separated by commas") from None
    if len(vals) not in sizes:
        raise CliError(f"{what}: expected {' or '.join(map(str, sizes))} numbers, got {len(vals)} in {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise CliError(f"{what}: {text!r} holds a NaN or an infinity")
    return vals


def parse_foot(spec: str) -> tuple[str, list[float]]:
    """``FRAME=X,Y,Z`` → (frame, [x, y, z])."""
    frame, sep, xyz = spec.partition("=")
    if not sep or not frame:
        raise CliError(f"--foot {spec!r}: expected FRAME=X,Y,Z, e.g. --foot FL_foot=0.19,0.13,0 (`wbik info` "
                       "lists a robot's feet)")
    return frame, parse_floats(xyz, f"--foot {frame}", (3,))



def robot_name(robot: str) -> str:
    """The name a service gives ``robot``: a model's name as it is, a URDF path's ``<robot name=...>``
    (read here without loading the model, as `wbik serve --robot PATH` names it; the file's stem
    when the URDF has none). CliError for a URDF that is missing or not XML."""
    if not robot.endswith(".urdf"):
        return robot
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(robot).getroot()
    except OSError as exc:
        raise CliError(f"--robot {robot}: {exc.strerror or exc}") from None
    except ET.ParseError as exc:
        raise CliError(f"--robot {robot} is not a URDF (XML): {exc}") from None
    return root.get("name") or Path(robot).stem


def namespace_of(args) -> str:
    """``wbik/<namespace>/...`` of the service a command talks to: ``--namespace``, else the name of
    ``--robot`` (a model, or a URDF path's robot name, as `wbik serve` takes it). CliError when it
    is not a valid key-expression chunk."""
    try:
        return protocol.check_robot_name(args.namespace or robot_name(args.robot))
    except ValueError as exc:
        raise CliError(f"{exc}: give --namespace" if not args.namespace else f"--namespace: {exc}") from None


# -- the session flags of every client command ---------------------------------------------------
class OneLineParser(argparse.ArgumentParser):
    """argparse answering a mistake in one line, exit 2 (Exit.USAGE); the usage block is --help's.
    The commands' parsers are of this class too: add_subparsers makes them of the parent's."""

    def error(self, message: str) -> NoReturn:
        self.exit(int(Exit.USAGE), f"{self.prog}: error: {message} (`{self.prog} --help` lists the options)\n")


def session_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh session")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"router to connect to (default {protocol.DEFAULT_ENDPOINT}); repeatable")
    g.add_argument("--zenoh-config", metavar="FILE",
                   help="a Zenoh json5 config file; the flags of this group override it")
    g.add_argument("--user", help="user name to present to a secured router (needs --password-file)")
    g.add_argument("--password-file", metavar="FILE", help="file holding the password of --user")
    g.add_argument("--tls-ca", metavar="PEM", help="CA certificate to verify a tls/... router with")
    g.add_argument("--tls-cert", metavar="PEM", help="this client's certificate, for a router that demands one (mTLS)")
    g.add_argument("--tls-key", metavar="PEM", help="private key of --tls-cert")


def _readable(path: str | None, what: str) -> None:
    if path is not None and not Path(path).is_file():
        raise CliError(f"{what} {path!r} does not exist")


def session_config(args) -> zenoh.Config:
    """The client session config the flags of :func:`session_args` describe."""
    for path, what in ((args.zenoh_config, "--zenoh-config file"),
                       (args.password_file, "--password-file"), (args.tls_ca, "--tls-ca file"),
                       (args.tls_cert, "--tls-cert file"), (args.tls_key, "--tls-key file")):
        _readable(path, what)
    if bool(args.user) != bool(args.password_file):
        raise CliError("--user and --password-file go together: give both or neither")
    password = Path(args.password_file).read_text().strip("\n") if args.password_file else None
    try:
        return protocol.client_config(args.connect or None, args.zenoh_config, user=args.user, password=password,
                                      tls_ca=args.tls_ca, tls_cert=args.tls_cert, tls_key=args.tls_key)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    except zenoh.ZError as exc:
        raise CliError(f"the Zenoh configuration is not valid: {first_line(exc)}") from None


def open_session(args) -> zenoh.Session:
    """A session to the router the flags name; CliError (UNREACHABLE) when none can be reached."""
    conf = session_config(args)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        if args.connect:
            where = ", ".join(args.connect)
        else:
            where = f"the routers in {args.zenoh_config}" if args.zenoh_config else protocol.DEFAULT_ENDPOINT
        raise CliError(f"no Zenoh router reachable at {where} ({first_line(exc)}); is `wbik serve` running? (--connect "
                       "ENDPOINT points elsewhere)",
                       Exit.UNREACHABLE) from None


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message, without the source locations Zenoh's errors carry
    (`` at /…/file.rs:61.``)."""
    text = _RUST_LOCATION.sub("", str(exc)).strip().splitlines()
    return text[0].strip() if text else type(exc).__name__


_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?")
