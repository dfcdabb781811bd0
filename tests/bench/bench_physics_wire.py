"""The walking controller judged as a robot runs it: `wbik serve` and `wbik sim` as separate processes, in
real time over Zenoh, with the measurements ideal and degraded as a network degrades them.

For every scenario of the Go1's envelope (trot at vx 0.3, 0.5, 0.8 m/s, vy 0.3, ωz 1.0 rad/s, walk at
vx 0.2; sideways at 0.2 for the drift) on both Go1 models (wbik's own from the URDF, MuJoCo Menagerie's
driven through PD motors), and both links (ideal; degraded: every measurement 5 ± 2 ms late, 20 %
repeated, 1 % lost): a fresh default `wbik serve`, a `wbik sim --record` (the robot: physics in real time,
its ground truth recorded), `wbik walk` for 10 s then 2.5 s standing. From the truth record
(wbik.sim.analysis): the velocity over the last 7 s of the walk, the drift per 5 m, the attitude rms, the
trunk height above its feet, the swing apexes, falls; standing after the stop: attitude and height; from
the service's last RobotState: the share of ticks that fused a fresh measurement. And a 50 N × 0.1 s
lateral push while trotting at 0.3 m/s, on both models, degraded link.

Targets (the bench exits non-zero when one is missed): velocity within 10 % (URDF model) / 15 %
(Menagerie's), no fall, in every scenario and link; standing attitude within 0.02 rad and trunk height
within 5 mm of the plan, swing apex within 10 mm of the planned 80 mm, on both models (trot 0.5 m/s,
degraded link); sideways drift at vy 0.2 below 5 cm per 5 m on Menagerie's model, across the line the
walk started on (the heading the robot stood in before it: the lockstep rows' rule), with the trunk's mean
heading within 1° of that start heading; the push survived.
The lockstep in-process rows of bench_physics.py are the deterministic reference.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
MENAGERIE = ROOT / "tests" / "data" / "menagerie_go1"
WALK_S = 10.0         # the commanded walk
SETTLE_S = 3.0        # of it not judged (acceleration, first strides)
STAND_S = 2.5         # standing after the stop before the robot is stopped
PUSH = "8,0,50,0,0.1"  # sim time 8 s (the walk runs from about 2 s): 50 N along +y for 0.1 s

SCENARIOS = [  # name, gait, (vx, vy, wz)
    ("trot vx 0.3", "trot", (0.3, 0.0, 0.0)),
    ("trot vx 0.5", "trot", (0.5, 0.0, 0.0)),
    ("trot vx 0.8", "trot", (0.8, 0.0, 0.0)),
    ("trot vy 0.3", "trot", (0.0, 0.3, 0.0)),
    ("trot wz 1.0", "trot", (0.0, 0.0, 1.0)),
    ("walk vx 0.2", "walk", (0.2, 0.0, 0.0)),
    ("trot vy 0.2", "trot", (0.0, 0.2, 0.0)),
]
MODELS = {"own": ("own Go1 model", [], 0.10),
          "menagerie": ("Menagerie Go1", ["--menagerie", str(MENAGERIE), "--menagerie-motors", "pd"], 0.15)}
LINKS = {"ideal": [], "degraded": ["--latency", "5", "--jitter", "2", "--repeat", "0.2", "--drop", "0.01"]}
LINK_NAMES = {"ideal": "ideal measurements", "degraded": "measurements 5±2 ms late, 20 % repeated, 1 % lost"}
DRIFT_PER_5M = 0.05
STAND_ATTITUDE = 0.02
STAND_HEIGHT = 0.005
APEX_TOL = 0.010
SIM_RATE = 500.0      # wbik sim's loop (Hz): its periods
HEADING_TOL = math.radians(1.0)  # the trunk's mean yaw from its start heading, walking straight


def _wbik(*args: str) -> list[str]:
    return [sys.executable, "-m", "wbik_client.cli", *args]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "service"), str(ROOT / "clients")]
                                        + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def _free_endpoint() -> str:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout: float = 20.0) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class _States:
    """The service's RobotState, watched from a client session: the latest, and whether it said FALLEN."""

    def __init__(self, endpoint: str):
        import zenoh

        from wbik.v1 import stream_pb2

        from wbik_client import protocol

        self._cls = stream_pb2.RobotState
        self.session = zenoh.open(protocol.client_config([endpoint], None))
        self.latest = None
        self.fallen = False
        self.closed = threading.Event()
        self._sub = self.session.declare_subscriber(protocol.state("go1"), self._on)

    def _on(self, sample) -> None:
        from wbik.v1 import stream_pb2

        m = self._cls.FromString(sample.payload.to_bytes())
        self.latest = m
        if m.mode == stream_pb2.LOOP_MODE_CLOSED:
            self.closed.set()
        self.fallen |= m.mode == stream_pb2.LOOP_MODE_FALLEN

    def close(self) -> None:
        self.session.close()


def run_one(model: str, link: str, gait: str, cmd: tuple[float, float, float], work: Path,
            push: str | None = None) -> dict:
    """One scenario in separate processes; the truth record and the service's view of it."""
    from wbik.sim.analysis import Trace

    endpoint, env = _free_endpoint(), _env()
    record = work / f"{model}-{link}-{gait}-{cmd[0]:g}-{cmd[1]:g}-{cmd[2]:g}{'-push' if push else ''}.npz"
    serve = subprocess.Popen(_wbik("serve", "--listen", endpoint, "--log-dir", str(work / "logs")), env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    for line in serve.stdout:
        lines.append(line)
        if line.startswith("wbik: serving"):
            break
    else:
        raise RuntimeError("wbik serve did not start:\n" + "".join(lines))
    threading.Thread(target=serve.stdout.read, daemon=True).start()
    states = _States(endpoint)
    sim = walk = None
    try:
        sim_args = ["sim", "--connect", endpoint, "--view", "none", "--record", str(record),
                    *MODELS[model][1], *LINKS[link], *(["--push", push] if push else [])]
        sim = subprocess.Popen(_wbik(*sim_args), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        if not states.closed.wait(30.0):
            raise RuntimeError(f"the loop never closed on the simulated robot ({model}, {link})")
        vx, vy, wz = cmd
        walk = subprocess.run(_wbik("walk", "--connect", endpoint, "--no-progress", "--gait", gait,
                                    "--vx", repr(vx), "--vy", repr(vy), "--wz", repr(wz), "--duration", repr(WALK_S)),
                              env=env, capture_output=True, text=True, timeout=WALK_S + 60)
        last = states.latest
        time.sleep(STAND_S)
    finally:
        if sim is not None:
            _stop(sim)
        states.close()
        _stop(serve)
    if walk.returncode not in (0, 1):
        raise RuntimeError(f"wbik walk failed ({walk.returncode}): {walk.stdout}{walk.stderr}")
    tr = Trace.load(record)
    overrun = re.search(r"(\d+) periods overrun", sim.stdout.read() if sim.stdout else "")
    ms = last.measurement
    out = {"fell": tr.fell_at(), "fallen_reported": states.fallen,
           "fresh": ms.fused_ticks / max(1, ms.fused_ticks + ms.propagated_ticks),
           "repeated": ms.repeated, "out_of_order": ms.out_of_order, "lost": ms.lost, "stale": ms.stale,
           "missed": last.timing.missed_total / max(1, last.timing.missed_total + last.timing.ticks_total),
           # the robot's own loop late (a busy machine): its physics ran on with the last command, unmeasured
           "sim_overrun": (int(overrun.group(1)) / max(1.0, float(tr.t[-1] - tr.t[0]) * SIM_RATE)
                           if overrun else math.nan)}
    speed = np.linalg.norm(tr.velocity[:, :2], axis=1) + 0.2 * np.abs(tr.yaw_rate)
    moving = np.flatnonzero(speed > 0.05)
    t0 = float(tr.t[moving[0]]) if len(moving) else float(tr.t[0])
    seg = tr.between(t0 + SETTLE_S, t0 + WALK_S)
    span = float(seg.t[-1] - seg.t[0]) if len(seg.t) > 1 else 0.0
    if out["fell"] is None and span > 1.0:
        v = seg.velocity_heading(span)
        k = int(np.argmax(np.abs(cmd)))
        straight = bool(cmd[0] or cmd[1]) and not cmd[2]
        h0 = tr.heading_at(t0)  # standing, before the walk: the line it was told to walk along
        out.update(achieved=v.tolist(), error=float((v[k] - cmd[k]) / cmd[k]),
                   drift=seg.lateral_drift(cmd[:2], span, heading=h0) if straight else math.nan,
                   heading_error=seg.heading_error(h0, span) if straight else math.nan,
                   attitude_rms=seg.attitude(span)[0], height=seg.trunk_height(span),
                   apex=float(np.median(seg.swing_apexes())) if len(seg.swing_apexes()) else math.nan)
        stand = tr.between(float(tr.t[-1]) - 1.0, float(tr.t[-1]))
        out.update(stand_attitude=float(np.abs(stand.rpy[:, :2]).max()), stand_height=stand.trunk_height(1.0))
    return out


def _plan_height() -> float:
    """The trunk's planned height above its feet's centres (the standing pose of the URDF)."""
    from wbik.core import load_robot
    from wbik.core.walking import WalkingController

    return WalkingController(load_robot("go1")).stand_height


def run(args) -> list[dict]:
    from wbik.core import load_robot
    from wbik.core.walking import WalkingController

    plan_h, apex = _plan_height(), WalkingController(load_robot("go1")).apex_height  # the swing clearance in force
    jobs = [(m, lk, name, gait, cmd, None) for name, gait, cmd in SCENARIOS for m in MODELS for lk in LINKS]
    jobs += [(m, "degraded", "trot vx 0.3, 50 N push", "trot", (0.3, 0.0, 0.0), PUSH) for m in MODELS]
    if args.quick:
        jobs = [j for j in jobs if j[2] == "trot vx 0.5" and j[1] == "degraded"]
    rows = []
    with tempfile.TemporaryDirectory(prefix="wbik-wire-") as tmp:
        work = Path(tmp)
        for i, (model, link, name, gait, cmd, push) in enumerate(jobs, 1):
            args.progress(f"over the wire {i}/{len(jobs)}: {name}, {MODELS[model][0]}, {link}")
            r = run_one(model, link, gait, cmd, work, push)
            label = f"wire, {MODELS[model][0]}, {LINK_NAMES[link]}: {name}"
            tol = MODELS[model][2]
            fell = r["fell"] is not None
            if push:
                rows.append({"section": "physics-wire", "metric": f"{label}: survived",
                             "value": 0.0 if fell else 1.0, "unit": "", "target": "no fall", "passed": not fell})
                continue
            if fell or "error" not in r:
                rows.append({"section": "physics-wire", "metric": f"{label}: velocity error (fell at "
                             f"{r['fell']} s, fall reported {r['fallen_reported']})", "value": math.nan, "unit": "%",
                             "target": f"within {tol:.0%}, no fall", "passed": False})
                continue
            ok = abs(r["error"]) <= tol
            rows.append({"section": "physics-wire", "metric": f"{label}: velocity error (last {WALK_S - SETTLE_S:g} s)",
                         "value": 100 * r["error"], "unit": "%",
                         "anchor": {"name": "achieved", "value": max(r["achieved"], key=abs),
                                    "unit": "rad/s" if int(np.argmax(np.abs(r["achieved"]))) == 2 else "m/s"},
                         "target": f"within {tol:.0%}, no fall", "passed": ok})
            rows.append({"section": "physics-wire", "metric": f"{label}: attitude rms walking, trunk above its feet "
                         f"{1e3 * (r['height'] - plan_h):+.1f} mm, swing apex {1e3 * r['apex']:.0f} mm, ticks fusing "
                         f"a fresh measurement {100 * r['fresh']:.0f} %, stale {r['stale']}, missed ticks "
                         f"{100 * r['missed']:.2f} %, robot loop's periods overrun {100 * r['sim_overrun']:.2f} %",
                         "value": r["attitude_rms"], "unit": "rad"})
            if not math.isnan(r["drift"]):
                judged = model == "menagerie" and name == "trot vy 0.2"
                row = {"section": "physics-wire", "metric": f"{label}: sideways drift per 5 m, across the line it "
                       "started on", "value": r["drift"], "unit": "m"}
                turn = {"section": "physics-wire", "metric": f"{label}: heading held, mean yaw minus the heading it "
                        "started in", "value": math.degrees(r["heading_error"]), "unit": "°"}
                if judged:
                    row.update(target=f"< {DRIFT_PER_5M:g} m", passed=bool(r["drift"] < DRIFT_PER_5M))
                    turn.update(target=f"within {math.degrees(HEADING_TOL):g}°",
                                passed=bool(abs(r["heading_error"]) <= HEADING_TOL))
                rows += [row, turn]
            if name == "trot vx 0.5" and link == "degraded":
                stand_err = r["stand_height"] - plan_h
                rows.append({"section": "physics-wire", "metric": f"{label}: standing after the stop, largest "
                             "|roll|, |pitch|", "value": r["stand_attitude"], "unit": "rad",
                             "target": f"<= {STAND_ATTITUDE:g} rad", "passed": r["stand_attitude"] <= STAND_ATTITUDE})
                rows.append({"section": "physics-wire", "metric": f"{label}: standing trunk above its feet, minus "
                             "the plan", "value": 1e3 * stand_err, "unit": "mm",
                             "target": f"within {1e3 * STAND_HEIGHT:g} mm", "passed": abs(stand_err) <= STAND_HEIGHT})
                rows.append({"section": "physics-wire", "metric": f"{label}: swing apex (median), planned "
                             f"{1e3 * apex:g} mm", "value": 1e3 * r["apex"], "unit": "mm",
                             "target": f"within {1e3 * APEX_TOL:g} mm", "passed": abs(r["apex"] - apex) <= APEX_TOL})
    return rows


if __name__ == "__main__":
    import argparse

    sys.path.insert(0, str(ROOT / "service"))
    sys.path.insert(0, str(ROOT / "clients"))
    ns = argparse.Namespace(quick="--quick" in sys.argv, progress=lambda m: print(m, file=sys.stderr))
    for row in run(ns):
        print(row)
