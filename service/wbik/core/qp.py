"""The quadratic program of one IK step, and how far a point is from solving it.

    minimise    ½ xᵀ P x + cᵀ x
    subject to  A x = b            (hard tasks)
                G x ≤ h            (limit rows, e.g. the CoM in the support polygon)
                lb ≤ x ≤ ub        (limit boxes: joint positions, velocities over dt; ±inf where free)

P is symmetric positive definite here (damping λ > 0, or tasks that fix every direction), so the
QP has one minimiser when it is feasible. Its KKT conditions, with multipliers y (equalities),
μ ≥ 0 (rows of G) and ν = ν⁺ − ν⁻ (bounds, ν⁺ ≥ 0 on active upper bounds, ν⁻ ≥ 0 on active lower
bounds), are

    P x + c + Aᵀ y + Gᵀ μ + ν = 0,     x feasible,     μ, ν± zero on inactive constraints.

:func:`kkt_residual` measures a candidate x against them, relative to the problem's scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_max_of, _abs = np.maximum.reduce, np.abs  # bound once: a step calls scale() on the way to every backend


class QPError(RuntimeError):
    """The backend found no solution (infeasible hard tasks or limits, or a numerical failure)."""


@dataclass
class QP:
    P: np.ndarray
    c: np.ndarray
    A: np.ndarray | None
    b: np.ndarray | None
    lb: np.ndarray
    ub: np.ndarray
    G: np.ndarray | None = None
    h: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.c.shape[0])

    def copy(self) -> QP:
        """Arrays owned by the copy (a builder's QP holds views into its buffers)."""
        def cp(a: np.ndarray) -> np.ndarray:
            return np.array(a, dtype=float)

        def cp_opt(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else cp(a)

        return QP(cp(self.P), cp(self.c), cp_opt(self.A), cp_opt(self.b), cp(self.lb), cp(self.ub), cp_opt(self.G),
                  cp_opt(self.h))

    def scale(self) -> float:
        """The problem's scale: 1 + ‖c‖∞ (residuals below are relative to it)."""
        c = self.c
        return 1.0 + float(_max_of(_abs(c))) if c.shape[0] else 1.0


def active_set(qp: QP, x: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower bounds, upper bounds and rows of G that ``x`` holds within ``tol`` of equality."""
    lower = np.isfinite(qp.lb) & (x <= qp.lb + tol)
    upper = np.isfinite(qp.ub) & (x >= qp.ub - tol) & ~lower
    rows = np.zeros(0, dtype=bool) if qp.G is None or qp.h is None else (qp.G @ x >= qp.h - tol)
    return lower, upper, rows


def kkt_residual(qp: QP, x: np.ndarray, active_tol: float = 1e-9) -> float:
    """max(primal infeasibility, stationarity residual) / (1 + ‖c‖∞) at ``x``.

    The multipliers are the best ones of the right signs for the constraints active at x (within
    ``active_tol``, relative to the scale): a nonnegative least-squares fit of −(P x + c) by the
    active constraints' normals (equalities with free sign).
    """
    x = np.asarray(x, dtype=float)
    scale = qp.scale()
    primal = 0.0
    if qp.A is not None and qp.b is not None and len(qp.b):
        primal = max(primal, float(np.max(np.abs(qp.A @ x - qp.b))))
    if qp.G is not None and qp.h is not None and len(qp.h):
        primal = max(primal, float(np.max(qp.G @ x - qp.h, initial=0.0)))
    primal = max(primal, float(np.max(qp.lb - x, initial=0.0)), float(np.max(x - qp.ub, initial=0.0)))
    lower, upper, rows = active_set(qp, x, active_tol * scale)
    n = qp.n
    cols = []
    if qp.A is not None and qp.b is not None and len(qp.b):
        cols += [qp.A.T, -qp.A.T]                           # y = y⁺ − y⁻, both ≥ 0
    if qp.G is not None and rows.any():
        cols.append(qp.G[rows].T)
    eye = np.eye(n)
    if upper.any():
        cols.append(eye[:, upper])
    if lower.any():
        cols.append(-eye[:, lower])
    g = qp.P @ x + qp.c
    if cols:
        C = np.hstack(cols)
        from scipy.optimize import nnls  # here: scipy's optimisers are slow to import, and only checks need them

        _, dual = nnls(C, -g)                               # min ‖C m + g‖, m ≥ 0
    else:
        dual = float(np.linalg.norm(g))
    return max(primal, float(dual)) / scale
