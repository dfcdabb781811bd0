"""The quadrupeds other than the Go1 (go2, a1, solo12, anymal_c) walking in physics.

Each one's MuJoCo model is built from its URDF (``Simulation.for_robot``) and driven by the walking
controller with its defaults, closed on the simulator's measurements, in lockstep (deterministic, in
process): the Go1's envelope — trot at vx 0.3, 0.5 and 0.8 m/s, vy 0.2 m/s, ωz 1.0 rad/s, the walk gait at
vx 0.2 m/s — 8 s each, judged on the velocity over the last 5 s (within 15 %, no fall, heading held on the
straight walks) against the command as the gait's envelope scales it (``command_scale``: a robot whose hips
cannot go that fast is asked less, documented). The Go1's own rows, over the wire too, are in
bench_physics.py and bench_physics_wire.py.
"""

from __future__ import annotations

import time

import numpy as np

ROBOTS = ("go2", "a1", "solo12", "anymal_c")
# (name, gait, (vx, vy, wz))
SCENARIOS = [
    ("trot vx 0.3 m/s", "trot", (0.3, 0.0, 0.0)),
    ("trot vx 0.5 m/s", "trot", (0.5, 0.0, 0.0)),
    ("trot vx 0.8 m/s", "trot", (0.8, 0.0, 0.0)),
    ("trot vy 0.2 m/s", "trot", (0.0, 0.2, 0.0)),
    ("trot wz 1.0 rad/s", "trot", (0.0, 0.0, 1.0)),
    ("walk vx 0.2 m/s", "walk", (0.2, 0.0, 0.0)),
]
SECONDS = 8.0
TOLERANCE = 0.15
#: a straight walk that turns more than this (rad) over its last 5 s has lost its heading
MAX_HEADING_CHANGE = 0.15


def one(job: tuple[str, str, str, tuple[float, float, float], float]) -> dict:
    from wbik.core import load_robot
    from wbik.core.walking import BaseCommand, WalkingController, WalkingOptions
    from wbik.sim import Simulation
    from wbik.sim.lockstep import Lockstep

    robot, name, gait, (vx, vy, wz), seconds = job
    ctl = WalkingController(load_robot(robot), None, WalkingOptions(gait=gait))
    run = Lockstep(ctl, Simulation.for_robot(robot))
    c0 = time.thread_time()
    log = run.run(seconds, BaseCommand(vx=vx, vy=vy, wz=wz, gait=gait))
    out = {"robot": robot, "name": name, "commanded": [vx, vy, wz], "scale": float(ctl.command_scale),
           "fell": log.fell_at, "cpu_s": time.thread_time() - c0, "sim_s": seconds}
    if log.fell_at is None:
        out["achieved"] = log.velocity_heading(5.0).tolist()
        yaw = np.unwrap(log.trace().rpy[log.window(5.0), 2])
        out["heading_change"] = float(yaw[-1] - yaw[0])
    return out


def run(args) -> list[dict]:
    from concurrent.futures import ProcessPoolExecutor

    seconds = 4.0 if args.quick else SECONDS
    scenarios = SCENARIOS[:1] if args.quick else SCENARIOS
    jobs = [(r, n, g, c, seconds) for r in ROBOTS for n, g, c in scenarios]
    args.progress(f"{len(jobs)} lockstep walks of {seconds:g} s on 2 processes ({', '.join(ROBOTS)})")
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one, jobs))
    rows = []
    for r in results:
        label = f"{r['robot']}, {r['name']}, lockstep"
        cmd = np.array(r["commanded"]) * r["scale"]
        k = int(np.argmax(np.abs(cmd)))
        target = f"within {TOLERANCE:.0%} of the command in the envelope, no fall"
        if r["fell"] is not None:
            rows.append({"section": "quadrupeds", "metric": f"{label}: velocity error (fell at {r['fell']:.2f} s)",
                         "value": float("nan"), "unit": "%", "target": target, "passed": False})
            continue
        err = (r["achieved"][k] - cmd[k]) / cmd[k]
        ok = abs(err) <= TOLERANCE
        if k != 2:
            ok = ok and abs(r["heading_change"]) <= MAX_HEADING_CHANGE
            target += f", heading within {MAX_HEADING_CHANGE:g} rad"
        scaled = f" (the envelope asks {r['scale']:.2f} of it)" if r["scale"] < 1.0 else ""
        rows.append({"section": "quadrupeds", "metric": f"{label}: velocity error (last 5 s){scaled}",
                     "value": 100 * err, "unit": "%",
                     "anchor": {"name": "achieved", "value": r["achieved"][k], "unit": "rad/s" if k == 2 else "m/s"},
                     "target": target, "passed": bool(ok)})
        if k != 2:
            rows.append({"section": "quadrupeds", "metric": f"{label}: heading change over the last 5 s",
                         "value": r["heading_change"], "unit": "rad"})
    cpu, sim_s = sum(r["cpu_s"] for r in results), sum(r["sim_s"] for r in results)
    rows.append({"section": "quadrupeds", "metric": "closed loop in lockstep, these robots, one core",
                 "value": sim_s / cpu, "unit": "x real time"})
    return rows
