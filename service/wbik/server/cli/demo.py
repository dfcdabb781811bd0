"""``wbik demo``: a service with its embedded router, a scripted Go1 session, a short walk, a summary.

The service is the one ``wbik serve`` starts — a supervisor with its log writer, solve worker
(the router) and stream worker, each a process — so the demo's latencies are what a client of
``wbik serve`` sees.

The session: 3 × ``steps`` solve requests at ``rate`` Hz (body sway, crouch, one foot lifted), then
``walk_s`` seconds of the walking stream (trot forward, then stop), so the log holds every channel
the other commands read (``wbik log info``, ``wbik plot``, ``wbik replay``).
"""

from __future__ import annotations

import math
import socket
import sys
import threading
import time

import numpy as np

from wbik.core import Configuration, load_robot
from wbik.core.walking import BaseCommand, Segment
from wbik.server.app import AppOptions
from wbik.server.stream import StreamOptions
from wbik.server.supervisor import ServiceFailed, Supervisor
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import solve_pb2

from wbik_client import WbikClient

from .serve import start_error


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _yaw_roll_quat(roll: float, pitch: float = 0.0) -> list[float]:
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return [sr * cp, cr * sp, -sr * sp, cr * cp]


def script(robot_name: str, steps: int):
    """Yield (phase, feet, base) for: body sway, crouch, lift one foot."""
    robot = load_robot(robot_name)
    stand = Configuration(robot, robot.q_stand)
    feet0 = {f: stand.position(f) for f in robot.feet}
    base0 = robot.q_stand[:3].copy()
    for k in range(steps):  # sway: base moves in a horizontal circle and rolls
        a = 2 * math.pi * k / steps
        yield "sway", feet0, (base0 + [0.03 * math.cos(a), 0.03 * math.sin(a), 0.0], _yaw_roll_quat(0.1 * math.sin(a)))
    for k in range(steps):  # crouch: base down 6 cm and back up
        dz = -0.06 * math.sin(math.pi * k / steps)
        yield "crouch", feet0, (base0 + [0.0, 0.0, dz], [0, 0, 0, 1])
    lifted = robot.feet[0]
    shift = -np.sign(feet0[lifted][:2]) * [0.02, 0.03]  # body away from the lifted foot
    for k in range(steps):  # lift one foot 8 cm, body shifted toward the other three
        s = math.sin(math.pi * k / steps)
        feet = dict(feet0)
        feet[lifted] = feet0[lifted] + [0.0, 0.0, 0.08 * s]
        yield "lift " + lifted, feet, (base0 + [shift[0] * s, shift[1] * s, 0.0], [0, 0, 0, 1])


def demo_walk(duration: float) -> list[Segment]:
    """Trot forward at 0.3 m/s, then stop and stand: ``duration`` seconds in all."""
    return [Segment(0.7 * duration, BaseCommand(vx=0.3, gait="trot")),
            Segment(0.3 * duration, BaseCommand(gait="stand"))]


def run_demo(robot: str = "go1", log_dir: str = "logs", steps: int = 40,
             rate: float = 50.0, walk_s: float = 2.0) -> int:
    """``rate`` requests per second (0: as fast as possible), so the log replays as a motion in
    Foxglove; then ``walk_s`` seconds of walking (0: none; quadrupeds walk, bipeds' stream stands,
    fixed-base arms have none)."""
    from .walk import CommandPublisher, run_walk

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    model = load_robot(robot)
    streams = walk_s > 0 and model.floating      # a fixed-base arm has nothing to walk
    walks = streams and len(model.feet) == 4     # the gaits are for four feet; bipeds stand and balance
    print(f"wbik demo: starting the service for {robot} with an embedded Zenoh router on {endpoint}")
    zenoh_opts = ZenohOptions(mode="router", listen=[endpoint])
    sup = Supervisor(AppOptions(robot=robot, zenoh=zenoh_opts, log_dir=log_dir,
                                stream=StreamOptions() if streams else None))
    try:
        sup.start()
    except (ServiceFailed, OSError) as exc:  # as wbik serve says it: one line, exit 2 or 1
        raise start_error(exc, zenoh_opts, log_dir) from None
    stop = threading.Event()
    watch = threading.Thread(target=sup.run, args=(stop,), name="wbik-demo-supervisor", daemon=True)
    watch.start()
    latencies, residuals, statuses = [], [], {}
    walked = None
    try:
        with WbikClient(robot, connect=[endpoint], timeout=5.0) as client:
            if not client.wait_for_service(10.0):
                print("wbik demo: error: the service did not come up within 10 s", file=sys.stderr)
                return 1
            seed = None
            phase_prev = None
            period = 1.0 / rate if rate > 0 else 0.0
            next_send = time.perf_counter()
            for phase, feet, base in script(robot, steps):
                next_send += period
                time.sleep(max(0.0, next_send - time.perf_counter()))
                if phase != phase_prev:
                    print(f"  phase: {phase}")
                    phase_prev = phase
                t0 = time.perf_counter()
                reply = client.solve(feet={f: p.tolist() for f, p in feet.items()},
                                     base=(list(base[0]), base[1]), seed=seed)
                latencies.append(time.perf_counter() - t0)
                seed = list(reply.joint_positions)  # warm start the next request
                residuals.append(reply.max_residual)
                name = solve_pb2.SolveStatus.Name(reply.status).removeprefix("SOLVE_STATUS_")
                statuses[name] = statuses.get(name, 0) + 1
            if walks:
                print(f"  phase: walk ({walk_s:g} s: trot forward, stop)")
                with CommandPublisher(client.namespace, session=client.session) as pub:
                    if pub.wait_for_state(5.0):
                        run_walk(demo_walk(walk_s), pub, rate=50.0, progress=False)
                        time.sleep(0.1)
                    walked = pub.summary()
    finally:
        stop.set()
        watch.join()
        sup.close()
    if sup.failure is not None:
        print(f"wbik demo: error: the service failed: {sup.failure}", file=sys.stderr)
        return 1
    lat = np.array(latencies) * 1e3
    print("wbik demo: summary")
    print(f"  requests      {len(lat)}  ({', '.join(f'{k} {v}' for k, v in statuses.items())})")
    print(f"  max residual  {max(residuals):.2e} m")
    print(f"  latency       p50 {np.percentile(lat, 50):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms "
          "(round trip over Zenoh)")
    if walked is not None:
        print(f"  walk          {walked.distance:.2f} m, {walked.setpoints} joint setpoints, "
              f"{walked.missed_ticks} missed ticks")
    stats = sup.mcap.stats if sup.mcap is not None else None
    print(f"  log           {sup.log_path} ({stats.written if stats else 0} messages)")
    return 0 if set(statuses) == {"CONVERGED"} and (not walks or (walked is not None and walked.distance > 0.05)) else 1


def cmd_demo(args) -> int:
    from wbik.core import robot_names

    from wbik_client.cli_support import CliError

    if args.steps < 1 or not (args.rate >= 0) or not (args.walk >= 0):
        raise CliError("--steps must be at least 1, --rate and --walk not negative")
    try:
        robot = load_robot(args.robot)
    except KeyError:
        raise CliError(
            f"unknown robot {args.robot!r}: use one of {', '.join(robot_names())} or a path to a .urdf file") from None
    if not robot.floating:
        raise CliError(f"the demo moves a legged robot's body; {robot.name} has a fixed base (try `wbik solve --robot "
                       f"{robot.name}` against `wbik serve --robot {robot.name}`)")
    return run_demo(robot=args.robot, log_dir=args.log_dir, steps=args.steps, rate=args.rate, walk_s=args.walk)


def add_parser(sub) -> None:
    s = sub.add_parser("demo",
                       help="start a service with its embedded router, drive a Go1 through scripted "
                            "solves and a short walk")
    s.add_argument("--robot", default="go1")
    s.add_argument("--log-dir", default="logs")
    s.add_argument("--steps", type=int, default=40, help="requests per phase (default 40)")
    s.add_argument("--rate", type=float, default=50.0,
                   help="requests per second (default 50, so the log plays as a motion; 0: flat out)")
    s.add_argument("--walk", type=float, default=2.0, metavar="SECONDS",
                   help="seconds of walking after the solves (default 2; 0: none)")
    s.set_defaults(func=cmd_demo)
