"""``gauss_newton``: the regularised Gauss–Newton step with a line search (Nocedal & Wright, *Numerical
Optimization*, §10.3)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import Method, line_search, stacked

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..problem import IKOptions
    from ..solver import IKSolver

MIN_REGULARISATION = 1e-9


class GaussNewtonMethod(Method):
    """d = (JᵀJ + εI)⁻¹ Jᵀ e, then backtracking on the cost from α = 1 (clipped into the box).

    ε = max(``damping``, 1e-9) keeps JᵀJ invertible when the tasks leave directions free.
    (JᵀJ)⁻¹Jᵀ is the left pseudoinverse; with ε → 0 and a square invertible J this is Newton's step
    on e(q) = 0.
    """

    name = "gauss_newton"

    def __init__(self, damping: float = 1e-6):
        self.damping = float(damping)

    def configure(self, options: IKOptions) -> None:
        self.damping = float(options.damping)

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        J, e = stacked(builder)
        n = J.shape[1]
        eps = max(self.damping, MIN_REGULARISATION)
        g = J.T @ e                       # = −∇f
        d = np.linalg.solve(J.T @ J + eps * np.eye(n), g)
        lb, ub = solver.bounds()
        return line_search(solver, solver.config.q, d, -g, lb, ub, 1.0)
