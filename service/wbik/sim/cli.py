"""``wbik sim``: a simulated robot on the network, driven by the walking stream.

::

    wbik sim                                   # Go1 on flat ground, real time, live view where a display exists
    wbik sim --terrain slope:0.17 --push 3,0,30,0,0.1 --push 6,0,-30,0,0.1
    wbik sim --lockstep                        # physics advances with each setpoint's tick (deterministic)

Exit codes (:data:`EXIT_CODES`, from the table every ``wbik`` command shares): 0 stopped (Ctrl-C,
SIGTERM, ``--duration`` reached, viewer closed); 1 the simulation loop failed (its traceback is
logged); 2 it could not start: a bad argument (unknown robot, bad terrain or push spec, a missing
file); 3 no router to connect to. Each error is one line on stderr, ``wbik sim: error: ...``.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from wbik_client.cli_support import CliError, Exit, exit_codes_help

log = logging.getLogger("wbik.sim")

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

EXIT_CODES = {
    Exit.OK: "stopped: Ctrl-C, SIGTERM, --duration reached, viewer closed",
    Exit.NOT_MET: "the simulation loop failed (its traceback is logged)",
    Exit.USAGE: "it could not start: unknown robot, bad terrain or push spec, missing file",
    Exit.UNREACHABLE: "no router to connect to",
}


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sim",
        help="simulate the robot in MuJoCo: subscribe joints, publish measured (real time or --lockstep)",
        description="Simulate the robot in MuJoCo. Subscribes wbik/<ns>/joints "
        "(JointSetpoints), publishes wbik/<ns>/measured (RobotMeasurement).",
        epilog=exit_codes_help(EXIT_CODES),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--robot", default="go1",
                   help="robot name or a path to a .urdf file, as wbik serve (default go1)")
    p.add_argument("--namespace", help="wbik/<namespace>/... (default: the robot name)")
    p.add_argument("--terrain", default="flat",
                   help="flat, flat:Z, slope:GX[,GY], stairs:RISE,RUN[,START], bumps[:AMPLITUDE], "
                        "heightfield:IMAGE[,RES,MAX_HEIGHT] (as wbik serve)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance the physics by each setpoint's tick instead of the wall clock; with wbik serve "
                        "--lockstep a run is the same run bit for bit")
    p.add_argument("--rate", type=float, default=500.0,
                   help="control rate (Hz, default 500, the stream's): measurements per second in real time, tick "
                        "duration in lockstep")
    p.add_argument("--push", action="append", default=[], metavar="T,FX,FY,FZ,DURATION",
                   help="push the base with (FX, FY, FZ) N, world axes, from T for DURATION s; repeatable")
    p.add_argument("--view", choices=["auto", "mujoco", "meshcat", "none"], default="auto",
                   help="live view (default auto: MuJoCo's window where a display exists, else a status line)")
    p.add_argument("--kp", type=float, default=None,
                   help="motor stiffness for setpoints without kp (N·m/rad, default 100)")
    p.add_argument("--kd", type=float, default=None,
                   help="motor damping for setpoints without kd (N·m·s/rad, default 2)")
    p.add_argument("--truth", action="store_true",
                   help="include the true base pose and twist in each measurement (like motion capture)")
    p.add_argument("--gyro-noise", type=float, default=0.0, metavar="STD", help="gyro noise (rad/s, default 0)")
    p.add_argument("--accel-noise", type=float, default=0.0, metavar="STD",
                   help="accelerometer noise (m/s², default 0)")
    p.add_argument("--encoder-noise", type=float, default=0.0, metavar="STD",
                   help="joint position noise (rad, default 0)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds of simulated time")
    p.add_argument("--menagerie", metavar="DIR",
                   help="simulate a MuJoCo Menagerie Go1 (its go1.xml) or, with --robot g1, G1 (its scene_mjx.xml and "
                        "g1_mjx.xml; meshes not needed) instead of the URDF model")
    p.add_argument("--menagerie-motors", choices=["servo", "pd"], default="servo",
                   help="with --menagerie: its own position servos (default) or the PD motors")
    p.add_argument("--dump-mjcf", metavar="FILE", help="write the model's MJCF to FILE and exit")
    n = p.add_argument_group("the measurement link (real time): measurements as a real robot's network delivers them")
    n.add_argument("--latency", type=float, default=0.0, metavar="MS",
                   help="each measurement arrives this many milliseconds after it was taken (default 0)")
    n.add_argument("--jitter", type=float, default=0.0, metavar="MS",
                   help="the latency varies uniformly by ± this many milliseconds (above the period: measurements "
                        "overtake one another)")
    n.add_argument("--repeat", type=float, default=0.0, metavar="SHARE",
                   help="this share of the measurements (0–1) is the previous one sent again (same stamp, same "
                        "sequence)")
    n.add_argument("--drop", type=float, default=0.0, metavar="SHARE", help="this share of the measurements is lost")
    n.add_argument("--measure-rate", type=float, default=None, metavar="HZ",
                   help="the robot measures this many times a second (default: every tick, --rate)")
    n.add_argument("--link-seed", type=int, default=0, help="seed of the link's draws (default 0)")
    p.add_argument("--record", metavar="FILE.npz",
                   help="write the simulator's ground truth per tick (base, feet, contacts) to FILE.npz when it stops")
    p.add_argument("--no-cpu-latency", action="store_true",
                   help="in real time, let idle CPUs sleep between ticks (default: as root, keep them awake through "
                        "/dev/cpu_dma_latency, as wbik serve does)")
    g = p.add_argument_group("zenoh")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"router to connect to (default {DEFAULT_ENDPOINT}); repeatable")
    g.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh json5 config file; --connect overrides it")
    p.set_defaults(func=cmd_sim)


class _BadArgument(Exception):
    pass


def build_simulation(args):
    """The Simulation the flags describe; _BadArgument with one line on any mistake."""
    from wbik.core.robot import load_robot
    from wbik.core.walking.terrain import terrain_from_spec

    from .mjcf import robot_model
    from .noise import SensorNoise
    from .params import PhysicsParams
    from .push import Push
    from .simulation import Simulation

    try:
        robot = load_robot(args.robot)
    except KeyError as exc:
        raise _BadArgument(exc.args[0] if exc.args else str(exc)) from None
    except (ValueError, OSError) as exc:
        raise _BadArgument(f"cannot load robot {args.robot!r}: {exc}") from None
    if not robot.floating:
        raise _BadArgument(f"robot {args.robot!r} has a fixed base: wbik sim runs legged robots")
    try:
        terrain = terrain_from_spec(args.terrain)
    except (ValueError, OSError) as exc:
        raise _BadArgument(str(exc)) from None
    try:
        pushes = [Push.parse(s) for s in args.push]
    except ValueError as exc:
        raise _BadArgument(str(exc)) from None
    try:
        kw = {}
        if args.kp is not None:
            kw["default_kp"] = args.kp
        if args.kd is not None:
            kw["default_kd"] = args.kd
        if any(not v >= 0 for v in kw.values()):
            raise ValueError("--kp and --kd must be ≥ 0")
        params = PhysicsParams(**kw)
        noise = SensorNoise(gyro_std=args.gyro_noise, accel_std=args.accel_noise,
                            joint_position_std=args.encoder_noise, seed=args.seed)
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration must be positive, got {args.duration!r}")
    except ValueError as exc:
        raise _BadArgument(str(exc)) from None
    if args.menagerie:
        from .menagerie import menagerie_model
        from .menagerie_g1 import menagerie_g1_model

        if args.robot not in ("go1", "g1"):
            raise _BadArgument("--menagerie loads a Go1 or a G1: use it with --robot go1 or --robot g1")
        try:
            if args.robot == "g1":
                model = menagerie_g1_model(args.menagerie, terrain, motors=args.menagerie_motors, params=params)
            else:
                model = menagerie_model(args.menagerie, terrain, motors=args.menagerie_motors, params=params)
        except (OSError, ValueError) as exc:
            raise _BadArgument(f"cannot load the Menagerie model from {args.menagerie!r}: {exc}") from None
    else:
        model = robot_model(robot, terrain, params)
    return robot, model, Simulation(model, noise=noise, ground_truth_base=args.truth, pushes=pushes)


def link_options(args):
    """The --latency … --measure-rate flags as LinkOptions (ValueError with one line on a bad value)."""
    from .link import LinkOptions

    link = LinkOptions(latency=args.latency * 1e-3, jitter=args.jitter * 1e-3, repeat=args.repeat, drop=args.drop,
                       rate=args.measure_rate, seed=args.link_seed)
    link.validate()
    if link.degraded and args.lockstep:
        raise ValueError("the measurement link flags (--latency, --jitter, --repeat, --drop, --measure-rate) are for "
                         "real time: --lockstep is a function of the setpoints alone")
    if args.measure_rate is not None and args.measure_rate > args.rate:
        raise ValueError(f"--measure-rate {args.measure_rate:g} Hz is above the simulator's --rate {args.rate:g} Hz")
    return link


def _viewer(kind: str, robot, sim):
    from .viewer import MeshcatViewer, MujocoViewer, StatusLine, display_available

    if kind == "meshcat":
        v = MeshcatViewer(robot)
        print(f"wbik sim: meshcat view at {v.url}", flush=True)
        return v
    if kind == "mujoco" or (kind == "auto" and display_available()):
        try:
            return MujocoViewer(sim)
        except Exception as exc:
            if kind == "mujoco":
                raise _BadArgument(f"cannot open MuJoCo's viewer: {exc}") from None
            print(f"wbik sim: no live view ({exc}); running headless", file=sys.stderr)
    return StatusLine(None) if kind != "none" else None


def cmd_sim(args) -> int:
    import zenoh

    from wbik.server.zenoh_config import ZenohOptions

    from wbik_client import protocol as keyexprs

    from .node import SimNode
    from .recorder import TruthRecorder

    try:
        if not (1.0 <= args.rate <= 5000.0):
            raise _BadArgument(f"--rate must be in [1, 5000] Hz, got {args.rate!r}")
        robot, model, sim = build_simulation(args)
        link = link_options(args)
        # the namespace wbik serve gives the robot: its name (a URDF's <robot name=...>), unless --namespace
        ns = keyexprs.check_robot_name(args.namespace or robot.name)
    except (_BadArgument, ValueError) as exc:
        raise CliError(str(exc), Exit.USAGE) from None
    if args.dump_mjcf:
        try:
            with open(args.dump_mjcf, "w") as f:
                f.write(model.xml)
        except OSError as exc:
            raise CliError(f"cannot write {args.dump_mjcf}: {exc.strerror or exc}", Exit.USAGE) from None
        print(f"wbik sim: wrote {args.dump_mjcf}", flush=True)
        return Exit.OK
    try:
        conf = ZenohOptions(mode="client", connect=args.connect or ([] if args.zenoh_config else [DEFAULT_ENDPOINT]),
                            config_file=args.zenoh_config).to_config()
        session = zenoh.open(conf)
    except Exception as exc:
        where = ", ".join(args.connect) or (args.zenoh_config or DEFAULT_ENDPOINT)
        raise CliError(f"no Zenoh router reachable at {where} ({str(exc).split(' at ')[0].strip().rstrip('!')}); "
                       "is `wbik serve` running? (--connect ENDPOINT points elsewhere)", Exit.UNREACHABLE) from None
    try:
        viewer = _viewer(args.view, robot, sim)
    except _BadArgument as exc:
        session.close()
        raise CliError(str(exc), Exit.USAGE) from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    from wbik.server import cpu_latency

    awake = None
    if not args.lockstep and not args.no_cpu_latency:
        why = cpu_latency.unavailable()
        if why is None:
            awake = cpu_latency.CpuLatency(0, name="wbik sim")
        else:
            print(f"wbik sim: note: idle CPUs may sleep between ticks ({why}): as root, the loop keeps them awake "
                  "(--no-cpu-latency silences this)", flush=True)
    recorder = TruthRecorder(args.record) if args.record else None
    node = SimNode(sim, session, ns, lockstep=args.lockstep, rate=args.rate, viewer=viewer, duration=args.duration,
                   cpu_latency=awake, link=link, recorder=recorder)
    if getattr(viewer, "stats", "absent") is None:
        viewer.stats = node.stats
    mode = "lockstep" if args.lockstep else "real time" + (f", measurements {link.describe()}" if link.degraded else "")
    print(
        f"wbik sim: {model.name} on {args.terrain}, {mode} at {args.rate:g} Hz (physics "
        f"{1 / model.params.timestep:g} Hz, motors {model.motors}); {node.key_joints} → {node.key_measured}",
        flush=True,
    )
    try:
        while not stop.is_set() and not node.finished.is_set():
            stop.wait(0.1)
    finally:
        node.close()
        if awake is not None:
            awake.close()
        session.close()
    s, t = node.stats, sim.truth()
    p, rpy = t.base_position, t.rpy
    print(f"wbik sim: stopped at t = {sim.time:.3f} s, base ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:.3f}) m, roll "
          f"{rpy[0]:+.2f} pitch {rpy[1]:+.2f} yaw {rpy[2]:+.2f} rad; {s.setpoints} setpoints applied, {s.rejected} "
          f"rejected, {s.published} measurements, {s.overruns} periods overrun (late loop: the motors held their "
          "command)", flush=True)
    return Exit.NOT_MET if node.failed.is_set() else Exit.OK
