"""``jacobian_transpose``: gradient descent on ½‖W e‖² (Buss 2004, §4: the Jacobian transpose method)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import Method, line_search, stacked

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..solver import IKSolver


class JacobianTransposeMethod(Method):
    """Δq = α Jᵀ e with J, e the stacked weighted tasks: Jᵀe = −∇(½‖e‖²) is the steepest descent.

    α starts at the exact minimiser of the linear model, α₀ = ‖Jᵀe‖² / ‖J Jᵀe‖² (Cauchy step),
    then backtracks (Armijo) on the true cost, each trial clipped into the joint limits' box.
    """

    name = "jacobian_transpose"

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        J, e = stacked(builder)
        d = J.T @ e
        Jd = J @ d
        denom = float(Jd @ Jd)
        if denom == 0.0 or not np.isfinite(denom):
            return np.zeros(solver.robot.nv)
        alpha = float(d @ d) / denom
        lb, ub = solver.bounds()
        return line_search(solver, solver.config.q, d, -d, lb, ub, alpha)
