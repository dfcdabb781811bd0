"""Exact refinement of an approximate QP solution on its active set.

Iterative backends stop at a tolerance: on an ill-conditioned step (tiny damping, a stretched leg)
their x can be off by a relative 1e-4 even when their residuals are small, since an error δx costs
only λ_min(P)·δx in the residual. Given their x, the active constraints (bounds and rows of G
that x holds within a tolerance, plus every equality) are taken as equalities and the
equality-constrained QP is solved exactly:

    [ P_FF   C_Fᵀ ] [ x_F ]   [ −c_F − P_FX x_X ]
    [ C_F    0    ] [  y  ] = [  d − C_X x_X    ]

with X the variables fixed at an active bound, F the others, C = [A; G_active], d = [b; h_active].
The result is accepted when it is feasible and every multiplier has the right sign (it is then
the QP's minimiser, up to rounding); otherwise the worst offender is moved across (the most
violated constraint becomes active, else the one with the worst wrong-sign multiplier inactive)
and the solve repeats, up to MAX_ROUNDS times. That simple exchange can cycle on a degenerate
vertex (more active constraints than free directions); then :func:`finish` hands the point to
daqp (an active-set solver, exact) as its warm start, which settles the active set properly —
usually in a few iterations, since the backend's point is close.

A QP whose only constraints are the box (the IK step's usual case) is refined by the compiled
kernel's ``refine_box``, the same rounds in C (:mod:`wbik.core.kernel`); the numpy form below is
the one for every QP, and the kernel's reference in the tests.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from .. import kernel
from ..qp import QP, active_set

MAX_ROUNDS = 12


def _kkt_solve(qp: QP, lower: np.ndarray, upper: np.ndarray,
               rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, the multipliers of G's active rows, and P x + c + Cᵀ y with the bounds in ``lower`` / ``upper``
    and the rows in ``rows`` held as equalities (the bounds' multipliers are g on the fixed variables)."""
    n = qp.n
    fixed = lower | upper
    free = ~fixed
    x = np.zeros(n)
    x[lower] = qp.lb[lower]
    x[upper] = qp.ub[upper]
    blocks_C: list[np.ndarray] = []
    blocks_d: list[np.ndarray] = []
    if qp.A is not None and qp.b is not None and len(qp.b):
        blocks_C.append(qp.A)
        blocks_d.append(qp.b)
    if qp.G is not None and qp.h is not None and rows.any():
        blocks_C.append(qp.G[rows])
        blocks_d.append(qp.h[rows])
    if not blocks_C:  # a box only: the reduced system P_FF x_F = −c_F − P_FX x_X, by Cholesky
        if free.any():
            Pf = qp.P[np.ix_(free, free)]
            rhs = -qp.c[free] - qp.P[np.ix_(free, fixed)] @ x[fixed]
            _, xf, info = lapack.dposv(Pf, rhs)
            x[free] = xf if info == 0 else np.linalg.lstsq(Pf, rhs, rcond=None)[0]
        return x, np.zeros(0), qp.P @ x + qp.c
    C = np.vstack(blocks_C) if blocks_C else np.zeros((0, n))
    d = np.concatenate(blocks_d) if blocks_d else np.zeros(0)
    nf, m = int(free.sum()), C.shape[0]
    K = np.zeros((nf + m, nf + m))
    K[:nf, :nf] = qp.P[np.ix_(free, free)]
    K[:nf, nf:] = C[:, free].T
    K[nf:, :nf] = C[:, free]
    rhs = np.concatenate([-qp.c[free] - qp.P[np.ix_(free, fixed)] @ x[fixed], d - C[:, fixed] @ x[fixed]])
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
    x[free] = sol[:nf]
    y = sol[nf:]
    g = qp.P @ x + qp.c + C.T @ y                     # zero on free variables; the bounds' multipliers elsewhere
    n_eq = 0 if qp.b is None else len(qp.b)
    return x, y[n_eq:], g


def refine(qp: QP, x0: np.ndarray, tol: float = 1e-9, native: bool = True) -> tuple[np.ndarray, bool]:
    """(the exact minimiser near ``x0``, True) when its active set can be confirmed, else (``x0``, False).
    ``native``: a box-only QP goes through the compiled kernel when it is built."""
    if native and kernel.AVAILABLE and qp.A is None and qp.G is None:
        x = np.empty(qp.n)
        f = np.asarray  # float64 arrays pass as they are
        done = kernel.refine_box(f(qp.P, float), f(qp.c, float), f(qp.lb, float), f(qp.ub, float), f(x0, float),
                                 tol, x)
        if done >= 0:  # −1: a reduced P the Cholesky refused; the numpy form has a least-squares fallback
            return (x, True) if done else (x0, False)
    return _refine(qp, x0, tol)


def _refine(qp: QP, x0: np.ndarray, tol: float) -> tuple[np.ndarray, bool]:
    scale = qp.scale()
    ptol = tol * scale
    lower, upper, rows = active_set(qp, x0, max(1e-7 * scale, 10 * ptol))
    for _ in range(MAX_ROUNDS):
        x, mu, g = _kkt_solve(qp, lower, upper, rows)
        if not np.all(np.isfinite(x)):
            return x0, False
        if qp.A is not None and qp.b is not None and len(qp.b) and np.max(np.abs(qp.A @ x - qp.b)) > ptol:
            return x0, False  # the equalities cannot all hold (contradicting hard tasks)
        if qp.G is not None and qp.h is not None and rows.any() and np.max(np.abs(qp.G[rows] @ x - qp.h[rows])) > ptol:
            return x0, False  # more active constraints than free directions: let daqp settle it
        # primal: the constraints left inactive must hold (violation > 0 means they do not)
        free = ~(lower | upper)
        v_below = np.where(free, qp.lb - x, -np.inf)
        v_above = np.where(free, x - qp.ub, -np.inf)
        v_rows = np.full(0, -np.inf) if qp.G is None or qp.h is None else np.where(rows, -np.inf, qp.G @ x - qp.h)
        # dual: multipliers of the right sign (g ≥ 0 on lower bounds, ≤ 0 on upper ones, μ ≥ 0)
        d_lower = np.where(lower, -g, -np.inf)
        d_upper = np.where(upper, g, -np.inf)
        d_rows = np.full(len(rows), -np.inf)
        if rows.any():
            d_rows[np.flatnonzero(rows)] = -mu
        worst_primal = max(v_below.max(initial=-np.inf), v_above.max(initial=-np.inf), v_rows.max(initial=-np.inf))
        worst_dual = max(d_lower.max(initial=-np.inf), d_upper.max(initial=-np.inf), d_rows.max(initial=-np.inf))
        if worst_primal <= ptol and worst_dual <= ptol:
            return np.minimum(np.maximum(x, qp.lb), qp.ub), True
        # one change per round: the worst violated constraint becomes active, else the worst
        # wrong-sign multiplier's constraint inactive (from a near-right start this settles at once)
        if worst_primal > ptol:
            for arr, mask in ((v_below, lower), (v_above, upper), (v_rows, rows)):
                if arr.size and arr.max() == worst_primal:
                    mask[int(np.argmax(arr))] = True
                    break
        else:
            for arr, mask in ((d_lower, lower), (d_upper, upper), (d_rows, rows)):
                if arr.size and arr.max() == worst_dual:
                    mask[int(np.argmax(arr))] = False
                    break
    return x0, False


def finish(qp: QP, x0: np.ndarray) -> np.ndarray:
    """The exact minimiser from an iterative backend's ``x0``: :func:`refine`, else daqp warm-started
    at ``x0`` (raises :class:`~wbik.core.qp.QPError` when the QP has no solution)."""
    x, confirmed = refine(qp, x0)
    if confirmed:
        return x
    from .daqp_backend import DaqpBackend

    return DaqpBackend().solve(qp, start=x0)
