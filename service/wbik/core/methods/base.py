"""The method interface and what every method shares: the weighted rows, the step box, a line search.

A method turns the tasks linearised at a configuration into a tangent step Δq (size nv). It reads
them from the solver's :class:`~wbik.core.builder.QPBuilder`, the same rows the QP is made of: with
the weighted stack J_w = [W_i J_i], e_w = [W_i e_i] over all tasks, the objective every method
works on is

    f(q) = ½ Σ_i ‖W_i e_i(q)‖² = ½ ‖e_w‖²,     ∇f = −J_wᵀ e_w         (J_i = −∂e_i/∂Δq)

A method object carries its own parameters (DLS's λ, the weighted pseudoinverse's metric, ...) and
whatever it keeps between steps (placo's robot wrapper): a solver holds one per method it runs, and
a solve sets its parameters from the solve's options (:meth:`Method.configure`).

The QP (the solver's own step, method ``qp``) keeps hard tasks as equalities and limits as
constraints; the other methods treat hard tasks like soft ones (their weights apply) and respect
joint limits by clipping the step into the box lb ≤ Δq ≤ ub of the limits (only the box: general
rows G Δq ≤ h are for the QP). The damping rows of the QP are not part of J_w: each method has
its own regularisation (``dls_lambda``, ``damping`` for Gauss–Newton and Newton).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..problem import IKOptions
    from ..robot import Robot
    from ..solver import IKSolver

ARMIJO = 1e-4          # sufficient decrease: f(q ⊕ αd) ≤ f(q) + ARMIJO·α·∇fᵀd
BACKTRACK = 0.5        # α ← BACKTRACK·α after a rejected trial
MAX_BACKTRACKS = 30    # then the step is 0 (no descent found: the solve loop sees a stall)
RCOND = 1e-6           # singular values below RCOND·σ_max count as zero in pseudoinverses (caps 1/σ at 1e6/σ_max)


class Method:
    """One IK step: ``step(solver, builder) -> Δq``.

    ``builder`` holds the rows filled at ``solver.config`` (the configuration of the step);
    ``solver.cost_at(q)`` evaluates ½ Σ‖W e‖² at a trial configuration (it fills the builder there,
    so read the rows first); ``solver.bounds()`` is the limits' box at the step's configuration.
    The method's parameters are its attributes; :meth:`configure` sets them from a solve's options.
    """

    name: str = ""

    def configure(self, options: IKOptions) -> None:
        """Take this method's parameters from ``options`` (by default it has none)."""

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<method {self.name}>"


def stacked(builder: QPBuilder, only_tracked: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """J_w = [W_i J_i] (m × nv) and e_w = [W_i e_i] (m,) at the builder's last fill (copies)."""
    J, e = builder.weighted_rows(only_tracked)
    return np.array(J), np.array(e)


def gradient(builder: QPBuilder) -> np.ndarray:
    """∇f = −J_wᵀ e_w, the gradient of ½ Σ‖W e‖² in tangent coordinates, at the last fill."""
    J, e = builder.weighted_rows()
    g: np.ndarray = -(J.T @ e)
    return g


def clip_step(dq: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Δq clipped into [lb, ub]; a non-finite step (never expected) becomes 0."""
    if not np.all(np.isfinite(dq)):
        return np.zeros_like(dq)
    clipped: np.ndarray = np.minimum(np.maximum(dq, lb), ub)
    return clipped


def pinv(J: np.ndarray, rcond: float = RCOND) -> np.ndarray:
    """Moore–Penrose pseudoinverse by SVD: Jᵀ(JJᵀ)⁻¹ for a full-row-rank (fat) J, (JᵀJ)⁻¹Jᵀ for a
    full-column-rank (tall) J, and the rank-deficient limit otherwise (σ < rcond·σ_max dropped)."""
    if J.size == 0:
        return np.zeros((J.shape[1], J.shape[0]))
    return np.linalg.pinv(J, rcond=rcond)


def line_search(solver: IKSolver, q: np.ndarray, direction: np.ndarray, grad: np.ndarray,
                lb: np.ndarray, ub: np.ndarray, alpha: float = 1.0) -> np.ndarray:
    """Backtracking (Armijo) on the cost along ``direction`` from ``q``, each trial clipped into the box.

    Returns the first clipped trial α·d with f(q ⊕ Δq) ≤ f(q) + ARMIJO·∇fᵀΔq and ∇fᵀΔq < 0,
    halving α from ``alpha``; 0 when none of MAX_BACKTRACKS trials decreases the cost.
    """
    robot = solver.robot
    f0 = solver.cost_at(q)
    for _ in range(MAX_BACKTRACKS):
        dq = clip_step(alpha * direction, lb, ub)
        slope = float(grad @ dq)
        if slope < 0:
            f = solver.cost_at(robot.clip(pin.integrate(robot.model, q, dq)))
            if np.isfinite(f) and f <= f0 + ARMIJO * slope:
                return dq
        alpha *= BACKTRACK
    return np.zeros_like(direction)


def tangent_fd(robot: Robot, q: np.ndarray, f: Callable[[np.ndarray], np.ndarray], step: float,
               columns: Iterable[int] | None = None) -> np.ndarray:
    """Central differences of f along tangent directions ``columns`` (default all nv); other columns 0."""
    out: np.ndarray | None = None
    for k in range(robot.nv) if columns is None else columns:
        d = np.zeros(robot.nv)
        d[k] = step
        f_plus = np.asarray(f(pin.integrate(robot.model, q, d)))
        f_minus = np.asarray(f(pin.integrate(robot.model, q, -d)))
        col = (f_plus - f_minus) / (2 * step)
        if out is None:
            out = np.zeros((np.size(col), robot.nv)) if np.ndim(col) else np.zeros(robot.nv)
        if out.ndim == 1:
            out[k] = col
        else:
            out[:, k] = col
    return out if out is not None else np.zeros(robot.nv)
