"""``wbik serve``: run the service (embedded Zenoh router by default), and every flag it takes.

The service runs as processes under a :class:`~wbik.server.supervisor.Supervisor`: the log writer,
the solve worker (which holds the embedded router) and the walking-stream worker; a worker that
dies is restarted with back-off (``--max-restarts``), or the service stops with exit code 1.

The flags come in groups: the service itself, the log, the walking stream, security, Zenoh. Each
group turns into :class:`~wbik.server.app.AppOptions` fields in one function next to its flags.

``--config FILE.toml`` gives any of them in a file, one key per flag (its long name, without the
dashes; ``-`` or ``_`` between words); flags on the command line override it::

    robot = "go1"
    listen = ["tcp/127.0.0.1:7447"]
    log-dir = "logs"
    rate = 500
    terrain = "bumps"
    no-log-visuals = true
"""

from __future__ import annotations

import argparse
import difflib
import signal
import threading
import tomllib
from pathlib import Path
from typing import Any

from wbik.core import kernel
from wbik.server import cpu_latency
from wbik.server.security import AccessPolicy, SecurityOptions, TlsOptions, enable_acl_audit

from wbik_client.cli_support import CliError, Exit, OneLineParser, first_line


# -- the service ---------------------------------------------------------------------------------
def service_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="go1", help="robot name or URDF path (default go1)")
    p.add_argument("--namespace", help="key-expression namespace wbik/<namespace>/... (default: the robot name)")
    p.add_argument("--log-dir", default="logs", help="where logs/<start time>.mcap goes (default logs)")
    p.add_argument("--log", help="explicit MCAP path")
    p.add_argument("--no-log", action="store_true", help="do not write an MCAP log")
    p.add_argument("--busy-poll-us", type=float, default=None, metavar="US",
                   help="after each reply the solve worker polls for the next request this long before it sleeps "
                        "(default 1000; 0: off, least CPU; see README, Performance)")


def supervision_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--take-over", action="store_true",
                   help="another wbik service is live on this namespace: make it stop (it exits with code 5) and serve "
                        "in its place; without this flag wbik serve refuses to start (exit 2): one owner per robot")
    p.add_argument("--max-restarts", type=int, default=5, metavar="N",
                   help="restart a failed worker process (solve, stream) at most N times a minute before stopping the "
                        "service with exit code 1 (default 5; 0: stop at the first failure)")


def placement_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("placement (Linux; see README, Real-time placement)")
    g.add_argument("--solve-cpus", metavar="LIST",
                   help="run the solve worker (and its Zenoh router) only on these CPUs, e.g. 0 or 0,2 or 0-1")
    g.add_argument("--stream-cpus", metavar="LIST", help="run the walking stream's worker only on these CPUs")
    g.add_argument("--stream-priority", type=int, default=0, metavar="N",
                   help="give the walking loop's thread the real-time policy SCHED_FIFO at priority N (1-99; needs "
                        "root or CAP_SYS_NICE; default 0: the normal policy)")
    g.add_argument("--solve-priority", type=int, default=0, metavar="N",
                   help="the same for the thread that serves solve requests")
    g.add_argument("--cpu-latency-us", type=int, default=None, metavar="US",
                   help="while a worker is busy (and 2 s after), ask that no CPU take longer than US to wake up "
                        "(/dev/cpu_dma_latency; needs root; default 0 where it may be asked, else none)")
    g.add_argument("--no-cpu-latency", action="store_true",
                   help="ask no CPU wake-up latency: idle CPUs may sleep between ticks and requests (less power)")


def placement_options(args) -> dict[str, Any]:
    """AppOptions' worker placements from the flags of :func:`placement_args` (CliError for a bad one)."""
    from wbik.server.placement import Placement, parse_cpus

    out = {}
    for role in ("solve", "stream"):
        text, priority = getattr(args, f"{role}_cpus"), getattr(args, f"{role}_priority")
        try:
            cpus = parse_cpus(text) if text is not None else None
        except ValueError as exc:
            raise CliError(f"--{role}-cpus {text}: {exc}") from None
        try:
            out[f"{role}_placement"] = Placement(cpus, priority)
        except ValueError as exc:
            raise CliError(f"--{role}-priority: {exc}") from None
    return out


def cpu_latency_option(args) -> tuple[int | None, str | None]:
    """AppOptions.cpu_latency_us from the flags, and a notice line when the default cannot be had."""
    if args.no_cpu_latency:
        if args.cpu_latency_us is not None:
            raise CliError("--cpu-latency-us and --no-cpu-latency: give one of them")
        return None, None
    try:
        limit = cpu_latency.check_limit(args.cpu_latency_us if args.cpu_latency_us is not None else 0)
    except ValueError as exc:
        raise CliError(f"--cpu-latency-us: {exc}") from None
    why = cpu_latency.unavailable()
    if why is None:
        return limit, None
    if args.cpu_latency_us is not None:
        raise CliError(f"--cpu-latency-us {limit}: cannot be asked here ({why}; needs root)", code=Exit.NOT_MET)
    return None, (f"wbik: note: idle CPUs may sleep between ticks and requests ({why}): as root, wbik serve keeps "
                  "them awake while busy (--no-cpu-latency silences this)")


def busy_poll_options(args) -> dict[str, Any]:
    return {} if args.busy_poll_us is None else {"busy_poll_s": max(0.0, args.busy_poll_us) * 1e-6}


# -- the log -------------------------------------------------------------------------------------
def parse_size(text: str) -> int:
    """A byte count: ``512M``, ``2G``, ``64k``, ``1000``."""
    text = text.strip().upper().removesuffix("B")
    mult = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(text[-1:], 1)
    return int(float(text[:-1] if text[-1:] in "KMG" else text) * mult)


def log_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("log")
    g.add_argument("--log-flush", type=float, default=0.1, metavar="SECONDS",
                   help="chunk flush cadence: the most a crash can lose (default 0.1)")
    g.add_argument("--log-max-size", type=parse_size, metavar="SIZE",
                   help="rotate to a new file at this size, e.g. 512M")
    g.add_argument("--log-max-duration", type=float, default=3600.0, metavar="SECONDS",
                   help="rotate to a new file after this many seconds (default 3600; 0: never). A file's "
                        "index is held in memory until the file is finished, ~40 MiB an hour at 1 kHz")
    g.add_argument("--log-queue", type=int, default=65536, metavar="N",
                   help="writer queue length; beyond it messages are dropped and counted (default 65536)")
    g.add_argument("--no-log-visuals", action="store_true",
                   help="do not add the Foxglove channels (/tf, /joint_states, targets, scene, /robot_description)")
    g.add_argument("--log-visual-rate", type=float, default=10.0, metavar="HZ",
                   help="at most this many visual updates per second of log time (default 10; 0: every reply)")
    g.add_argument("--log-walk-visual-rate", type=float, default=50.0, metavar="HZ",
                   help="the walking stream's /tf and /joint_states (plan and measured robot): updates per second "
                        "of log time (default 50; 0: every tick)")
    g.add_argument("--no-log-recover", action="store_true",
                   help="do not recover unfinished logs found in --log-dir at start")
    g.add_argument("--log-in-process", action="store_true",
                   help="write the log on a thread of the service's process instead of a writer process of its own")
    g.add_argument("--log-nice", type=int, default=0, metavar="N",
                   help="nice value of the writer process; a positive one makes it yield the CPUs to the service (a "
                        "lower round-trip p99, a higher p50; default 0)")


def _rate(value: float, flag: str) -> float:
    """A rate in Hz: finite and >= 0, or CliError."""
    if not (value == value and 0 <= value < float("inf")):
        raise CliError(f"{flag} must be a rate >= 0 Hz (0: every message), got {value!r}")
    return value


def _positive(value: float | None, flag: str, what: str, zero: str = "") -> float | None:
    """``value`` finite and > 0 (>= 0 when ``zero`` says what 0 means), or CliError; None stays None."""
    if value is None or (value == value and (0 < value or (zero and value == 0)) and value < float("inf")):
        return value
    raise CliError(f"{flag} must be {what} {'>= 0' if zero else '> 0'}{f' ({zero})' if zero else ''}, got {value!r}")


def log_options(args) -> dict[str, Any]:
    """AppOptions fields from the flags of :func:`log_args` (CliError for a value the writer would refuse:
    checked here, before its process starts, even with --no-log)."""
    _positive(args.log_flush, "--log-flush", "a time in seconds")
    _positive(args.log_max_size, "--log-max-size", "a size")
    _positive(args.log_max_duration, "--log-max-duration", "a time in seconds", zero="0: never rotate")
    _positive(args.log_queue, "--log-queue", "a message count")
    return {
        "flush_interval": args.log_flush,
        "log_max_bytes": args.log_max_size,
        "log_max_duration": args.log_max_duration or None,  # 0: one file, however long
        "log_queue_size": args.log_queue,
        "log_visuals": not args.no_log_visuals,
        "log_visual_rate": _rate(args.log_visual_rate, "--log-visual-rate"),
        "log_walk_visual_rate": _rate(args.log_walk_visual_rate, "--log-walk-visual-rate"),
        "log_recover": not args.no_log_recover,
        "log_process": False if args.log_in_process else None,
        "log_nice": args.log_nice,
    }


# -- the walking stream --------------------------------------------------------------------------
def stream_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("walking stream")
    g.add_argument("--no-stream", action="store_true",
                   help="do not run the walking control loop (solve queryable only)")
    g.add_argument("--rate", type=float, default=500.0, help="control ticks per second (default 500)")
    g.add_argument("--cmd-timeout", type=float, default=0.5,
                   help="seconds without a base command before decelerating and standing (default 0.5)")
    g.add_argument("--gait", default="trot", help="walking gait: trot, walk, pace, bound (default trot)")
    g.add_argument("--apex", type=float, default=None,
                   help="swing apex above the higher end of a step (m; default: the robot's own, 0.06 for anymal_c, "
                        "else 0.08)")
    g.add_argument("--stride", type=float, default=None, help="stride duration (s; default: the gait's own, trot 0.5)")
    g.add_argument("--measurement-timeout", type=float, default=0.05, metavar="S",
                   help="a measurement on wbik/<ns>/measured older than this is stale: the loop runs open until a "
                        "fresh one (default 0.05)")
    g.add_argument("--measurement-latency", type=float, default=0.0, metavar="S",
                   help="the least time a measurement takes from the robot's sampling to the service, if known "
                        "(its clock cannot show it): the estimate is propagated over it too (default 0)")
    g.add_argument("--idle-rate", type=float, default=5.0, metavar="HZ",
                   help="ticks per second while nobody subscribes to joints/state and no command is in force (default "
                        "5; 0: always the full rate)")
    g.add_argument("--terrain", default="flat",
                   help="flat, flat:Z, slope:GX[,GY], stairs:RISE,RUN[,START], bumps[:AMPLITUDE], "
                        "heightfield:IMAGE[,RES,MAX_HEIGHT]")
    g.add_argument("--lockstep", action="store_true",
                   help="for a simulator (wbik sim --lockstep): each tick waits for the measurement answering the "
                        "previous setpoints, so a run is the same run bit for bit; never with a real robot")


def stream_options(args) -> dict[str, Any]:
    """AppOptions fields from the flags of :func:`stream_args`."""
    from wbik.core.walking import terrain_from_spec
    from wbik.server.stream import StreamOptions

    if getattr(args, "no_stream", False):
        return {}
    terrain_from_spec(args.terrain)  # fail early on a bad spec
    opts = StreamOptions(rate=args.rate, cmd_timeout=args.cmd_timeout, gait=args.gait, terrain=args.terrain,
                         apex_height=args.apex, stride_duration=args.stride, idle_rate=args.idle_rate,
                         measurement_timeout=args.measurement_timeout, measurement_latency=args.measurement_latency,
                         lockstep=args.lockstep)
    opts.validate()
    return {"stream": opts}


# -- security ------------------------------------------------------------------------------------
def security_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("security (see README: Safety and security)")
    g.add_argument("--tls-ca", metavar="PEM",
                   help="CA certificate that signed the peers' certificates (enables TLS checks)")
    g.add_argument("--tls-cert", metavar="PEM", help="this node's TLS certificate (listen on tls/... endpoints)")
    g.add_argument("--tls-key", metavar="PEM", help="private key of --tls-cert")
    g.add_argument("--mtls", action="store_true", help="require client certificates signed by --tls-ca")
    g.add_argument("--users", metavar="FILE", help="user:password dictionary: every session must authenticate")
    g.add_argument("--access", metavar="JSON",
                   help='access policy {"commanders": [...], "observers": [...], "services": [...]} (needs --users)')
    g.add_argument("--user", help="user name this service presents when it joins a secured router")
    g.add_argument("--password-file", metavar="FILE", help="file holding the password of --user")
    g.add_argument("--acl-audit", metavar="FILE",
                   help="append Zenoh's access-control refusals (and its warnings and errors) to FILE; what it allows "
                        "is not written")
    g.add_argument("--workspace", metavar="JSON",
                   help="per-foot workspace boxes; targets outside are refused (OUTSIDE_WORKSPACE)")


def security_options(args) -> tuple[SecurityOptions | None, dict[str, Any]]:
    """(SecurityOptions for ZenohOptions.security or None, extra AppOptions fields)."""
    extra = {"workspace": args.workspace} if getattr(args, "workspace", None) else {}
    if getattr(args, "acl_audit", None):
        enable_acl_audit(args.acl_audit)
    tls = None
    if args.tls_ca or args.tls_cert:
        if not args.tls_ca:
            raise CliError("--tls-cert needs --tls-ca")
        tls = TlsOptions(ca=args.tls_ca, cert=args.tls_cert, key=args.tls_key, mtls=args.mtls)
    password = None
    if args.user:
        if not args.password_file:
            raise CliError("--user needs --password-file")
        password = _read(args.password_file, "--password-file").strip("\n")
    try:
        access = AccessPolicy.load(args.access) if args.access else None
        if not (tls or args.user or args.users or access):
            return None, extra
        sec = SecurityOptions(tls=tls, user=args.user, password=password, users_file=args.users, access=access)
        sec.validate()
    except OSError as exc:
        raise CliError(f"--access {args.access}: {exc.strerror}") from None
    except ValueError as exc:  # a malformed policy (JSON or its keys), a missing certificate or users file
        raise CliError(str(exc)) from None
    return sec, extra


def _read(path: str, flag: str) -> str:
    try:
        return Path(path).read_text()
    except OSError as exc:
        raise CliError(f"{flag} {path}: {exc.strerror}") from None


# -- zenoh ---------------------------------------------------------------------------------------
def zenoh_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint of the embedded router (default tcp/127.0.0.1:7447); repeatable")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="join an existing router instead of embedding one (sets --mode peer unless given); repeatable")
    g.add_argument("--mode", choices=["router", "peer", "client"],
                   help="Zenoh mode (default router, or peer with --connect)")
    g.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh json5 config file; the flags above override it")


# -- the config file -----------------------------------------------------------------------------
class ConfigFileParser(OneLineParser):
    """An argument parser whose ``--config FILE.toml`` supplies defaults: the file's values replace
    the flags' defaults before the command line is parsed, so flags given there override it."""

    def parse_known_args(self, args=None, namespace=None):
        args = list(args) if args is not None else []
        path = _config_path(args)
        if path is not None:
            self.set_defaults(**config_defaults(self, path))
        return super().parse_known_args(args, namespace)


def _config_path(args: list[str]) -> str | None:
    for k, a in enumerate(args):
        if a == "--config":
            if k + 1 >= len(args):
                raise CliError("--config needs a FILE.toml")
            return args[k + 1]
        if a.startswith("--config="):
            return a.split("=", 1)[1]
    return None


def config_defaults(parser: argparse.ArgumentParser, path: str) -> dict[str, Any]:
    """The parser's destinations and values a TOML file sets, checked and converted like the flags."""
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as exc:
        raise CliError(f"--config {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CliError(f"--config {path} is not valid TOML: {exc}") from None
    # argparse has no public list of a parser's actions; _actions is the one it keeps.
    actions = {a.dest: a for a in parser._actions if a.option_strings and a.dest not in ("help", "config")}
    out: dict[str, Any] = {}
    for key, value in doc.items():
        dest = key.replace("-", "_")
        action = actions.get(dest)
        if action is None:
            near = difflib.get_close_matches(dest, list(actions), n=1)
            hint = f" (did you mean {near[0].replace('_', '-')!r}?)" if near else ""
            raise CliError(f"--config {path}: {key!r} is not a flag of `wbik serve`{hint}")
        out[dest] = _config_value(action, value, f"--config {path}: {key}")
    return out


def _config_value(action, value: Any, where: str) -> Any:
    """``value`` from the TOML file as the flag of ``action`` would have given it."""
    if action.nargs == 0 and isinstance(action.const, bool):  # --no-log, --mtls, ...: store_true (or store_false)
        if not isinstance(value, bool):
            raise CliError(f"{where} must be true or false")
        return value if action.const else not value
    if isinstance(action.default, list):  # --listen, --connect: repeatable
        return [_config_value(_Item(action), v, where) for v in (value if isinstance(value, list) else [value])]
    if isinstance(value, (dict, list, bool)):
        raise CliError(f"{where} must be a single number or string")
    convert = action.type or str
    out = None
    for given in (value, str(value)):
        try:
            out = convert(given)
            break
        except (AttributeError, TypeError, ValueError):
            continue
    if out is None:
        raise CliError(f"{where}: {value!r} is not a valid value")
    if action.choices is not None and out not in action.choices:
        raise CliError(f"{where} must be one of {', '.join(map(str, action.choices))}")
    return out


class _Item:
    """One item of a repeatable flag, converted as that flag's items are."""

    def __init__(self, action):
        self.type, self.choices, self.nargs, self.const, self.default = action.type, action.choices, None, None, None


# -- the command ---------------------------------------------------------------------------------
def describe_zenoh(zenoh_opts, routers: int) -> str:
    """Where the service listens and which routers it joined (``routers``: how many its serving
    session reached), for the start line."""
    listen = zenoh_opts.listen_endpoints()
    text = (
        f"zenoh {zenoh_opts.mode}, listening on {', '.join(listen)}"
        if listen
        else (
            f"zenoh {zenoh_opts.mode}, listening where {zenoh_opts.config_file} says"
            if zenoh_opts.config_file
            else f"zenoh {zenoh_opts.mode}, listening nowhere"
        )
    )
    if zenoh_opts.connect or zenoh_opts.mode != "router":
        where = ", ".join(zenoh_opts.connect) or f"the routers in {zenoh_opts.config_file}"
        text += (
            f"; joined {where} ({routers} router{'s' if routers != 1 else ''} reached)"
            if routers
            else f"; joining {where}: no router reached yet, retrying"
        )
    return text


def check_robot(name: str):
    """The robot ``name`` names (a model or a URDF path), or CliError."""
    from wbik.core import load_robot, robot_names

    try:
        return load_robot(name)
    except KeyError:
        raise CliError(f"unknown robot {name!r}: use one of {', '.join(robot_names())} or a path to a .urdf file "
                       "(`wbik info --robot R` describes one)") from None
    except Exception as exc:  # a URDF that does not load
        raise CliError(f"robot {name!r} does not load: {first_line(exc)}") from None


def cmd_serve(args) -> int:
    from wbik.server.app import AppOptions
    from wbik.server.placement import describe
    from wbik.server.supervisor import DISPLACED, ServiceFailed, Supervisor
    from wbik.server.zenoh_config import ZenohOptions

    from wbik_client import protocol

    robot = check_robot(args.robot)
    stream_off = ""
    if not robot.floating and not args.no_stream:  # a fixed-base arm has no base to walk
        args.no_stream = True
        stream_off = f"wbik: walking stream off: {robot.name} has a fixed base (solve queryable only)"
    if args.namespace is not None:
        try:
            protocol.check_robot_name(args.namespace)
        except ValueError as exc:
            raise CliError(f"--namespace: {exc}") from None
    if args.max_restarts < 0:
        raise CliError(f"--max-restarts must be 0 or more, got {args.max_restarts}")
    mode = args.mode or ("peer" if args.connect else "router")
    security, safety = security_options(args)
    try:
        stream = stream_options(args)
    except ValueError as exc:  # a bad --terrain spec, rate, gait, idle rate, ...
        raise CliError(str(exc)) from None
    if args.workspace:
        from wbik.server.workspace import WorkspaceBox

        try:
            WorkspaceBox.load(args.workspace)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CliError(f"--workspace {args.workspace}: {first_line(exc)}") from None
    zenoh_opts = ZenohOptions(mode=mode, listen=args.listen, connect=args.connect,
                              config_file=args.zenoh_config, security=security)
    if args.zenoh_config and not Path(args.zenoh_config).is_file():
        raise CliError(f"--zenoh-config {args.zenoh_config}: no such file")
    latency_us, latency_note = cpu_latency_option(args)
    opts = AppOptions(robot=args.robot, namespace=args.namespace, zenoh=zenoh_opts, cpu_latency_us=latency_us,
                      log_dir=None if args.no_log else args.log_dir, log_path=args.log,
                      max_restarts=args.max_restarts, take_over=args.take_over, **busy_poll_options(args),
                      **placement_options(args),
                      **log_options(args), **stream, **safety)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    sup = Supervisor(opts)
    try:
        sup.start()
    except (ServiceFailed, OSError) as exc:
        raise start_error(exc, zenoh_opts, args.log or args.log_dir) from None
    routers = int(sup.workers["solve"].info.get("routers", 0))
    unchecked = ("; whether another service is live on its namespace could not be checked (no router reached)"
                 if not sup.workers["solve"].info.get("owner_checked", True) else "")
    solve_where = describe(opts.solve_placement)
    print(f"wbik: serving {sup.key_solve} for {sup.robot.name} ({sup.robot.n_joints} joints); "
          f"{describe_zenoh(zenoh_opts, routers)}{unchecked}; log {sup.log_path or 'off'}"
          + (f"; solve worker on {solve_where}" if solve_where else ""), flush=True)
    if not kernel.AVAILABLE:
        print(f"wbik: warning: {kernel.WHY_NOT}; the IK step takes its numpy path (the same answers to rounding, "
              "2–4× slower)", flush=True)
    if stream_off:
        print(stream_off, flush=True)
    if opts.stream is not None:
        ns, so = sup.namespace, opts.stream
        idle = f"idle at {so.idle_rate:g} Hz without subscribers" if so.idle_rate > 0 else "never idle"
        where = describe(opts.stream_placement)
        # the gaits are for four feet, the biped gait for two soles (walking.factory); other robots stand and balance
        from wbik.core.walking.factory import is_biped

        n_feet = len(sup.robot.feet)
        gait = (f"gait {so.gait}" if n_feet == 4 else "biped gait walk" if is_biped(sup.robot)
                else f"stands and balances on its {n_feet} feet")
        print(f"wbik: walking stream {protocol.cmd_base(ns)} → {protocol.joints(ns)}, {protocol.state(ns)} at "
              f"{so.rate:g} Hz ({gait}, terrain {so.terrain}); {idle}" + (f"; on {where}" if where else ""),
              flush=True)
    if latency_note:
        print(latency_note, flush=True)
    elif opts.cpu_latency_us is not None:
        print(f"wbik: while a worker is busy the CPUs are kept awake (wake-up latency <= {opts.cpu_latency_us} us, "
              f"{cpu_latency.PATH}; --no-cpu-latency lets them sleep)", flush=True)
    try:
        code = sup.run(stop)
    finally:
        sup.close()
    if code == DISPLACED:
        raise CliError(f"{sup.displaced}; log {sup.log_path or 'off'} finished", Exit.DISPLACED)
    if code:
        raise CliError(f"{sup.failure}; the service stopped. Log {sup.log_path or 'off'} finished", Exit.NOT_MET)
    n = sup.requests()
    print(f"wbik: stopped after {n} request{'' if n == 1 else 's'}; log {sup.log_path or 'off'} finished", flush=True)
    return Exit.OK


def start_error(exc, zenoh_opts, log_where: str) -> CliError:
    """One line for a service that could not start (``Supervisor.start`` raised ``exc``): a log it
    cannot write (``log_where``: the file or folder asked for), a port in use or a Zenoh that would
    not open is a mistake in the command (exit 2); any other failure of a worker's start is exit 1."""
    if isinstance(exc, OSError):
        return CliError(f"cannot write the log at {exc.filename or log_where}: {exc.strerror or exc}")
    reason = first_line(RuntimeError(exc.reason) if exc.reason else exc)
    if exc.kind == "OwnerConflict":  # another service is live on the namespace (ownership.py)
        return CliError(reason)
    if exc.kind == "ZError":
        if "os error 98" in reason or "Address already in use" in reason:
            where = ", ".join(zenoh_opts.listen_endpoints()) or "its endpoint"
            return CliError(f"cannot listen on {where}: the port is in use (another `wbik serve` or Zenoh router?); "
                            "stop it or pick another with --listen")
        return CliError(f"Zenoh could not start: {reason}")
    return CliError(first_line(exc), Exit.NOT_MET)


def add_parser(sub) -> None:
    s = sub.add_parser("serve", help="run the service (embedded Zenoh router by default)")
    s.__class__ = ConfigFileParser  # --config FILE.toml supplies defaults before the flags are parsed
    s.add_argument("--config", metavar="FILE.toml",
                   help="take any of the flags below from a TOML file (one key per flag, e.g. log-dir = \"logs\"); "
                        "flags given here override it")
    service_args(s)
    supervision_args(s)
    placement_args(s)
    log_args(s)
    stream_args(s)
    security_args(s)
    zenoh_args(s)
    s.set_defaults(func=cmd_serve)
