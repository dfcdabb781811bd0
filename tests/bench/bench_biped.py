"""The bipeds' gait (G1, Talos): kinematic quality, placo's walk pattern generator as the anchor, physics.

Kinematic (the plan is the robot, judged on its configurations: tests/biped_walk.py):
- a 20 s walk at (vx 0.2, vy 0.1, wz 0.3) of the G1 and Talos, offline: sole slip in stance < 1 mm,
  the CoM's ZMP ≥ 1 cm inside the supports, every joint in its limits; the whole body's ZMP (with
  the angular momentum of the swinging legs) reported beside; the tick's p50 and p99;
- the same walk real time over Zenoh: ``wbik serve --robot g1`` at 500 Hz in a child process, the
  commands from this one: < 0.1 % missed ticks, the loop's tick compute p50;
- placo's WalkPatternGenerator (the anchor) planning the G1's walk with the same timing and foot
  geometry: its plan and replan times against this gait's whole tick.

Physics, closed loop (the robot's estimate, the measured DCM, the soles' feedforward), 20 s each:
vx 0.2 and 0.3 m/s (Talos 0.2), vy 0.1, wz 0.3 without a fall and within 15 % of the command over
the whole strides of the last 5 s; standing 20 s without drifting more than 2 cm; a 20 N × 0.1 s lateral push while
stepping in place survived. On the G1 built from its URDF, MuJoCo Menagerie's G1
(tests/data/menagerie_g1) and Talos: in lockstep in this process, and real time over Zenoh with
``wbik serve`` and the simulator (``wbik sim``'s own build and node) as separate processes.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from harness import free_port, pct

ROOT = Path(__file__).resolve().parents[2]
MENAGERIE_G1 = ROOT / "tests" / "data" / "menagerie_g1"
PERIOD_US = 2000.0
MISSED_TARGET = 0.1      # %
SLIP_TARGET = 1e-3       # m
ZMP_MARGIN_TARGET = 0.01  # m
VELOCITY_TOL = 0.15
STAND_DRIFT = 0.02       # m
PUSH = (6.0, 0.0, 20.0, 0.0, 0.1)   # t, fx, fy, fz, duration: 20 N sideways for 0.1 s while stepping in place
KINEMATIC_CMD = (0.2, 0.1, 0.3)

# (name, robot, model, command or "stand" / "inplace", push)
SCENARIOS = [
    ("vx 0.2 m/s", "g1", "own", (0.2, 0.0, 0.0), None),
    ("vx 0.3 m/s", "g1", "own", (0.3, 0.0, 0.0), None),
    ("vy 0.1 m/s", "g1", "own", (0.0, 0.1, 0.0), None),
    ("wz 0.3 rad/s", "g1", "own", (0.0, 0.0, 0.3), None),
    ("standing", "g1", "own", "stand", None),
    ("20 N push stepping in place", "g1", "own", "inplace", PUSH),
    ("vx 0.2 m/s", "g1", "menagerie", (0.2, 0.0, 0.0), None),
    ("vx 0.3 m/s", "g1", "menagerie", (0.3, 0.0, 0.0), None),
    ("vy 0.1 m/s", "g1", "menagerie", (0.0, 0.1, 0.0), None),
    ("wz 0.3 rad/s", "g1", "menagerie", (0.0, 0.0, 0.3), None),
    ("standing", "g1", "menagerie", "stand", None),
    ("20 N push stepping in place", "g1", "menagerie", "inplace", PUSH),
    ("vx 0.2 m/s", "talos", "own", (0.2, 0.0, 0.0), None),
    ("vy 0.1 m/s", "talos", "own", (0.0, 0.1, 0.0), None),
    ("wz 0.3 rad/s", "talos", "own", (0.0, 0.0, 0.3), None),
    ("standing", "talos", "own", "stand", None),
    ("20 N push stepping in place", "talos", "own", "inplace", PUSH),
]
REALTIME = SCENARIOS   # every scenario again in real time, over Zenoh, separate processes
# the real-time rows run the service as a robot's computer would: its walking loop at SCHED_FIFO
# (`wbik serve --stream-priority`), where the machine allows it; the walks at vx 0.2 again with the
# default `wbik serve` beside them, reported (on a 2-core machine shared with the simulator, the loop's
# missed ticks there are the machine's, docs/walking-bipeds.md)
REALTIME_PRIORITY = 50
MODEL_NAMES = {("g1", "own"): "G1 (URDF model)", ("g1", "menagerie"): "G1 (Menagerie model)",
               ("talos", "own"): "Talos (URDF model)"}
START = 1.0              # s standing before the command


# -- kinematic ------------------------------------------------------------------------------------
def kinematic(robot: str, seconds: float) -> dict:
    sys.path.insert(0, str(ROOT / "tests"))
    from biped_walk import kinematic_walk, walk_metrics
    from wbik.core.walking import BaseCommand

    cmd = BaseCommand(*KINEMATIC_CMD)
    w = kinematic_walk(robot, lambda t: cmd if START <= t < seconds - 3.0 else BaseCommand(), seconds)
    m = walk_metrics(w)
    return {"metrics": m.__dict__, "tick_us": (w.tick_s * 1e6).tolist()}


def placo_anchor(repeats: int = 5) -> dict:
    """placo's WalkPatternGenerator on the G1 (foot frames added at the soles' centres, the same timing,
    spacing and CoM height): the time of a plan and of replans along a walk at the kinematic command."""
    import tempfile as tf

    import placo

    from wbik.core import load_robot
    from wbik.core.walking.biped_controller import BipedController

    robot = load_robot("g1")
    ctl = BipedController(robot)
    o = ctl.options
    sole = ctl.soles[0]
    cx, cy = sole.center
    strip = r"<visual\b.*?</visual>|<collision\b.*?</collision>"
    xml = re.sub(strip, "", Path(robot.urdf_path).read_text(), flags=re.S)
    frames = "".join(
        f'<link name="{name}"/><joint name="{name}_fixed" type="fixed"><parent link="{parent}"/>'
        f'<child link="{name}"/><origin xyz="{float(x)!r} {float(y)!r} {float(z)!r}"/></joint>'
        for name, parent, (x, y, z) in (("left_foot", robot.feet[0], (cx, cy, -sole.depth)),
                                        ("right_foot", robot.feet[1], (cx, cy, -sole.depth)),
                                        ("trunk", robot.base_frame, (0.0, 0.0, 0.0))))
    folder = tf.mkdtemp(prefix="wbik-placo-g1-")
    (Path(folder) / "robot.urdf").write_text(xml.replace("</robot>", frames + "</robot>"))
    hr = placo.HumanoidRobot(str(Path(folder) / "robot.urdf"), placo.Flags.ignore_collisions)
    for n, v in zip(robot.joint_names, ctl.q[robot.idx_q]):
        hr.set_joint(n, float(v))
    hr.update_kinematics()
    P = placo.HumanoidParameters()
    t = o.timing
    P.single_support_duration = t.single_support
    P.single_support_timesteps = 10
    P.double_support_ratio = t.double_support / t.single_support
    P.startend_double_support_ratio = t.start / t.single_support
    P.planned_timesteps = 48
    P.walk_com_height = ctl.com_height
    P.walk_foot_height = o.apex_height
    P.walk_trunk_pitch = 0.0
    P.foot_length, P.foot_width = float(np.ptp(sole.corners[:, 0])), float(np.ptp(sole.corners[:, 1]))
    P.feet_spacing = ctl.planner.offsets[0][1] - ctl.planner.offsets[1][1]
    P.zmp_margin = o.zmp_margin
    P.walk_max_dx_forward, P.walk_max_dy, P.walk_max_dtheta = 0.2, 0.1, 1.0
    T = t.step
    planner = placo.FootstepsPlannerRepetitive(P)
    planner.configure(KINEMATIC_CMD[0] * T, 2 * KINEMATIC_CMD[1] * T, 2 * KINEMATIC_CMD[2] * T, 8)
    solver = placo.KinematicsSolver(hr)
    tasks = placo.WalkTasks()
    tasks.initialize_tasks(solver, hr)
    tl, tr = placo.flatten_on_floor(hr.get_T_world_left()), placo.flatten_on_floor(hr.get_T_world_right())
    steps = planner.plan(placo.HumanoidRobot_Side.left, tl, tr)
    supports = placo.FootstepsPlanner.make_supports(steps, 0.0, True, P.has_double_support(), True)
    wpg = placo.WalkPatternGenerator(hr, P)
    plans = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = wpg.plan(supports, hr.com_world(), 0.0)
        plans.append(time.perf_counter() - t0)
    replans, tt, last = [], 0.0, 0.0
    while tt < 6.0:
        if tt - last > 10 * P.dt() and wpg.can_replan_supports(traj, tt):
            t0 = time.perf_counter()
            supports = wpg.replan_supports(planner, traj, tt, last)
            traj = wpg.replan(supports, traj, tt)
            replans.append(time.perf_counter() - t0)
            last = tt
        tt += 0.002
    return {"plan_s": plans, "replan_s": replans}


def realtime_kinematic(seconds: float, progress) -> dict:
    """``wbik serve --robot g1`` at 500 Hz (open loop: no robot), the kinematic command for ``seconds``."""
    from wbik.core.walking import BaseCommand
    from wbik.core.walking.script import Segment
    from wbik.server.cli.walk import CommandPublisher, run_walk
    from wbik.v1 import stream_pb2

    ep = f"tcp/127.0.0.1:{free_port()}"
    with _serve("g1", ep) as _:
        states = []
        with CommandPublisher("g1", connect=[ep]) as pub:
            if not pub.wait_for_state(30):
                raise RuntimeError("the stream published no state")

            def on_state(sample):
                m = stream_pb2.RobotState()
                m.ParseFromString(sample.payload.to_bytes())
                states.append(m)

            sub = pub.session.declare_subscriber("wbik/g1/state", on_state)
            progress(f"real-time kinematic walk, {seconds:g} s at 500 Hz")
            first = pub.latest().timing
            run_walk([Segment(seconds, BaseCommand(*KINEMATIC_CMD))], pub, rate=50.0, progress=False)
            time.sleep(0.2)
            sub.undeclare()
        last = states[-1].timing
    compute = np.array([s.timing.compute for s in states if s.timing.ticks_total > first.ticks_total]) * 1e6
    margins = [s.zmp_margin for s in states if s.support]
    return {"ticks": last.ticks_total - first.ticks_total, "missed": last.missed_total - first.missed_total,
            "compute_us": compute, "zmp_margin_min": float(min(margins)) if margins else float("nan")}


class _serve:
    """``wbik serve --robot R --listen EP`` as a child process (stopped with SIGINT)."""

    def __init__(self, robot: str, ep: str, extra: tuple[str, ...] = ()):
        self.robot, self.ep, self.extra = robot, ep, tuple(extra)

    def __enter__(self):
        self.logdir = logdir = tempfile.mkdtemp(prefix="wbik-bench-biped-")
        self.proc = subprocess.Popen([sys.executable, "-m", "wbik_client.cli", "serve", "--robot", self.robot,
                                      "--listen", self.ep, "--log-dir", logdir, "--rate", "500", *self.extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(),
                                     cwd=str(ROOT), start_new_session=True)
        deadline = time.monotonic() + 90
        for line in self.proc.stdout:
            if "walking stream" in line or time.monotonic() > deadline:
                break
        threading.Thread(target=lambda: [None for _ in self.proc.stdout], daemon=True).start()
        return self

    def __exit__(self, *exc):
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        if not os.environ.get("WBIK_BENCH_KEEP_LOGS"):   # the service's log, for a post-mortem when kept
            shutil.rmtree(self.logdir, ignore_errors=True)


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "service"), str(ROOT / "clients")]))


# -- physics ------------------------------------------------------------------------------------------
def _command(spec, t: float):
    from wbik.core.walking import BaseCommand

    if spec == "stand" or t < START:
        return BaseCommand()
    if spec == "inplace":
        return BaseCommand(gait="walk")
    return BaseCommand(*spec)


def _simulation(robot: str, model: str, push):
    from wbik.sim import Push, Simulation
    from wbik.sim.menagerie_g1 import menagerie_g1_model

    sim = Simulation(menagerie_g1_model(MENAGERIE_G1)) if model == "menagerie" else Simulation.for_robot(robot)
    if push is not None:
        t, fx, fy, fz, d = push
        sim.add_push(Push(t, (fx, fy, fz), d))
    return sim


def lockstep(scenario, seconds: float) -> dict:
    """One scenario closed loop in lockstep; the truth's trace (every 20 ms) and the CPU time."""
    from wbik.core import load_robot
    from wbik.core.walking.biped_controller import BipedController, biped_options
    from wbik.sim.lockstep import Lockstep

    name, robot, model, spec, push = scenario
    r = load_robot(robot)
    ctl = BipedController(r, options=biped_options(r))   # the service's options: "walk" at zero steps in place
    run = Lockstep(ctl, _simulation(robot, model, push))
    c0 = time.thread_time()
    log = run.run(seconds, lambda t: _command(spec, t))
    a = log.arrays()
    return {"t": a["t"][::10].tolist(), "position": a["position"][::10].tolist(), "rpy": a["rpy"][::10].tolist(),
            "fell": log.fell_at, "cpu_s": time.thread_time() - c0, "sim_s": float(a["t"][-1])}


def _lockstep_job(job):
    return lockstep(*job)


def realtime_priority_allowed(priority: int = REALTIME_PRIORITY) -> bool:
    """Whether a process here may take SCHED_FIFO at ``priority`` (root, or ``ulimit -r`` at least that)."""
    probe = f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({int(priority)}))"
    return hasattr(os, "SCHED_FIFO") and subprocess.run([sys.executable, "-c", probe],
                                                        capture_output=True).returncode == 0


def realtime_physics(scenario, seconds: float, progress, serve_args: tuple[str, ...] = ()) -> dict:
    """``wbik serve`` (with ``serve_args``) and the simulator (``wbik sim``'s build and node, this
    file's ``sim-child``) as separate processes over Zenoh, real time; the commands from here; the
    truth from the simulator."""
    from wbik.server.cli.walk import CommandPublisher

    name, robot, model, spec, push = scenario
    ep = f"tcp/127.0.0.1:{free_port()}"
    with _serve(robot, ep, serve_args) as _:
        # the trace comes back in a file: through the pipe it would fill the pipe's buffer and block the
        # child until this loop's timeout
        result_file = Path(tempfile.mkdtemp(prefix="wbik-biped-")) / "result.json"
        args = [sys.executable, str(Path(__file__)), "sim-child", "--robot", robot, "--connect", ep,
                "--seconds", repr(seconds), "--result", str(result_file)]
        if model == "menagerie":
            args += ["--menagerie", str(MENAGERIE_G1)]
        if push is not None:
            args += ["--push", ",".join(repr(float(v)) for v in push)]
        sim = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                               cwd=str(ROOT))
        try:
            with CommandPublisher(robot, connect=[ep]) as pub:
                if not pub.wait_for_state(30):
                    raise RuntimeError("the stream published no state")
                progress(f"real time: {MODEL_NAMES[(robot, model)]}, {name}, {seconds:g} s")
                t0 = time.monotonic()
                first = pub.latest().timing
                # commands until the simulator has run its seconds of simulated time (slower than real
                # time when the machine is loaded), at most five times as long
                while time.monotonic() - t0 < 5 * seconds + 30.0 and sim.poll() is None:
                    pub.send(_command(spec, time.monotonic() - t0))
                    time.sleep(0.02)
                last = pub.latest().timing
            out, err = sim.communicate(timeout=60)
        finally:
            if sim.poll() is None:
                sim.kill()
    result = json.loads(result_file.read_text()) if result_file.exists() else None
    shutil.rmtree(result_file.parent, ignore_errors=True)
    if result is None:
        raise RuntimeError(f"the simulator reported nothing (exit {sim.returncode}): {(err or out)[-600:]}")
    total = (last.ticks_total - first.ticks_total) + (last.missed_total - first.missed_total)
    result["missed_share"] = 100.0 * (last.missed_total - first.missed_total) / total if total else float("nan")
    return result


def sim_child(argv: list[str]) -> int:
    """The simulator of :func:`realtime_physics`: ``wbik sim``'s own ``build_simulation`` and
    ``SimNode`` (real time, 500 Hz), the truth sampled every 20 ms, written as JSON to ``--result``."""
    import argparse

    import zenoh

    from wbik.server.zenoh_config import ZenohOptions
    from wbik.sim.cli import build_simulation
    from wbik.sim.node import SimNode

    p = argparse.ArgumentParser()
    p.add_argument("--robot")
    p.add_argument("--connect")
    p.add_argument("--seconds", type=float)
    p.add_argument("--menagerie")
    p.add_argument("--push", action="append", default=[])
    p.add_argument("--result", type=Path)
    a = p.parse_args(argv)
    ns = argparse.Namespace(robot=a.robot, terrain="flat", push=a.push, kp=None, kd=None, gyro_noise=0.0,
                            accel_noise=0.0, encoder_noise=0.0, seed=0, duration=a.seconds, truth=False,
                            menagerie=a.menagerie, menagerie_motors="pd")
    _, _, sim = build_simulation(ns)
    trace: dict[str, list] = {"t": [], "position": [], "rpy": []}

    class Recorder:
        """The node's viewer hook: called on the node's own thread after each period (the truth
        read there, never beside a physics step: MuJoCo's data is not for two threads)."""

        next_t = 0.0

        def is_running(self) -> bool:
            return True

        def sync(self, s) -> None:
            if s.time >= self.next_t:
                tr = s.truth()
                trace["t"].append(tr.time)
                trace["position"].append(tr.base_position.tolist())
                trace["rpy"].append(tr.rpy.tolist())
                self.next_t = s.time + 0.02

        def close(self) -> None:
            pass

    session = zenoh.open(ZenohOptions(mode="client", connect=[a.connect]).to_config())
    node = SimNode(sim, session, a.robot, rate=500.0, viewer=Recorder(), duration=a.seconds)
    node.finished.wait()
    node.close()
    session.close()
    rpy, pos = np.array(trace["rpy"]), np.array(trace["position"])
    fell = next((t for t, r, p in zip(trace["t"], rpy, pos) if abs(r[0]) > 0.6 or abs(r[1]) > 0.6 or p[2] < 0.3), None)
    a.result.write_text(json.dumps({**trace, "fell": fell, "setpoints": node.stats.setpoints}))
    return 0


def velocity_window(robot: str, last: float = 5.0) -> float:
    """The seconds the velocity is averaged over: the whole strides (2 steps, the gait's period) that fit
    in the last ``last`` seconds. A biped's body sways toward each stance foot (Talos walking sideways:
    ±6 cm at 0.1 m/s, a stride of 1.5 s): a window that is not whole strides reads a phase of that
    sway as velocity (Talos' last 5 s, 3⅓ strides, read −36 % of a walk that makes −9 % per stride)."""
    from wbik.core import load_robot
    from wbik.core.walking.biped_controller import biped_options

    stride = 2.0 * biped_options(load_robot(robot)).timing.step
    return stride * max(1, math.floor(last / stride + 1e-9))


def _measured(scenario) -> str:
    """What a scenario's row measures (by the scenario: a fall leaves no unit to tell it by)."""
    spec = scenario[3]
    return {"stand": "drift", "inplace": "largest roll/pitch"}.get(spec, "velocity error (whole strides, last 5 s)")


def judge(scenario, r: dict) -> tuple[float, str, bool, str]:
    """(value, unit, passed, target) of one physics scenario from its truth trace."""
    name, robot, model, spec, push = scenario
    t, pos, rpy = np.array(r["t"]), np.array(r["position"]), np.array(r["rpy"])
    if r["fell"] is not None:
        return float("nan"), "%", False, f"no fall (fell at {r['fell']:.1f} s)"
    if spec == "stand":
        drift = float(np.linalg.norm(pos[-1, :2] - pos[0, :2]))
        return drift, "m", drift <= STAND_DRIFT, f"no fall, drift <= {STAND_DRIFT:g} m"
    if spec == "inplace":
        return float(np.abs(rpy[:, :2]).max()), "rad", True, "no fall after the push (largest roll/pitch)"
    # the velocity over the whole strides in the last 5 s (velocity_window)
    w = t >= t[-1] - velocity_window(robot) - 1e-9
    c, s = np.cos(rpy[w, 2]), np.sin(rpy[w, 2])
    dp = np.gradient(pos[w, :2], t[w], axis=0)
    vx, vy = c * dp[:, 0] + s * dp[:, 1], -s * dp[:, 0] + c * dp[:, 1]
    yaw = np.unwrap(rpy[w, 2])
    achieved = np.array([vx.mean(), vy.mean(), (yaw[-1] - yaw[0]) / (t[w][-1] - t[w][0])])
    cmd = np.array(spec)
    k = int(np.argmax(np.abs(cmd)))
    err = float((achieved[k] - cmd[k]) / cmd[k])
    return 100 * err, "%", abs(err) <= VELOCITY_TOL, f"within {VELOCITY_TOL:.0%}, no fall"


def run(args) -> list[dict]:
    quick = args.quick
    seconds = 6.0 if quick else 20.0
    rows: list[dict] = []
    for robot in ("g1", "talos"):
        args.progress(f"kinematic walk of the {robot}, {seconds:g} s")
        k = kinematic(robot, seconds + 4.0)
        m = k["metrics"]
        label = f"kinematic walk {KINEMATIC_CMD}, {robot}"
        rows.append({"section": "biped", "metric": f"{label}: sole slip in stance", "value": m["slip"] * 1e3,
                     "unit": "mm", "target": f"< {SLIP_TARGET * 1e3:g} mm", "passed": bool(m["slip"] < SLIP_TARGET)})
        rows.append({"section": "biped", "metric": f"{label}: the CoM's ZMP, least margin in the supports",
                     "value": m["com_zmp_margin"] * 100, "unit": "cm",
                     "anchor": {"name": "planned ZMP's", "value": m["planned_zmp_margin"] * 100},
                     "target": f">= {ZMP_MARGIN_TARGET * 100:g} cm",
                     "passed": bool(m["com_zmp_margin"] >= ZMP_MARGIN_TARGET)})
        rows.append({"section": "biped", "metric": f"{label}: the whole body's ZMP (legs' momentum), 1st percentile "
                                                   "margin", "value": m["multibody_zmp_margin_p01"] * 100,
                     "unit": "cm"})
        rows.append({"section": "biped", "metric": f"{label}: ticks with a joint outside its limits",
                     "value": float(m["outside_limits"]), "unit": "ticks", "target": "0",
                     "passed": bool(m["outside_limits"] == 0 and m["ik_failed"] == 0)})
        p = pct(k["tick_us"])
        rows.append({"section": "biped", "metric": f"{label}: tick p50, offline", "value": p["p50"], "unit": "us",
                     "anchor": {"name": "500 Hz period", "value": PERIOD_US}})
        rows.append({"section": "biped", "metric": f"{label}: tick p99, offline", "value": p["p99"], "unit": "us"})
    args.progress("placo's WalkPatternGenerator on the G1 (anchor)")
    try:
        pl = placo_anchor()
        rows.append({"section": "biped", "metric": "placo WalkPatternGenerator: one plan, G1 (48 steps ahead)",
                     "value": float(np.median(pl["plan_s"])) * 1e3, "unit": "ms",
                     "anchor": {"name": "500 Hz period (ms)", "value": PERIOD_US / 1e3}})
        rows.append({"section": "biped", "metric": "placo WalkPatternGenerator: a replan while walking, p50",
                     "value": float(np.median(pl["replan_s"])) * 1e3, "unit": "ms",
                     "anchor": {"name": "this gait's whole tick p50 (ms)",
                                "value": pct(kinematic("g1", 4.0)["tick_us"])["p50"] / 1e3}})
    except Exception as exc:  # placo is a dependency: a failure here is a finding, not a silent skip
        rows.append({"section": "biped", "metric": f"placo WalkPatternGenerator: failed ({type(exc).__name__}: {exc})",
                     "value": float("nan"), "unit": "ms", "target": "runs", "passed": False})
    rt = realtime_kinematic(seconds, args.progress)
    total = rt["ticks"] + rt["missed"]
    share = 100.0 * rt["missed"] / total if total else float("nan")
    rows.append({"section": "biped", "metric": f"G1 kinematic walk {KINEMATIC_CMD} real time at 500 Hz: missed ticks "
                                               f"({rt['ticks']} ticks)", "value": share, "unit": "%",
                 "target": f"< {MISSED_TARGET} %", "passed": bool(share < MISSED_TARGET)})
    rows.append({"section": "biped", "metric": "G1 kinematic walk real time: loop tick compute p50",
                 "value": pct(rt["compute_us"])["p50"], "unit": "us",
                 "anchor": {"name": "500 Hz period", "value": PERIOD_US}})
    rows.append({"section": "biped", "metric": "G1 kinematic walk real time: least planned ZMP margin",
                 "value": rt["zmp_margin_min"] * 100, "unit": "cm"})

    from concurrent.futures import ProcessPoolExecutor

    scenarios = SCENARIOS if not quick else [s for s in SCENARIOS if s[0] in ("vx 0.2 m/s", "standing")][:2]
    args.progress(f"physics in lockstep: {len(scenarios)} runs of {seconds:g} s on 2 processes")
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_lockstep_job, [(s, seconds) for s in scenarios]))
    cpu = sim_s = 0.0
    for s, r in zip(scenarios, results):
        value, unit, ok, target = judge(s, r)
        rows.append({"section": "biped", "metric": f"{MODEL_NAMES[(s[1], s[2])]}, {s[0]}, lockstep: {_measured(s)}",
                     "value": value, "unit": unit, "target": target, "passed": bool(ok)})
        cpu += r["cpu_s"]
        sim_s += r["sim_s"]
    rows.append({"section": "biped", "metric": "biped closed loop in lockstep (controller + physics), one core",
                 "value": sim_s / cpu if cpu else float("nan"), "unit": "x real time"})
    placed = realtime_priority_allowed()
    prio = ("--stream-priority", str(REALTIME_PRIORITY)) if placed else ()
    serve = f"serve --stream-priority {REALTIME_PRIORITY}" if placed else "default serve (SCHED_FIFO not allowed here)"
    runs = [(s, prio, serve, True) for s in (REALTIME if not quick else REALTIME[:1])]
    if placed:   # the default service beside them: reported
        runs += [(s, (), "default serve", False) for s in REALTIME if s[0] == "vx 0.2 m/s" and not quick]
    for s, serve_args, how, judged in runs:
        head = f"{MODEL_NAMES[(s[1], s[2])]}, {s[0]}, real time over Zenoh ({how} + sim processes)"
        try:
            r = realtime_physics(s, seconds, args.progress, serve_args)
        except Exception as exc:
            rows.append({"section": "biped", "metric": f"{head}: failed ({type(exc).__name__}: {exc})",
                         "value": float("nan"), "unit": "%", "target": "runs", "passed": False})
            continue
        value, unit, ok, target = judge(s, r)
        what = _measured(s)
        fell = r["fell"]
        missed = "missed ticks" + ("" if judged or fell is None else f" (fell at {fell:.1f} s)")
        row = {"section": "biped", "metric": f"{head}: {what}" + ("" if judged else " [reported]"),
               "value": value, "unit": unit, "anchor": {"name": missed, "value": r["missed_share"], "unit": "%"}}
        if judged:
            row.update(target=target, passed=bool(ok))
        rows.append(row)
    return rows


if __name__ == "__main__":
    if sys.argv[1:2] == ["sim-child"]:
        sys.path.insert(0, str(ROOT / "service"))
        sys.exit(sim_child(sys.argv[2:]))
    import argparse

    sys.path.insert(0, str(ROOT / "service"))
    ns = argparse.Namespace(quick="--quick" in sys.argv, progress=lambda m: print(m, file=sys.stderr),
                            out=ROOT / "tests" / "bench" / "out")
    for row in run(ns):
        print(row)
