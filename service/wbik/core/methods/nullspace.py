"""``nullspace``: pseudoinverse step plus null-space motion toward better manipulability (Liégeois 1977;
Yoshikawa 1985 for the manipulability measure)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..diagnostics import manipulability
from .base import Method, clip_step, pinv, stacked

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..problem import IKOptions
    from ..robot import Robot
    from ..solver import IKSolver

FD_STEP = 1e-6


def manipulability_gradient(robot: Robot, q: np.ndarray, step: float = FD_STEP) -> np.ndarray:
    """∇w (size nv) of w(q) = Σ_legs √det(J_leg J_legᵀ), by central differences.

    A leg's manipulability depends on its own joints only (singular values are invariant to the
    rotation of the base and of the joints above the leg), so each leg's term is differenced along
    its own joints and the base's six entries are 0.
    """
    model = robot.model
    grad = np.zeros(robot.nv)
    for foot in robot.feet:
        for v in robot.leg_v(foot):
            d = np.zeros(robot.nv)
            d[v] = step
            plus = manipulability(robot, pin.integrate(model, q, d), foot)
            minus = manipulability(robot, pin.integrate(model, q, -d), foot)
            grad[v] += (plus - minus) / (2 * step)
    return grad


class NullspaceMethod(Method):
    """Δq = J⁺e + (I − J⁺J) q̇₀ with q̇₀ = k·∇w (k = ``nullspace_gain``).

    J, e stack the tracked tasks (weighted); untracked regularisation tasks (posture) are replaced
    by the secondary objective. The projector I − J⁺J keeps the primary step exact: J Δq = J J⁺ e.
    It is the QP  min ½‖Δq − q̇₀‖²  s.t.  J Δq = e  (hard task). Then clipped into the box.
    """

    name = "nullspace"

    def __init__(self, nullspace_gain: float = 1.0):
        self.nullspace_gain = float(nullspace_gain)

    def configure(self, options: IKOptions) -> None:
        self.nullspace_gain = float(options.nullspace_gain)

    def secondary(self, robot: Robot, q: np.ndarray) -> np.ndarray:
        return self.nullspace_gain * manipulability_gradient(robot, q)

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        J, e = stacked(builder, only_tracked=True)
        Jp = pinv(J)
        qd0 = self.secondary(solver.robot, solver.config.q)
        dq = Jp @ e + qd0 - Jp @ (J @ qd0)
        lb, ub = solver.bounds()
        return clip_step(dq, lb, ub)
