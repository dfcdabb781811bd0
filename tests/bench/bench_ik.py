"""IK speed and reach, against placo and pink measured in the same run.

Two sections:

* ``ik step`` — one IK step on the Go1 stance problem (four feet held where they stand, base target
  3 cm below the standing pose, posture regularisation 1e-4, joint position limits), kinematics,
  QP and the integrated configuration included, every library from the same configuration every
  time: wbik's ``IKSolver.step``, placo's ``KinematicsSolver.solve(True)`` and ``pink.solve_ik``
  with proxqp, daqp and osqp. Two problems: *as served* from the standing pose (no bound is
  active, so wbik takes its exact shortcut and calls no solver), and *solver called*: from a
  crouched pose with every knee 1 mrad from its limit and the base target 4 cm lower still, so
  the knees' bounds are active and every library's QP solver runs (wbik's shortcut sees the
  violated bound and calls the backend; a third wbik row forces the backend on the served
  problem too). Timed in interleaved rounds so that machine noise hits all alike. Targets: as
  served ≤ 2 × placo; solver called ≤ 3 × placo; ≥ 5 × faster than pink with the same backend.
* ``ik one-shot`` — the one-shot calls against the held solver they stand for, on the served
  stance problem, interleaved: ``solve_ik(config, tasks)`` against ``IKSolver.step(q)`` (one step),
  and ``solve(robot, problem)`` against a held ``IKSolver.solve(seed, options)`` (a whole solve, its
  warm start dropped as ``solve`` drops it). Target: each ≤ 1.5 × the held solver's p50.
* ``ik reach`` — 200 whole-body Go1 targets (feet placed by FK of random in-limit joint
  configurations, base at its standing pose; seeded), tolerance 1e-5 m, from the standing pose:
  the share reached (every foot and the base within tolerance) and time per target for wbik
  with multistart (``restarts`` ≤ 50, proxqp and daqp), wbik's local solve alone (the default
  options), and placo and pink iterating at most 100 steps. Target: wbik ≥ 99 %.

Run alone: ``.venv/bin/python tests/bench/bench_ik.py [--quick]``.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

SECTION_STEP = "ik step"
SECTION_ONESHOT = "ik one-shot"
SECTION_REACH = "ik reach"
ONESHOT_TARGET = 1.5
STANCE_DROP = 0.03
POSTURE_WEIGHT = 1e-4
DAMPING = 1e-6
TOLERANCE = 1e-5
REACH_SEED = 2024
RESTARTS = 50


def _robot():
    from wbik.core import load_robot

    return load_robot("go1")


def stance_targets(robot):
    from wbik.core import Configuration

    stand = Configuration(robot, robot.q_stand)
    feet = {f: stand.position(f) for f in robot.feet}
    base = robot.q_stand[:3] + np.array([0.0, 0.0, -STANCE_DROP])
    return feet, base, np.array([0.0, 0.0, 0.0, 1.0])


def reach_targets(robot, n: int, seed: int = REACH_SEED):
    """``n`` foot-target sets: FK of random in-limit joint configurations with the base at stance."""
    from wbik.core import Configuration

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c = Configuration(robot, robot.random_q(rng))
        out.append({f: c.position(f) for f in robot.feet})
    return out


# -- wbik -------------------------------------------------------------------------------------
def wbik_problem(robot, feet, base_pos, base_quat, **opts):
    from wbik.core.problem import BaseTarget, FrameTarget, IKOptions, IKProblem

    options = IKOptions(damping=DAMPING, posture_weight=POSTURE_WEIGHT, **opts)
    return IKProblem(feet=[FrameTarget(f, p) for f, p in feet.items()],
                     base=BaseTarget(base_pos, base_quat), options=options)


class WbikStep:
    """``IKSolver.step(q)`` on the stance problem: kinematics, the QP, its solution and q ⊕ Δq."""

    def __init__(self, robot, feet, base_pos, base_quat, backend="daqp", shortcut=True, q0=None):
        from wbik.core import IKSolver

        self.q0 = robot.q_stand.copy() if q0 is None else np.asarray(q0, dtype=float).copy()
        problem = wbik_problem(robot, feet, base_pos, base_quat)
        self.solver = IKSolver(robot, problem.tasks(robot), damping=DAMPING, backend=backend, shortcut=shortcut)

    def __call__(self):
        return self.solver.step(self.q0)


# -- placo ------------------------------------------------------------------------------------
def placo_urdf(robot) -> str:
    """The robot's URDF without visual/collision elements (placo loads meshes otherwise)."""
    text = Path(robot.urdf_path).read_text()
    text = re.sub(r"<visual\b.*?</visual>|<collision\b.*?</collision>", "", text, flags=re.S)
    with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as f:
        f.write(text)
    return f.name


class PlacoIK:
    """placo's KinematicsSolver on the same tasks: position tasks on the feet, a frame task on the
    base, a regularisation task and joint limits."""

    def __init__(self, robot, feet, base_pos, base_quat, urdf=None):
        import pinocchio as pin
        import placo

        self.robot = robot
        self.pr = placo.RobotWrapper(urdf or placo_urdf(robot), placo.Flags.ignore_collisions)
        names = list(self.pr.joint_names())
        if names != robot.joint_names:
            raise RuntimeError(f"placo joint order {names} differs from wbik's {robot.joint_names}")
        self.solver = placo.KinematicsSolver(self.pr)
        self.solver.mask_fbase(False)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(False)
        self.feet = {}
        for f, p in feet.items():
            t = self.solver.add_position_task(f, np.asarray(p, dtype=float))
            t.configure(f, "soft", 1.0)
            self.feet[f] = t
        q = np.asarray(base_quat, dtype=float)
        T = pin.SE3(pin.Quaternion(q[3], q[0], q[1], q[2]).matrix(), np.asarray(base_pos, dtype=float)).homogeneous
        self.base = self.solver.add_frame_task(robot.base_frame, T)
        self.base.configure("base", "soft", 1.0, 1.0)
        reg = self.solver.add_regularization_task(POSTURE_WEIGHT**2)
        self.reg = reg
        self.reset(robot.q_stand)

    def set_feet(self, feet):
        for f, p in feet.items():
            self.feet[f].target_world = np.asarray(p, dtype=float)

    def reset(self, q):
        self.pr.state.q = np.asarray(q, dtype=float).copy()
        self.pr.update_kinematics()

    def step(self, q0):
        self.pr.state.q = q0
        self.pr.update_kinematics()
        self.solver.solve(True)

    def error(self) -> float:
        """The largest distance of a foot, or of the base origin, from its target (m)."""
        feet = max(
            float(np.linalg.norm(self.pr.get_T_world_frame(f)[:3, 3] - t.target_world)) for f, t in self.feet.items())
        base = float(
            np.linalg.norm(self.pr.get_T_world_frame(self.robot.base_frame)[:3, 3] - self.base.position().target_world))
        return max(feet, base)


# -- pink -------------------------------------------------------------------------------------
class PinkIK:
    def __init__(self, robot, feet, base_pos, base_quat, solver="proxqp"):
        import pink
        import pinocchio as pin

        self.pink = pink
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.config = pink.Configuration(self.model, self.data, robot.q_stand.copy())
        self.solver = solver
        self.feet = {}
        for f, p in feet.items():
            t = pink.FrameTask(f, position_cost=1.0, orientation_cost=0.0)
            t.set_target(pin.SE3(np.eye(3), np.asarray(p, dtype=float)))
            self.feet[f] = t
        q = np.asarray(base_quat, dtype=float)
        self.base = pink.FrameTask(robot.base_frame, position_cost=1.0, orientation_cost=1.0)
        self.base.set_target(pin.SE3(pin.Quaternion(q[3], q[0], q[1], q[2]).matrix(),
                                     np.asarray(base_pos, dtype=float)))
        self.posture = pink.PostureTask(cost=POSTURE_WEIGHT**2)
        self.posture.set_target(robot.q_stand.copy())
        self.tasks = [*self.feet.values(), self.base, self.posture]

    def set_feet(self, feet):
        import pinocchio as pin

        for f, p in feet.items():
            self.feet[f].set_target(pin.SE3(np.eye(3), np.asarray(p, dtype=float)))

    def velocity(self, q):
        self.config.update(q)
        return self.pink.solve_ik(self.config, self.tasks, 1.0, solver=self.solver, damping=DAMPING, safety_break=False)

    def error(self, q) -> float:
        """The largest distance of a foot, or of the base origin, from its target (m)."""
        self.config.update(q)
        tasks = [*self.feet.items(), (self.robot.base_frame, self.base)]
        return max(
            float(
                np.linalg.norm(
                    self.config.get_transform_frame_to_world(f).translation - t.transform_target_to_world.translation
                )
            )
            for f, t in tasks
        )


# -- timing -----------------------------------------------------------------------------------
def interleaved(fns: dict, n: int, rounds: int = 50) -> dict[str, list[float]]:
    """Time each callable ``n`` times (µs per call), in ``rounds`` interleaved blocks."""
    out = {k: [] for k in fns}
    for f in fns.values():  # warm up
        for _ in range(20):
            f()
    per = max(1, n // rounds)
    for _ in range(rounds):
        for k, f in fns.items():
            lat = out[k]
            for _ in range(per):
                t = time.perf_counter()
                f()
                lat.append((time.perf_counter() - t) * 1e6)
    return out


def crouched(robot):
    """The solver-called problem: knees 1 mrad from full flexion, feet where they then stand, the
    base target 4 cm below the base. (The knee joints of the Go1 are the ``calf`` joints.)"""
    from wbik.core import Configuration

    q = robot.q_stand.copy()
    for k, name in enumerate(robot.joint_names):
        if name.endswith("calf_joint"):
            q[robot.idx_q[k]] = robot.q_min[k] + 1e-3
    c = Configuration(robot, q)
    low = min(c.position(f)[2] for f in robot.feet)
    q[2] -= low  # feet on the ground again
    c = Configuration(robot, q)
    feet = {f: c.position(f) for f in robot.feet}
    return q, feet, q[:3] + np.array([0.0, 0.0, -0.04]), q[3:7].copy()


def step_rows(quick: bool, progress=print) -> list[dict]:
    from harness import pct

    robot = _robot()
    problems = {"as served": (robot.q_stand.copy(), *stance_targets(robot)), "solver called": crouched(robot)}
    fns, pinks, steppers = {}, {}, {}
    for label, (q0, feet, base_pos, base_quat) in problems.items():
        placo_ik = PlacoIK(robot, feet, base_pos, base_quat)
        fns[f"{label}: placo KinematicsSolver"] = (lambda p=placo_ik, q=q0: p.step(q.copy()))
        for backend in ("daqp", "proxqp", "osqp"):
            w = WbikStep(robot, feet, base_pos, base_quat, backend, q0=q0)
            steppers[(label, backend)] = w
            fns[f"{label}: wbik ({backend})"] = w
            p = PinkIK(robot, feet, base_pos, base_quat, backend)
            pinks[(label, backend)] = (p, q0)
            fns[f"{label}: pink ({backend})"] = (lambda p=p, q=q0: p.velocity(q))
    q0, feet, base_pos, base_quat = problems["as served"]
    for backend in ("daqp", "proxqp"):
        forced = WbikStep(robot, feet, base_pos, base_quat, backend, shortcut=False)
        fns[f"as served, backend forced: wbik ({backend})"] = forced
        steppers[("forced", backend)] = forced
    # what each wbik row really does: the served problem takes the shortcut, the others call the backend
    for (label, backend), w in steppers.items():
        w.solver.solver_calls = 0
        step = w()
        called = w.solver.solver_calls > 0
        if called != (label != "as served") or step.failed:
            raise RuntimeError(f"bench ik step: wbik {label} ({backend}) {'called' if called else 'did not call'} the "
                               f"backend{': ' + step.message if step.failed else ''}")
    n = 2000 if quick else 20000
    progress(f"one step, {len(fns)} variants × {n} calls, interleaved")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lat = interleaved(fns, n)
    med = {k: pct(v)["p50"] for k, v in lat.items()}
    p99 = {k: pct(v)["p99"] for k, v in lat.items()}
    rows = []
    for k in fns:
        rows.append({"section": SECTION_STEP, "metric": f"p50 step, {k}",
                     "value": med[k], "unit": "us", "samples": lat[k][:5000]})
        rows.append({"section": SECTION_STEP, "metric": f"p99 step, {k}", "value": p99[k], "unit": "us"})
    for label, limit in (("as served", 2.0), ("solver called", 3.0)):
        placo = med[f"{label}: placo KinematicsSolver"]
        ours = med[f"{label}: wbik (daqp)"]
        ratio = ours / placo
        rows.append({"section": SECTION_STEP, "metric": f"{label}: wbik (daqp) / placo (p50)",
                     "value": ratio, "unit": "x",
                     "anchor": {"name": "placo p50", "value": placo, "unit": "us"},
                     "target": f"<= {limit:g}", "passed": ratio <= limit})
        for backend in ("daqp", "proxqp", "osqp"):
            speedup = med[f"{label}: pink ({backend})"] / med[f"{label}: wbik ({backend})"]
            rows.append({"section": SECTION_STEP, "metric": f"{label}: pink / wbik, {backend} (p50)",
                         "value": speedup, "unit": "x",
                         "anchor": {"name": f"pink {backend} p50", "value": med[f"{label}: pink ({backend})"],
                                    "unit": "us"},
                         "target": ">= 5", "passed": speedup >= 5.0})
    forced = med["as served, backend forced: wbik (daqp)"] / med["as served: placo KinematicsSolver"]
    rows.append({"section": SECTION_STEP, "metric": "as served, backend forced: wbik (daqp) / placo (p50)",
                 "value": forced, "unit": "x"})
    # the same step from everyone (the benchmark compares like with like)
    for label in problems:
        dq = {b: steppers[(label, b)]().dq for b in ("daqp", "proxqp", "osqp")}
        p, q = pinks[(label, "daqp")]
        dq_pink = p.velocity(q)
        rows.append({"section": SECTION_STEP, "metric": f"{label}: |Δq proxqp − daqp|∞, |Δq osqp − daqp|∞ (wbik)",
                     "value": float(max(np.abs(dq["proxqp"] - dq["daqp"]).max(),
                                        np.abs(dq["osqp"] - dq["daqp"]).max())), "unit": "rad"})
        rows.append({"section": SECTION_STEP, "metric": f"{label}: |Δq wbik − pink|∞ (same QP up to pink's damping)",
                     "value": float(np.abs(dq["daqp"] - dq_pink).max()), "unit": "rad"})
    return rows


# -- one-shot calls ---------------------------------------------------------------------------
def oneshot_rows(quick: bool, progress=print) -> list[dict]:
    from harness import pct

    from wbik.core import Configuration, IKSolver, solve, solve_ik

    robot = _robot()
    feet, base_pos, base_quat = stance_targets(robot)
    problem = wbik_problem(robot, feet, base_pos, base_quat)
    q = robot.q_stand.copy()
    config = Configuration(robot, q)
    tasks = problem.tasks(robot)
    stepper = IKSolver(robot, tasks, damping=DAMPING)
    o = problem.options
    held = IKSolver(robot, problem.tasks(robot), problem.limits(robot), damping=o.damping, backend=o.backend)

    def held_solve():
        held.reset()
        return held.solve(problem.seed, o)

    calls = 2000 if quick else 20000
    pairs = {  # one-shot call / held solver: (the call, the held solver's, their answers, calls timed)
        "solve_ik(config, tasks) / IKSolver.step(q)": (lambda: solve_ik(config, tasks, damping=DAMPING),
                                                       lambda: stepper.step(q), lambda a, b: (a, b.dq), calls),
        "solve(robot, problem) / IKSolver.solve(seed, options)": (lambda: solve(robot, problem), held_solve,
                                                                  lambda a, b: (a.q, b.q), calls // 10),
    }
    rows = []
    for label, (call, ref, answers, n) in pairs.items():
        np.testing.assert_array_equal(*answers(call(), ref()))  # the same answer, to the bit
        progress(f"one-shot: {label}, 2 × {n} calls, interleaved")
        lat = interleaved({"call": call, "held": ref}, n)
        med = {k: pct(v)["p50"] for k, v in lat.items()}
        one, held_name = label.split(" / ")
        rows.append({"section": SECTION_ONESHOT, "metric": f"p50 {one}", "value": med["call"], "unit": "us",
                     "samples": lat["call"][:5000]})
        rows.append({"section": SECTION_ONESHOT, "metric": f"p50 held {held_name}", "value": med["held"],
                     "unit": "us", "samples": lat["held"][:5000]})
        ratio = med["call"] / med["held"]
        rows.append({"section": SECTION_ONESHOT, "metric": f"{label} (p50)", "value": ratio, "unit": "x",
                     "anchor": {"name": f"held {held_name} p50", "value": med["held"], "unit": "us"},
                     "target": f"<= {ONESHOT_TARGET:g}", "passed": ratio <= ONESHOT_TARGET})
    return rows


# -- reach ------------------------------------------------------------------------------------
def reach_rows(quick: bool, progress=print) -> list[dict]:
    from harness import pct

    from wbik.core import solve

    robot = _robot()  # every target solved as the service solves a request (a solver kept per layout)
    n = 40 if quick else 200
    targets = reach_targets(robot, n)
    base_pos, base_quat = robot.q_stand[:3].copy(), robot.q_stand[3:7].copy()
    rows = []

    def run_wbik(**opts):
        ok, lat, its, rs = 0, [], [], []
        for feet in targets:
            res = solve(robot, wbik_problem(robot, feet, base_pos, base_quat, tolerance=TOLERANCE, **opts))
            ok += res.status.name == "CONVERGED"
            lat.append(res.solve_time_s * 1e6)
            its.append(res.iterations)
            rs.append(res.restarts)
        return ok, lat, its, rs

    # wbik with multistart (seeded restarts, bounded by count only so the run is reproducible)
    progress(f"reach: wbik on {n} targets (restarts <= {RESTARTS})")
    ok, times, iters, restarts = run_wbik(restarts=RESTARTS, time_budget_s=0.0)
    ok_daqp, t_daqp, _, _ = run_wbik(restarts=RESTARTS, time_budget_s=0.0, backend="proxqp")
    wb = ok / n
    # wbik with a local solve only (the service default, restarts = 0), like placo and pink
    ok_local, t_local, _, _ = run_wbik(restarts=0)

    progress(f"reach: placo on {n} targets")
    feet0, _, _ = stance_targets(robot)
    pl = PlacoIK(robot, feet0, base_pos, base_quat)
    ok_placo, t_placo = 0, []
    for feet in targets:
        pl.set_feet(feet)
        pl.reset(robot.q_stand)
        t = time.perf_counter()
        for _ in range(100):
            pl.solver.solve(True)
            pl.pr.update_kinematics()
            if pl.error() <= TOLERANCE:
                break
        t_placo.append((time.perf_counter() - t) * 1e6)
        ok_placo += pl.error() <= TOLERANCE

    progress(f"reach: pink on {n} targets")
    pk = PinkIK(robot, feet0, base_pos, base_quat, "proxqp")
    ok_pink, t_pink = 0, []
    import logging

    import pinocchio as pin

    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)  # pink warns on every configuration a hair outside the limits
    for feet in targets:
        pk.set_feet(feet)
        q = robot.q_stand.copy()
        t = time.perf_counter()
        for _ in range(100):
            try:
                v = pk.velocity(q)
            except Exception:  # pink raises NoSolutionFound when its QP fails: the target is missed
                break
            q = pin.integrate(robot.model, q, v)
            if pk.error(q) <= TOLERANCE:
                break
        t_pink.append((time.perf_counter() - t) * 1e6)
        ok_pink += pk.error(q) <= TOLERANCE
    root.setLevel(level)

    def share(k):
        return 100.0 * k / n

    rows.append({"section": SECTION_REACH,
                 "metric": f"wbik reached ({n} targets, {TOLERANCE:g} m, restarts <= {RESTARTS})", "value": share(ok),
                 "unit": "%", "anchor": {"name": "placo % (100 steps)", "value": share(ok_placo)},
                 "target": ">= 99 %", "passed": wb >= 0.99})
    rows.append({"section": SECTION_REACH, "metric": f"wbik reached, proxqp backend (restarts <= {RESTARTS})",
                 "value": share(ok_daqp), "unit": "%"})
    rows.append({"section": SECTION_REACH, "metric": "wbik reached, local solve only (restarts=0)",
                 "value": share(ok_local), "unit": "%",
                 "anchor": {"name": "pink % (100 steps)", "value": share(ok_pink)}})
    rows.append({"section": SECTION_REACH, "metric": "placo reached (100 steps)",
                 "value": share(ok_placo), "unit": "%"})
    rows.append({"section": SECTION_REACH, "metric": "pink reached (100 steps, proxqp)",
                 "value": share(ok_pink), "unit": "%"})
    for name, lat in (("wbik", times), ("wbik proxqp", t_daqp),
                      ("wbik local only", t_local), ("placo", t_placo), ("pink", t_pink)):
        p = pct(lat)
        rows.append({"section": SECTION_REACH, "metric": f"p50 time per target, {name}",
                     "value": p["p50"], "unit": "us", "samples": [float(x) for x in lat]})
        rows.append({"section": SECTION_REACH, "metric": f"p99 time per target, {name}",
                     "value": p["p99"], "unit": "us"})
    rows.append({"section": SECTION_REACH, "metric": "p50 iterations per target, wbik",
                 "value": float(np.median(iters)), "unit": "steps"})
    rows.append({"section": SECTION_REACH, "metric": "mean restarts per target, wbik",
                 "value": float(np.mean(restarts)), "unit": "restarts"})
    rows.append({"section": SECTION_REACH, "metric": "max restarts per target, wbik",
                 "value": float(np.max(restarts)), "unit": "restarts"})
    return rows


def run(args) -> list[dict]:
    quick = bool(getattr(args, "quick", False))
    progress = getattr(args, "progress", print)
    return step_rows(quick, progress) + oneshot_rows(quick, progress) + reach_rows(quick, progress)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--only", choices=("step", "oneshot", "reach"))
    a = p.parse_args(argv)
    a.progress = lambda m: print(m, file=sys.stderr, flush=True)
    rows = []
    if a.only in (None, "step"):
        rows += step_rows(a.quick, a.progress)
    if a.only in (None, "oneshot"):
        rows += oneshot_rows(a.quick, a.progress)
    if a.only in (None, "reach"):
        rows += reach_rows(a.quick, a.progress)
    for r in rows:
        extra = ""
        if "anchor" in r:
            extra += f"   [{r['anchor']['name']}: {r['anchor']['value']:.4g}]"
        if "target" in r:
            extra += f"   target {r['target']}: {'PASS' if r.get('passed') else 'FAIL'}"
        print(f"{r['section']:9s} {r['metric']:58s} {r['value']:12.4g} {r['unit']}{extra}")


if __name__ == "__main__":
    main()
