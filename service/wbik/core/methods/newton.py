"""``newton``: Newton's method on ½ Σ‖W e‖² with the second-order term, kept positive definite."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import Method, gradient, line_search, tangent_fd

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..problem import IKOptions
    from ..solver import IKSolver

FD_STEP = 1e-6
MIN_CURVATURE = 1e-9


class NewtonMethod(Method):
    """d = −H⁺ ∇f with H = ∇²f = JᵀW²J − Σ_k (W²e)_k ∇²x_k, then a backtracking line search.

    ∇f = −Σ J_iᵀ W_i² e_i; H is its central finite difference along the tangent directions (which
    contains the Gauss–Newton part JᵀW²J and the second-order term Σ (∂J/∂q)ᵀ W² e), symmetrised.
    Far from the target H can be indefinite; it is made positive definite by replacing each
    eigenvalue μ with max(|μ|, ε), ε = max(``damping``, 1e-9·max|μ|, 1e-9), so d is always
    a descent direction (saddle points are escaped, not approached).
    """

    name = "newton"

    def __init__(self, damping: float = 1e-6):
        self.damping = float(damping)

    def configure(self, options: IKOptions) -> None:
        self.damping = float(options.damping)

    def hessian(self, solver: IKSolver, q: np.ndarray) -> np.ndarray:
        """∇²f at q by central differences of ∇f (fills the solver's builder at the trial points)."""
        H = tangent_fd(solver.robot, q, lambda x: gradient(solver.fill(x)), FD_STEP)
        H_sym: np.ndarray = 0.5 * (H + H.T)
        return H_sym

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        q = solver.config.q
        g = gradient(builder)
        lb, ub = solver.bounds()
        H = self.hessian(solver, q)
        if not np.all(np.isfinite(H)):
            return np.zeros_like(g)
        mu, V = np.linalg.eigh(H)
        top = float(np.max(np.abs(mu))) if mu.size else 0.0
        eps = max(self.damping, 1e-9 * top, MIN_CURVATURE)
        mu = np.maximum(np.abs(mu), eps)
        d = -(V @ ((V.T @ g) / mu))
        return line_search(solver, q, d, g, lb, ub, 1.0)
