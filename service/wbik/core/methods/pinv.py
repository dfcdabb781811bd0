"""``pinv``: the pseudoinverse step (Buss, *Introduction to Inverse Kinematics with Jacobian Transpose,
Pseudoinverse and Damped Least Squares methods*, 2004, §5)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import Method, clip_step, pinv, stacked

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..solver import IKSolver


class PinvMethod(Method):
    """Δq = J⁺ e on the stacked weighted tasks, J⁺ = Jᵀ(JJᵀ)⁻¹ for a fat full-rank J.

    It is the least-norm solution of J Δq = e — the QP with one task, no active bound and λ → 0.
    J⁺ comes from an SVD, so a rank-deficient J (a singular leg) gives the least-norm least-squares
    step instead of a blow-up. Then clipped into the joint limits' box.
    """

    name = "pinv"

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        J, e = stacked(builder)
        lb, ub = solver.bounds()
        return clip_step(pinv(J) @ e, lb, ub)
