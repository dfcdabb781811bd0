"""OSQP (ADMM) called directly with a kept workspace, its answer made exact on its active set.

The workspace is set up once per problem shape (n variables, rows of G, hard rows) with dense
sparsity patterns — P's upper triangle and C = [I; G; A] — and every later QP of that shape only
updates the values (``update(Px, Ax, q, l, u)``; Ax not at all when C is the identity alone) and
warm-starts from the last solution, instead of a new sparse set-up per call. Settings: eps_abs =
1e-9 × s with s the problem's scale 1 + ‖c‖∞ rounded down to a power of two (so that it changes, and
costs an ``update_settings``, only when the scale does by a factor of two), eps_rel = 1e-9, at
most 20,000 iterations; then :func:`~wbik.core.backends.refine.finish` makes the answer exact on
its active set. OSQP's own polishing is off: it would do what the refinement does, and osqp 1.1
prints "Polishing not needed" to stdout, whatever ``verbose``, each time it finds no active
constraint (osqp/osqp#785).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..qp import QP, QPError
from .backend import Backend
from .refine import finish

_INF = 1e30


class OsqpBackend(Backend):
    name = "osqp"
    exact = False
    max_iterations = 20000

    def __init__(self) -> None:
        self._solver: Any = None  # an osqp.OSQP workspace (osqp ships no type information)
        self._shape: tuple[int, int, int] | None = None
        self._eps = 0.0

    def reset(self) -> None:
        self._solver = None

    def solve(self, qp: QP) -> np.ndarray:
        import osqp

        n = qp.n
        n_in = 0 if qp.G is None else qp.G.shape[0]
        n_eq = 0 if qp.A is None else qp.A.shape[0]
        blocks, lower_parts, upper_parts = [np.eye(n)], [np.maximum(qp.lb, -_INF)], [np.minimum(qp.ub, _INF)]
        if qp.G is not None and qp.h is not None and n_in:
            blocks.append(qp.G)
            lower_parts.append(np.full(n_in, -_INF))
            upper_parts.append(qp.h)
        if qp.A is not None and qp.b is not None and n_eq:
            blocks.append(qp.A)
            lower_parts.append(qp.b)
            upper_parts.append(qp.b)
        C = np.vstack(blocks) if len(blocks) > 1 else blocks[0]
        lower, upper = np.concatenate(lower_parts), np.concatenate(upper_parts)
        eps = 1e-9 * 2.0 ** math.floor(math.log2(qp.scale()))
        try:
            if self._solver is None or self._shape != (n, n_in, n_eq):
                import scipy.sparse as sp  # here, as osqp: scipy's sparse matrices are slow to import

                # fixed patterns: every upper-triangular entry of P and every entry of C is stored
                rows_P, cols_P = np.triu_indices(n)
                order_P = _csc_order(rows_P, cols_P)
                self._P_flat = (rows_P * n + cols_P)[order_P]  # P's upper triangle in CSC order, from P flat
                P_csc = sp.csc_matrix((np.ascontiguousarray(qp.P).take(self._P_flat) + 0.0,
                                       (rows_P[order_P], cols_P[order_P])), shape=(n, n))
                rows_C, cols_C = np.indices(C.shape).reshape(2, -1)
                self._rows_C, self._cols_C = rows_C, cols_C
                C_csc = sp.csc_matrix((C[rows_C, cols_C] + 0.0, (rows_C, cols_C)), shape=C.shape)
                self._csc_order_C = _csc_order(rows_C, cols_C)
                solver = osqp.OSQP()
                solver.setup(P_csc, qp.c, C_csc, lower, upper, eps_abs=eps,
                             eps_rel=1e-9, polishing=False, max_iter=self.max_iterations,
                             verbose=False, warm_starting=True)
                self._solver, self._shape, self._eps = solver, (n, n_in, n_eq), eps
            else:
                Px = np.ascontiguousarray(qp.P).take(self._P_flat)
                if len(blocks) > 1:
                    Ax = C[self._rows_C, self._cols_C][self._csc_order_C]
                    self._solver.update(Px=Px, Ax=Ax, q=qp.c, l=lower, u=upper)
                else:  # C = I, as set up
                    self._solver.update(Px=Px, q=qp.c, l=lower, u=upper)
                if eps != self._eps:
                    self._solver.update_settings(eps_abs=eps)
                    self._eps = eps
            res = self._solver.solve(raise_error=False)
        except (ValueError, RuntimeError) as exc:
            self._solver = None
            raise QPError(f"osqp failed: {exc}") from exc
        x = res.x
        if x is None or not math.isfinite(np.add.reduce(x)):
            self._solver = None
            raise QPError(f"osqp: {res.info.status}")
        return finish(qp, np.array(x, dtype=float))  # exact; raises QPError when the QP has no solution


def _csc_order(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The permutation that puts entries given as (rows, cols) into CSC order (by column, then row)."""
    order: np.ndarray = np.lexsort((rows, cols))
    return order
