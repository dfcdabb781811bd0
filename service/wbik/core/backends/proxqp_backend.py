"""proxsuite's dense ProxQP called directly, its answer refined exactly on its active set.

One solver object is kept per backend and updated in place while the problem's dimensions stay
the same, warm-started from the previous solution. Settings: ``eps_abs`` = 1e-7 × (1 + ‖c‖∞)
(relative to the problem's scale: an absolute 1e-10 against a tiny damping left a 1e-4 error on
the step), ``eps_rel`` = 0, at most 200 outer and 200 inner iterations per call (an
ill-conditioned step otherwise may spin for seconds; capped, it fails fast), no Ruiz
equilibration (it costs more than the solve on these small problems). Then
:func:`~wbik.core.backends.refine.finish` makes the answer exact; it also overrules a false
report of infeasibility, or an iteration cap reached close to the solution, when the point turns
out to be the minimiser (a true infeasibility is reported as :class:`~wbik.core.qp.QPError`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..qp import QP, QPError
from .backend import Backend
from .refine import finish

_BIG = 1e20  # proxsuite's stand-in for an infinite bound
MAX_ITER_IN = 200
_SOLVED: dict[str, Any] = {}  # "status": proxsuite's PROXQP_SOLVED, once proxsuite is imported


class ProxqpBackend(Backend):
    name = "proxqp"
    exact = False
    max_iterations = 200

    def __init__(self) -> None:
        self._solver: Any = None  # a proxsuite.proxqp.dense.QP (proxsuite ships no type information)
        self._dims: tuple[int, int, int] | None = None

    def reset(self) -> None:
        self._solver = None

    def solve(self, qp: QP) -> np.ndarray:
        import proxsuite  # on first use: it takes a while to import and not every solver needs it

        solved = _SOLVED.get("status")
        if solved is None:
            solved = _SOLVED["status"] = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        n = qp.n
        n_eq = 0 if qp.A is None else qp.A.shape[0]
        n_in = 0 if qp.G is None else qp.G.shape[0]
        P = np.ascontiguousarray(qp.P)
        lb = np.maximum(qp.lb, -_BIG)
        ub = np.minimum(qp.ub, _BIG)
        l_in = None if not n_in else np.full(n_in, -_BIG)
        A = qp.A if n_eq else None
        b = qp.b if n_eq else None
        G = qp.G if n_in else None
        h = qp.h if n_in else None
        dims = (n, n_eq, n_in)
        eps = 1e-7 * qp.scale()
        try:
            if self._solver is None or self._dims != dims:
                solver = proxsuite.proxqp.dense.QP(n, n_eq, n_in, True)
                s = solver.settings
                s.eps_rel = 0.0
                s.max_iter = self.max_iterations
                s.max_iter_in = MAX_ITER_IN
                s.verbose = False
                s.initial_guess = proxsuite.proxqp.InitialGuess.COLD_START_WITH_PREVIOUS_RESULT
                s.eps_abs = eps
                solver.init(P, qp.c, A, b, G, l_in, h, lb, ub, compute_preconditioner=False)
                self._solver, self._dims = solver, dims
            else:
                self._solver.settings.eps_abs = eps
                self._solver.update(P, qp.c, A, b, G, l_in, h, lb, ub, update_preconditioner=False)
            self._solver.solve()
        except (ValueError, RuntimeError) as exc:
            self._solver = None
            raise QPError(f"proxsuite failed: {exc}") from exc
        res = self._solver.results
        status = res.info.status
        x = res.x.copy()
        if not math.isfinite(np.add.reduce(x)):
            self._solver = None  # do not warm-start from a failed solve
            raise QPError(f"proxsuite: {status.name} with a non-finite point")
        if status != solved:
            self._solver = None
        return finish(qp, x)  # exact; raises QPError when the QP has no solution
