"""The simulator (``wbik sim``'s physics) on one core: how much faster than real time it runs.

Lockstep as the node runs it: per 2 ms control tick one ``command`` and one ``step(0.002)``
(4 physics steps of 0.5 ms; MuJoCo runs the motors' PD inside), for

- the Go1 built from its URDF standing under a constant command (the target row, ≥ 20× real time),
- the same with one ``measure()`` per tick (what ``wbik sim --lockstep`` adds before encoding),
- the same stepping in place (diagonal legs lifted in turn by an open-loop knee sine: contacts
  made and broken every 0.25 s),
- the Go1 with ``collision="feet"`` (legs and trunk for the eye only),
- MuJoCo Menagerie's Go1 (its own servos, soft feet, elliptic cones) as the anchor: a model made by
  others for the same robot, in the same run.

Then the walking controller in physics (``walking_rows``), the deterministic reference of
bench_physics_wire.py: closed-loop lockstep runs of the Go1's envelope (trot at vx 0.3, 0.5, 0.8 m/s, vy 0.2
and 0.3, ωz 1.0 rad/s, walk at vx 0.2) on both Go1 models, with ideal and with degraded measurements
(:data:`DEGRADED`, in simulated time), on a slope and on bumps, judged on the velocity achieved over the last
5 s; straight walks on flat ground (forward on the URDF's model, sideways at 0.2 m/s on both) are also
judged on their sideways drift, as the median over their start and four starts set down 1–10 nm higher
(single runs are a draw: nanometres at the first touch-down change the path).

Speed = simulated time / CPU time of this thread (what one core achieves; time the machine spends
elsewhere does not count); the wall-clock figure of the target row is printed next to it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
MENAGERIE = ROOT / "tests" / "data" / "menagerie_go1"
TARGET = 20.0  # × real time
TICK = 0.002


def speed(sim, seconds: float, *, measure: bool = False, stepping: bool = False) -> tuple[float, float]:
    """(simulated s per CPU s, simulated s per wall s) over ``seconds`` of simulated time."""
    from wbik.core.motor import MotorCommand

    n = sim.n_joints
    q0 = sim.model.q_stand[7:].copy()
    kp, kd = np.full(n, 60.0), np.full(n, 2.0)
    hold = MotorCommand(q0, np.zeros(n), kp, kd, np.zeros(n))
    knees = np.array([i for i, name in enumerate(sim.model.joint_names) if "calf" in name or "KFE" in name])
    diag = np.array([1.0 if name[:2] in ("FL", "RR") else -1.0 for name in sim.model.joint_names])[knees]
    sim.command(hold)
    sim.step(0.3)  # settle
    ticks = int(round(seconds / TICK))
    c0, w0 = time.thread_time(), time.perf_counter()
    for k in range(ticks):
        if stepping:
            q = q0.copy()
            q[knees] -= 0.35 * np.maximum(0.0, diag * np.sin(2 * np.pi * 2.0 * k * TICK))
            sim.command(MotorCommand(q, np.zeros(n), kp, kd, np.zeros(n)))
        else:
            sim.command(hold)
        sim.step(TICK)
        if measure:
            sim.measure()
    cpu, wall = time.thread_time() - c0, time.perf_counter() - w0
    return ticks * TICK / cpu, ticks * TICK / wall


def run(args) -> list[dict]:
    from wbik.sim import PhysicsParams, Simulation, menagerie_model

    seconds = 2.0 if args.quick else 20.0
    rows = []
    args.progress(f"Menagerie Go1 anchor, {seconds:g} s simulated")
    anchor_speed, _ = speed(Simulation(menagerie_model(MENAGERIE)), seconds)
    anchor = {"name": "Menagerie Go1 (servos, soft feet)", "value": anchor_speed}
    args.progress(f"Go1 standing, {seconds:g} s simulated")
    cpu, wall = speed(Simulation.for_robot("go1"), seconds)
    khz = 1e-3 / PhysicsParams().timestep
    rows.append({"section": "physics", "metric": f"sim speed, Go1, lockstep (standing, {khz:g} kHz physics, CPU time)",
                 "value": cpu, "unit": "x",
                 "anchor": anchor, "target": f">= {TARGET:g} x", "passed": bool(cpu >= TARGET)})
    rows.append({"section": "physics", "metric": "sim speed, Go1, lockstep (standing, wall clock)",
                 "value": wall, "unit": "x"})
    args.progress("Go1 standing with a measurement per tick")
    cpu, _ = speed(Simulation.for_robot("go1"), seconds, measure=True)
    rows.append({"section": "physics", "metric": "sim speed, Go1, lockstep with measure() per tick",
                 "value": cpu, "unit": "x", "anchor": anchor})
    args.progress("Go1 stepping in place")
    cpu, _ = speed(Simulation.for_robot("go1"), seconds, stepping=True)
    rows.append({"section": "physics", "metric": "sim speed, Go1, lockstep stepping in place",
                 "value": cpu, "unit": "x", "anchor": anchor})
    args.progress("Go1, feet-only collision")
    cpu, _ = speed(Simulation.for_robot("go1", params=PhysicsParams(collision="feet")), seconds)
    rows.append({"section": "physics", "metric": "sim speed, Go1, lockstep, feet-only collision",
                 "value": cpu, "unit": "x", "anchor": anchor})
    return rows + walking_rows(args)



# -- the walking controller in physics ----------------------------------------------------------
# (name, model, terrain, gait, command, seconds, tolerance on the commanded velocity)
WALKS = [
    ("trot vx 0.3 m/s", "own", "flat", "trot", (0.3, 0.0, 0.0), 8.0, 0.10),
    ("trot vx 0.5 m/s", "own", "flat", "trot", (0.5, 0.0, 0.0), 8.0, 0.10),
    ("trot vx 0.8 m/s", "own", "flat", "trot", (0.8, 0.0, 0.0), 8.0, 0.10),
    ("trot vy 0.3 m/s", "own", "flat", "trot", (0.0, 0.3, 0.0), 8.0, 0.10),
    ("trot vy 0.2 m/s", "own", "flat", "trot", (0.0, 0.2, 0.0), 8.0, 0.10),
    ("trot wz 1.0 rad/s", "own", "flat", "trot", (0.0, 0.0, 1.0), 8.0, 0.10),
    ("walk vx 0.2 m/s", "own", "flat", "walk", (0.2, 0.0, 0.0), 8.0, 0.10),
    ("trot vx 0.3 m/s", "menagerie", "flat", "trot", (0.3, 0.0, 0.0), 8.0, 0.15),
    ("trot vx 0.5 m/s", "menagerie", "flat", "trot", (0.5, 0.0, 0.0), 8.0, 0.15),
    ("trot vx 0.8 m/s", "menagerie", "flat", "trot", (0.8, 0.0, 0.0), 8.0, 0.15),
    ("trot vy 0.3 m/s", "menagerie", "flat", "trot", (0.0, 0.3, 0.0), 8.0, 0.15),
    ("trot vy 0.2 m/s", "menagerie", "flat", "trot", (0.0, 0.2, 0.0), 8.0, 0.15),
    ("trot wz 1.0 rad/s", "menagerie", "flat", "trot", (0.0, 0.0, 1.0), 8.0, 0.15),
    ("walk vx 0.2 m/s", "menagerie", "flat", "walk", (0.2, 0.0, 0.0), 8.0, 0.15),
    ("trot vx 0.3 m/s, 10° slope", "own", "slope:0.1763", "trot", (0.3, 0.0, 0.0), 8.0, 0.20),
    ("trot vx 0.3 m/s, 4 cm bumps", "own", "bumps:0.04", "trot", (0.3, 0.0, 0.0), 8.0, 0.20),
]
DRIFT_PER_5M = 0.05   # m
#: what the bench calls degraded measurements: every one 5 ± 2 ms late, 20 % repeated, 1 % lost
DEGRADED = {"latency": 0.005, "jitter": 0.002, "repeat": 0.2, "drop": 0.01}
START_OFFSETS = (1e-9, 2e-9, 5e-9, 1e-8)  # m: the other starts of a judged drift (the robot set down higher)
PUSH = (2.0, 0.0, 30.0, 0.0, 0.1)  # at t = 2 s, 30 N along +y for 0.1 s
PUSH_RECOVERY = 2.0   # s
BACK_ON_PLAN = 0.025  # m: "back on the plan" = within half the plan's re-anchoring bound (5 cm) of it


def _simulation(model: str, terrain: str):
    from wbik.core.walking import terrain_from_spec
    from wbik.sim import Simulation, menagerie_model

    if model == "menagerie":
        # Menagerie's joints, masses and soft feet, driven as wbik drives a robot (q, q̇, kp, kd, τ)
        return Simulation(menagerie_model(MENAGERIE, terrain_from_spec(terrain), motors="pd"))
    if model == "menagerie_servo":  # the same with its own position servos (kp 100): positions only
        return Simulation(menagerie_model(MENAGERIE, terrain_from_spec(terrain), motors="servo"))
    return Simulation.for_robot("go1", terrain)


def walk(spec, closed_loop: bool = True, motors: str = "pd", push=None, start_dz: float = 0.0,
         degraded: bool = False):
    """One scenario in lockstep: returns the log's summary (and its velocity trace for the plot).
    ``start_dz``: the robot set down that much higher (m), a perturbation of the start; ``degraded``:
    the measurements through :data:`DEGRADED` (in simulated time, still deterministic)."""
    from wbik.core import load_robot
    from wbik.core.walking import BaseCommand, WalkingController, WalkingOptions, terrain_from_spec
    from wbik.sim import Push
    from wbik.sim.link import LinkOptions
    from wbik.sim.lockstep import Lockstep

    name, model, terrain, gait, (vx, vy, wz), seconds, tol = spec
    sim = _simulation(model, terrain)
    options = WalkingOptions(gait=gait, auto_stand=push is None)
    ctl = WalkingController(load_robot("go1"), terrain_from_spec(terrain), options)
    if push is not None:
        ctl.set_gait(gait)
        t, fx, fy, fz, d = push
        sim.add_push(Push(t, (fx, fy, fz), d))
    run = Lockstep(ctl, sim, closed_loop=closed_loop, motors=motors, link=LinkOptions(**DEGRADED) if degraded else None)
    if start_dz:
        q = ctl.q.copy()
        q[2] += start_dz
        sim.reset(q)
    cmd = BaseCommand(vx=vx, vy=vy, wz=wz, gait=gait)
    c0 = time.thread_time()
    log = run.run(seconds, cmd)
    cpu = time.thread_time() - c0
    a = log.arrays()
    out = {"name": name, "model": model, "commanded": [vx, vy, wz],
           "fell": log.fell_at, "cpu_s": cpu, "sim_s": float(a["t"][-1]),
           "t": a["t"][::10].tolist(), "vx": a["velocity"][::10, 0].tolist(),
           "vy": a["velocity"][::10, 1].tolist(), "wz": a["yaw_rate"][::10].tolist()}
    if log.fell_at is None:
        out["achieved"] = log.velocity_heading(5.0).tolist()
        out["drift_per_5m"] = log.lateral_drift(5.0)
        rpy = a["rpy"][-2500:]
        out["roll_rms"] = float(np.sqrt(np.mean(rpy[:, 0] ** 2)))
        out["pitch_rms"] = float(np.sqrt(np.mean(rpy[:, 1] ** 2)))
        if closed_loop:
            out["estimate_velocity_rms"], out["estimate_drift"] = log.estimate_errors(5.0)
    if push is not None:
        off = log.plan_offset()
        t = a["t"]
        before = float(off[(t > 1.0) & (t < push[0])].max())
        after = t >= push[0] + push[4] + PUSH_RECOVERY
        out["offset_before"], out["offset_after"] = before, float(off[after].max()) if after.any() else float("nan")
        out["offset_peak"] = float(off[t >= push[0]].max())
    return out


def _error(r) -> float:
    """Relative error of the achieved velocity along the commanded axis."""
    cmd = np.array(r["commanded"])
    k = int(np.argmax(np.abs(cmd)))
    return float((r["achieved"][k] - cmd[k]) / cmd[k])


def walking_rows(args) -> list[dict]:
    from concurrent.futures import ProcessPoolExecutor

    rows = []
    # (spec, closed loop, motors, push, start raised by (m), degraded measurements)
    jobs = [(s, True, "pd", None, 0.0, False) for s in WALKS]
    jobs += [(s, True, "pd", None, 0.0, True) for s in WALKS if s[2] == "flat"]
    trot_m = next(s for s in WALKS if s[1] == "menagerie" and s[0] == "trot vx 0.3 m/s")
    jobs += [(WALKS[0], False, "position", None, 0.0, False),
             (trot_m[:1] + ("menagerie_servo",) + trot_m[2:], False, "position", None, 0.0, False)]
    push_spec = ("trot in place, 30 N lateral push 0.1 s", "own", "flat", "trot", (0.0, 0.0, 0.0), 6.0, 0.0)
    jobs.append((push_spec, True, "pd", PUSH, 0.0, False))
    if args.quick:
        jobs = [j for j in jobs if j[0][1] == "own" and j[0][0].startswith("trot vx 0.3")] + [jobs[-1]]
    # The drift of a straight walk is judged on several starts: nanometres of difference in where the feet
    # first touch the ground send the trot along another path (0.002–0.085 m per 5 m at vx 0.5).
    offsets = START_OFFSETS[:2] if args.quick else START_OFFSETS
    starts = [(s, dz, deg) for s, closed, _m, push, _dz, deg in jobs if closed and push is None and _judged_drift(s)
              for dz in offsets]
    nm = ", ".join(f"{dz * 1e9:g}" for dz in offsets)
    args.progress(f"walking in physics: {len(jobs) + len(starts)} lockstep runs on 2 processes "
                  f"({len(starts)} of them from starts raised by {nm} nm)")
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_walk_job, jobs + [(s, True, "pd", None, dz, deg) for s, dz, deg in starts]))
    results, perturbed = results[:len(jobs)], results[len(jobs):]
    drifts: dict[tuple[str, str, bool], list[float]] = {}
    for (s, _dz, deg), r in zip(starts, perturbed):
        drifts.setdefault((s[0], s[1], deg), []).append(r["drift_per_5m"] if r["fell"] is None else float("inf"))
    traces = []
    for (spec, closed, _motors, push, _dz, degraded), r in zip(jobs, results):
        name, model, *_ = spec
        tol = spec[6]
        label = f"{name}, {_MODEL_NAMES[model]}" + (", degraded measurements" if degraded else "")
        if push is not None:
            ok = r["fell"] is None and r["offset_after"] <= BACK_ON_PLAN
            rows.append({"section": "physics",
                         "metric": f"{label}: |robot − plan| from {PUSH_RECOVERY:g} s after the push",
                         "value": r.get("offset_after", float("nan")), "unit": "m",
                         "anchor": {"name": "before the push", "value": r["offset_before"]},
                         "target": f"no fall, <= {BACK_ON_PLAN:g} m", "passed": bool(ok)})
            rows.append({"section": "physics", "metric": f"{label}: largest |robot − plan| after the push",
                         "value": r["offset_peak"], "unit": "m"})
            continue
        cmd = r["commanded"]
        k = int(np.argmax(np.abs(cmd)))
        if not closed:
            rows.append({"section": "physics",
                         "metric": f"{label}, open loop (positions only, servos kp 100): achieved speed",
                         "value": r["achieved"][k] if not r["fell"] else float("nan"), "unit": "m/s",
                         "anchor": {"name": "commanded", "value": cmd[k]}})
            continue
        traces.append((label, r))
        if r["fell"] is not None:
            rows.append({"section": "physics", "metric": f"{label}: velocity error (fell at {r['fell']:.2f} s)",
                         "value": float("nan"), "unit": "%", "target": f"within {tol:.0%}, no fall", "passed": False})
            continue
        err = _error(r)
        ok = abs(err) <= tol
        straight = bool(cmd[0] or cmd[1]) and not cmd[2]
        judged_drift = _judged_drift(spec)
        all_drifts = [r["drift_per_5m"], *drifts.get((name, model, degraded), [])] if judged_drift else []
        if judged_drift:
            yaw_ok = abs(r["achieved"][2]) <= 0.1 * max(abs(cmd[0]), abs(cmd[1]))  # rad/s against m/s: "little turning"
            ok = ok and float(np.median(all_drifts)) <= DRIFT_PER_5M and yaw_ok
        extra = (f", median drift of {len(all_drifts)} starts <= {DRIFT_PER_5M:g} m / 5 m, |wz| small"
                 if judged_drift else "")
        target = f"within {tol:.0%}{extra}, no fall"
        rows.append({"section": "physics", "metric": f"{label}: velocity error (last 5 s)",
                     "value": 100 * err, "unit": "%",
                     "anchor": {"name": "achieved", "value": r["achieved"][k], "unit": "rad/s" if k == 2 else "m/s"},
                     "target": target, "passed": bool(ok)})
        if straight:
            rows.append({"section": "physics", "metric": f"{label}: sideways drift per 5 m travelled",
                         "value": r["drift_per_5m"], "unit": "m"})
            if len(all_drifts) > 1:
                rows.append({"section": "physics",
                             "metric": f"{label}: sideways drift per 5 m, median of {len(all_drifts)} starts "
                                       f"(range {min(all_drifts):.3f}–{max(all_drifts):.3f} m)",
                             "value": float(np.median(all_drifts)), "unit": "m",
                             "anchor": {"name": "this start", "value": r["drift_per_5m"]}})
            rows.append({"section": "physics", "metric": f"{label}: yaw rate (last 5 s)",
                         "value": r["achieved"][2], "unit": "rad/s"})
        rows.append({"section": "physics", "metric": f"{label}: estimator velocity error rms",
                     "value": r["estimate_velocity_rms"],
                     "unit": "m/s", "anchor": {"name": "position drift", "value": r["estimate_drift"], "unit": "m"}})
    cpu = sum(r["cpu_s"] for r in results)
    sim_s = sum(r["sim_s"] for r in results)
    rows.append({"section": "physics",
                 "metric": "closed loop in lockstep (controller + estimator + feedforward + physics), one core",
                 "value": sim_s / cpu, "unit": "x real time"})
    out = getattr(args, "out", None)
    if out is not None and traces:
        _plot(Path(out) / "physics_velocity.png", traces)
    return rows


_MODEL_NAMES = {"own": "own Go1 model", "menagerie": "Menagerie Go1",
                "menagerie_servo": "Menagerie Go1 (its own servos)"}


def _walk_job(job):
    return walk(*job)


def _judged_drift(spec) -> bool:
    """A straight walk on flat ground: its sideways drift is a target (forward on the URDF's model; sideways at
    0.2 m/s on both)."""
    name, model, terrain, _gait, (vx, vy, wz), *_ = spec
    if terrain != "flat" or wz or not (vx or vy):
        return False
    return model == "own" or name == "trot vy 0.2 m/s"


def _plot(path: Path, traces) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(traces)
    cols = 3
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 2.8 * rows), squeeze=False)
    for ax, (label, r) in zip(axes.flat, traces):
        t = np.array(r["t"])
        cmd = r["commanded"]
        for key, k, color in (("vx", 0, "C0"), ("vy", 1, "C1"), ("wz", 2, "C2")):
            if cmd[k] or key == "vx":
                ax.plot(t, r[key], color=color, lw=0.8, label=f"{key} achieved")
                ax.axhline(cmd[k], color=color, ls="--", lw=0.8, label=f"{key} commanded")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=6, loc="lower right")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle("Go1 walking in MuJoCo, closed loop: base velocity (world axes; wz in rad/s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)

if __name__ == "__main__":
    import argparse

    sys.path.insert(0, str(ROOT / "service"))
    ns = argparse.Namespace(quick="--quick" in sys.argv, progress=lambda m: print(m, file=sys.stderr),
                            out=ROOT / "tests" / "bench" / "out")
    for r in run(ns):
        print(r)
