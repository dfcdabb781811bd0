"""Every IK method on the Go1 stance problem: time per step and reach, anchored on placo's step.

Step: 4 feet + base pose + posture, joint limits, at the standing pose with the feet displaced by a
few centimetres; the median over repeated calls of ``IKSolver.direction(q)`` (kinematics, the rows,
the method's step) with the solver set to the method. Reach: random reachable whole-body targets
(feet at FK of random in-limit joint configurations, base at its standing pose), a solve with the
method, tolerance 1e-5 m, 100 iterations; the share of CONVERGED solves.
"""

from __future__ import annotations

import time

import numpy as np

from wbik.core import Configuration, IKSolver, load_robot, solve
from wbik.core.limits import JointPositionLimit
from wbik.core.methods import METHOD_NAMES
from wbik.core.problem import BaseTarget, FrameTarget, IKOptions, IKProblem, SolveStatus
from wbik.core.tasks import BasePoseTask, FramePositionTask, PostureTask


def _step_times(robot, name, repeats):
    c = Configuration(robot, robot.q_stand)
    tasks = [FramePositionTask(f, c.position(f) + [0.03, -0.02, 0.02]) for f in robot.feet]
    tasks += [BasePoseTask.for_robot(robot, c.placement(robot.base_frame).copy()),
              PostureTask(robot, robot.q_stand, 1e-4)]
    solver = IKSolver(robot, tasks, [JointPositionLimit(robot)], method=name)
    q = robot.q_stand.copy()
    solver.direction(q)  # warm-up (placo loads its model once)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        solver.direction(q)
        samples.append((time.perf_counter() - t0) * 1e6)
    return samples


def _reach(robot, name, targets):
    ok = 0
    for q in targets:
        c = Configuration(robot, q)
        problem = IKProblem(
            feet=[FrameTarget(f, c.position(f)) for f in robot.feet],
            base=BaseTarget(robot.q_stand[:3], robot.q_stand[3:7]),
            options=IKOptions(method=name, tolerance=1e-5, max_iterations=100),
        )
        ok += solve(robot, problem).status is SolveStatus.CONVERGED
    return ok / len(targets)


def run(args) -> list[dict]:
    robot = load_robot("go1")
    quick = getattr(args, "quick", False)
    progress = getattr(args, "progress", lambda msg: None)
    repeats = 20 if quick else 300
    rng = np.random.default_rng(0)
    targets = [robot.random_q(rng) for _ in range(5 if quick else 50)]
    anchor = float(np.median(_step_times(robot, "placo", repeats)))
    rows = []
    for name in METHOD_NAMES:
        progress(f"step {name}")
        samples = _step_times(robot, name, repeats)
        med = float(np.median(samples))
        rows.append({"section": "methods", "metric": f"{name} step p50 (Go1 stance)", "value": med, "unit": "us",
                     "anchor": {"name": "placo step p50", "value": anchor}, "samples": samples})
    for name in METHOD_NAMES:
        progress(f"reach {name}")
        rows.append({"section": "methods", "metric": f"{name} reach, {len(targets)} random targets, 1e-5 m, 100 it",
                     "value": 100 * _reach(robot, name, targets), "unit": "%"})
    return rows
