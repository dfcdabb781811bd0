"""Any other backend through qpsolvers (osqp, ...), its answer refined exactly on its active set.

Settings per backend are tightened from the defaults and relative to the problem's scale where
the backend allows; ``osqp`` (ADMM) runs without its polishing (the refinement does it, and osqp
prints to stdout when it polishes nothing), at most 20,000 iterations. A backend
whose answer is not feasible after refinement raises :class:`~wbik.core.qp.QPError`.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..qp import QP, QPError
from .backend import Backend
from .refine import finish

_SPARSE = {"osqp", "scs", "clarabel", "highs", "piqp", "qpalm", "gurobi", "mosek"}
_CAPS = {"osqp": 20000}


def _settings(name: str, scale: float) -> dict[str, Any]:
    if name == "osqp":
        return {"eps_abs": 1e-9 * scale, "eps_rel": 1e-9, "polishing": False,
                "max_iter": _CAPS["osqp"], "raise_error": False}
    return {}


class QpsolversBackend(Backend):
    exact = False

    def __init__(self, name: str) -> None:
        if name not in qpsolvers.available_solvers:
            raise ValueError(f"unknown QP backend {name!r}; available: {list(qpsolvers.available_solvers)}")
        self.name = name
        self.max_iterations = _CAPS.get(name, 0)

    def solve(self, qp: QP) -> np.ndarray:
        P, A, G = qp.P, qp.A, qp.G
        if self.name in _SPARSE:
            P = sp.csc_matrix(P)
            A = sp.csc_matrix(A) if A is not None else None
            G = sp.csc_matrix(G) if G is not None else None
        problem = qpsolvers.Problem(P, qp.c, G, qp.h, A, qp.b, qp.lb, qp.ub)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # an iteration cap is judged below, by refinement
                sol = qpsolvers.solve_problem(problem, solver=self.name, **_settings(self.name, qp.scale()))
        except Exception as exc:  # backends raise their own types on singular or inconsistent data
            raise QPError(f"QP backend {self.name!r} failed: {exc}") from exc
        x = sol.x
        if x is None or not np.all(np.isfinite(x)):
            raise QPError(f"QP backend {self.name!r} returned no solution")
        return finish(qp, np.asarray(x, dtype=float))  # exact; raises QPError when the QP has no solution
