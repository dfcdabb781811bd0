"""``weighted_pinv``: the pseudoinverse in a metric M on Δq (Siciliano et al., *Robotics: Modelling,
Planning and Control*, §3.5.1)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import Method, clip_step, pinv, stacked

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..problem import IKOptions
    from ..robot import Robot
    from ..solver import IKSolver


def metric_diagonal(robot: Robot, metric: tuple[float, ...] | None = None) -> np.ndarray:
    """The diagonal of M: ``metric`` (nv entries) if given, else from joint velocity limits.

    The default makes a joint's share of the motion proportional to its speed: M_jj = (v̄ / v_max,j)²
    with v̄ the median joint velocity limit, and 1 on the floating base's six coordinates.
    """
    if metric is not None:
        m = np.asarray(metric, dtype=float)
        if m.shape != (robot.nv,) or not np.all(np.isfinite(m)) or np.any(m <= 0):
            raise ValueError(f"metric must have {robot.nv} positive finite entries, got shape {m.shape}")
        return m
    m = np.ones(robot.nv)
    v = np.asarray(robot.v_max, dtype=float)
    ok = np.isfinite(v) & (v > 0)
    if np.any(ok):
        vbar = float(np.median(v[ok]))
        m[robot.idx_v[ok]] = (vbar / v[ok]) ** 2
    return m


class WeightedPinvMethod(Method):
    """Δq = M⁻¹Jᵀ(JM⁻¹Jᵀ)⁻¹ e: the solution of J Δq = e of least ½ΔqᵀMΔq.

    Computed as L (J L)⁺ e with L = M^(−1/2) (SVD pseudoinverse, robust at singularities), which is
    the same matrix when J M⁻¹ Jᵀ is invertible. Then clipped into the joint limits' box.
    """

    name = "weighted_pinv"

    def __init__(self, metric: tuple[float, ...] | None = None):
        self.metric = metric  # nv diagonal entries of M; None: from the joint velocity limits

    def configure(self, options: IKOptions) -> None:
        self.metric = options.metric

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        J, e = stacked(builder)
        L = 1.0 / np.sqrt(metric_diagonal(solver.robot, self.metric))
        lb, ub = solver.bounds()
        return clip_step(L * (pinv(J * L[None, :]) @ e), lb, ub)
