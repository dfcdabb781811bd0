"""What a solve is asked (IKProblem, IKOptions) and what it answers (IKResult).

An :class:`IKProblem` is targets as data — feet positions, a base pose, a seed and options — the
shape in which the service receives them. :meth:`IKProblem.tasks` and :meth:`IKProblem.limits`
are the tasks and limits it asks for; :func:`wbik.core.solve` solves one on a solver kept for
problems of its layout (:meth:`IKProblem.layout`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np
import pinocchio as pin

from .limits import ComSupportPolygonLimit, JointPositionLimit, JointVelocityLimit, Limit
from .tasks import BasePoseTask, FramePositionTask, PostureTask, Task

if TYPE_CHECKING:
    from .diagnostics import LegDiagnostics
    from .robot import Robot


class SolveStatus(enum.Enum):
    CONVERGED = 1        # every tracked task within tolerance
    MAX_ITERATIONS = 2   # still improving when the iteration budget ran out
    UNREACHABLE = 3      # progress stalled above tolerance: best effort returned


@dataclass
class IKOptions:
    """How to solve. A solve's own fields: ``max_iterations``, ``tolerance``, the restarts' and the
    method's (``method``, ``dls_lambda``, ``metric``, ``nullspace_gain``; ``damping`` for the
    gauss_newton and newton methods). A problem's fields, read by :func:`wbik.core.solve` when it
    sets up the solver: ``backend``, ``damping``, ``posture_weight``, ``dt``, ``com_in_support``,
    ``support_margin``."""

    method: str = "qp"
    backend: str = "daqp"
    max_iterations: int = 100
    tolerance: float = 1e-6
    damping: float = 1e-6
    posture_weight: float = 1e-4  # 0 disables the posture task
    # Non-QP methods (core/methods/): DLS damping λ (Λ = λ²I); the weighted_pinv metric M on Δq
    # (nv diagonal entries; None = from joint velocity limits); the nullspace gain k in q̇₀ = k·∇w.
    dls_lambda: float = 1e-2
    metric: tuple[float, ...] | None = None
    nullspace_gain: float = 1.0
    # Joint velocity limits |Δq_j| ≤ v_max,j·dt per step when dt > 0 (seconds; 0 = off).
    dt: float = 0.0
    # Multistart (wbik.core.solver): up to ``restarts`` restarts from seeded random leg configurations
    # while not converged, within ``time_budget_s`` of the start (0 = no time limit).
    restarts: int = 0
    time_budget_s: float = 0.1
    random_seed: int = 0
    # Keep the CoM's ground projection inside the polygon of the feet targets, shrunk by
    # support_margin metres (needs three feet or more; limits/com_support.py).
    com_in_support: bool = False
    support_margin: float = 0.0

    def validate(self) -> None:
        if not (isinstance(self.max_iterations, int) and 1 <= self.max_iterations <= 100_000):
            raise ValueError(f"max_iterations must be in [1, 100000], got {self.max_iterations!r}")
        for name in ("tolerance", "damping", "posture_weight"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")
        if not self.tolerance > 0:
            raise ValueError(f"tolerance must be positive, got {self.tolerance!r}")
        if self.damping < 0 or self.posture_weight < 0:
            raise ValueError("damping and posture_weight must be non-negative")
        if not (np.isfinite(self.dls_lambda) and self.dls_lambda >= 0 and np.isfinite(self.nullspace_gain)):
            raise ValueError("dls_lambda must be finite and non-negative, nullspace_gain finite")
        if not (np.isfinite(self.dt) and self.dt >= 0):
            raise ValueError(f"dt must be finite and non-negative, got {self.dt!r}")
        if not (isinstance(self.restarts, int) and 0 <= self.restarts <= 10_000):
            raise ValueError(f"restarts must be in [0, 10000], got {self.restarts!r}")
        if not (np.isfinite(self.time_budget_s) and self.time_budget_s >= 0):
            raise ValueError(f"time_budget_s must be finite and non-negative, got {self.time_budget_s!r}")
        if not (isinstance(self.random_seed, int) and self.random_seed >= 0):
            raise ValueError(f"random_seed must be a non-negative integer, got {self.random_seed!r}")
        if not (np.isfinite(self.support_margin) and self.support_margin >= 0):
            raise ValueError(f"support_margin must be finite and non-negative, got {self.support_margin!r}")
        if self.metric is not None and not (np.all(np.isfinite(self.metric)) and np.all(np.asarray(self.metric) > 0)):
            raise ValueError("metric entries must be finite and positive")


@dataclass
class FrameTarget:
    frame: str
    position: np.ndarray
    weight: float = 1.0


@dataclass
class BaseTarget:
    position: np.ndarray
    quat_xyzw: np.ndarray
    weight: float = 1.0


@dataclass
class IKProblem:
    """Targets for one solve, in world coordinates. ``seed`` is a full configuration (size nq) or None."""

    feet: list[FrameTarget] = field(default_factory=list)
    base: BaseTarget | None = None
    seed: np.ndarray | None = None
    options: IKOptions = field(default_factory=IKOptions)

    def tasks(self, robot: Robot) -> list[Task]:
        """The feet targets, the base target (if any) and the posture pull (if weighted), in this order."""
        tasks: list[Task] = [FramePositionTask(t.frame, t.position, t.weight) for t in self.feet]
        b = self.base
        if b is not None:
            tasks.append(BasePoseTask.from_xyzquat(robot.base_frame, b.position, b.quat_xyzw, b.weight))
        if self.options.posture_weight > 0:
            tasks.append(PostureTask(robot, robot.q_stand, self.options.posture_weight))
        return tasks

    def limits(self, robot: Robot) -> list[Limit]:
        """Joint position limits always; joint velocity limits over ``options.dt`` when it is set; the
        CoM-in-support-polygon rows (the polygon of the feet targets) when ``options.com_in_support``."""
        o = self.options
        limits: list[Limit] = [JointPositionLimit(robot)]
        if o.dt > 0:
            limits.append(JointVelocityLimit(robot, o.dt))
        if o.com_in_support:
            limits.append(ComSupportPolygonLimit(robot, [t.position for t in self.feet], o.support_margin))
        return limits

    def layout(self) -> tuple[object, ...]:
        """What fixes the tasks' and limits' structure, apart from values a solver takes in place
        (targets, weights, the posture weight, dt, damping): two problems of one layout can share a
        solver. The backend and the method are part of it: each keeps state of its own."""
        o = self.options
        return (tuple(t.frame for t in self.feet), self.base is not None, o.posture_weight > 0, o.dt > 0,
                o.com_in_support, o.backend, o.method)

    def move(self, tasks: list[Task], limits: list[Limit]) -> None:
        """Put this problem's values into ``tasks`` and ``limits`` made by :meth:`tasks` and :meth:`limits`
        for a problem of the same layout (the CoM polygon's limit excepted: its rows change with the feet)."""
        o = self.options
        for task, t in zip(tasks, self.feet):
            cast(FramePositionTask, task).target = t.position
            task.weight = t.weight
        k = len(self.feet)
        b = self.base
        if b is not None:
            base = cast(BasePoseTask, tasks[k])
            q = np.asarray(b.quat_xyzw, dtype=float)
            base.target = pin.SE3(pin.Quaternion(q[3], q[0], q[1], q[2]).normalized().matrix(),
                                  np.asarray(b.position, dtype=float))
            base.weight = b.weight
            k += 1
        if o.posture_weight > 0:
            tasks[k].weight = o.posture_weight
        for lim in limits:
            if isinstance(lim, JointVelocityLimit):
                lim.dt = o.dt


@dataclass
class IKResult:
    q: np.ndarray                  # configuration (size nq): base pose then joints
    status: SolveStatus
    iterations: int
    residuals: dict[str, float]    # tracked task name → error norm at q
    solve_time_s: float
    message: str = ""
    diagnostics: list[LegDiagnostics] = field(default_factory=list)  # per foot, at q
    restarts: int = 0              # multistart restarts run (0: the local solve from the seed only)
    cost: float = float("nan")     # ½ Σ_tracked ‖W e‖² at q, the value the stall rule watches
    cpu_time_s: float = 0.0        # CPU time of the solving thread within solve_time_s (less: it was kept waiting)

    @property
    def max_residual(self) -> float:
        return max(self.residuals.values(), default=0.0)
