"""``dls``: damped least squares (Levenberg–Marquardt step)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import Method, clip_step, pinv, stacked

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..problem import IKOptions
    from ..solver import IKSolver


class DLSMethod(Method):
    """Δq = Jᵀ(JJᵀ + λ²I)⁻¹ e = (JᵀJ + λ²I)⁻¹Jᵀ e, λ = ``dls_lambda``.

    The minimiser of ½‖J Δq − e‖² + ½λ²‖Δq‖², i.e. the QP with Λ = λ²I and no active bound. Near a
    singularity the step along a direction of singular value σ is σ/(σ² + λ²)·e instead of e/σ, so
    it stays bounded by ‖e‖/(2λ). λ = 0 falls back to the pseudoinverse.
    """

    name = "dls"

    def __init__(self, dls_lambda: float = 1e-2):
        self.dls_lambda = float(dls_lambda)

    def configure(self, options: IKOptions) -> None:
        self.dls_lambda = float(options.dls_lambda)

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        J, e = stacked(builder)
        lam2 = self.dls_lambda ** 2
        m, n = J.shape
        if lam2 == 0.0:
            dq = pinv(J) @ e
        elif m <= n:
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(m), e)
        else:
            dq = np.linalg.solve(J.T @ J + lam2 * np.eye(n), J.T @ e)
        lb, ub = solver.bounds()
        return clip_step(dq, lb, ub)
