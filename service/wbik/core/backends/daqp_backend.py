"""daqp, a dual active-set solver, called directly: exact to rounding, the default backend.

The box goes in as daqp's simple bounds, then the rows of G (upper bounds only), then the
equalities (sense 5: active and immutable). Infinite bounds become ±1e30. ``primal_tol`` is
tightened from daqp's 1e-6 to 1e-12 (relative to the problem's scale) so that a bound is never
accepted as held while it is violated by more than rounding; the result is then clipped into the
box, which moves it by at most that tolerance.
"""

from __future__ import annotations

import math

import daqp
import numpy as np

from ..qp import QP, QPError
from .backend import Backend

_BIG = 1e30
_Layout = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # daqp's A, bu, bl, sense for one problem shape


class DaqpBackend(Backend):
    name = "daqp"
    exact = True
    max_iterations = 1000   # active-set changes per call (daqp's iter_limit)

    def __init__(self) -> None:
        self._buffers: dict[tuple[int, int, int], _Layout] = {}  # (n, n_in, n_eq) → A, bu, bl, sense

    def _layout(self, n: int, n_in: int, n_eq: int) -> _Layout:
        key = (n, n_in, n_eq)
        hit = self._buffers.get(key)
        if hit is None:
            m = n + n_in + n_eq
            sense = np.zeros(m, dtype=np.int32)
            sense[n + n_in:] = 5
            hit = self._buffers[key] = (np.zeros((n_in + n_eq, n)), np.empty(m), np.empty(m), sense)
        return hit

    def solve(self, qp: QP, start: np.ndarray | None = None) -> np.ndarray:
        """``start``: a point near the solution, whose nearly active constraints start the active set."""
        n = qp.n
        n_in = 0 if qp.G is None else qp.G.shape[0]
        n_eq = 0 if qp.A is None else qp.A.shape[0]
        A, bu, bl, sense = self._layout(n, n_in, n_eq)
        np.minimum(qp.ub, _BIG, out=bu[:n])
        np.maximum(qp.lb, -_BIG, out=bl[:n])
        if n_in:
            A[:n_in] = qp.G
            bu[n:n + n_in] = qp.h
            bl[n:n + n_in] = -_BIG
        if n_eq:
            A[n_in:] = qp.A
            bu[n + n_in:] = qp.b
            bl[n + n_in:] = qp.b
        extra = {} if start is None else {"primal_start": np.ascontiguousarray(start, dtype=float)}
        try:
            x, _, flag, _ = daqp.solve(np.ascontiguousarray(qp.P), qp.c, A, bu, bl, sense,
                                       primal_tol=1e-12 * qp.scale(), iter_limit=self.max_iterations, **extra)
        except (ValueError, RuntimeError) as exc:
            raise QPError(f"daqp failed: {exc}") from exc
        if flag <= 0:
            raise QPError(f"daqp: exit flag {flag} ({_FLAGS.get(flag, 'see daqp docs')})")
        if not math.isfinite(np.add.reduce(x)):  # a NaN or an infinity anywhere
            raise QPError("daqp returned a non-finite step")
        step: np.ndarray = x
        np.maximum(step, qp.lb, out=step)  # into the box (np.clip costs more than both)
        np.minimum(step, qp.ub, out=step)
        return step


_FLAGS = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
          -5: "non-convex", -6: "overdetermined initial active set"}
