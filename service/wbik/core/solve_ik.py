"""``solve_ik``: one IK step as a function, for a list of tasks and limits at a configuration.

    dq = solve_ik(config, tasks, limits, damping=1e-6, backend="daqp")
    qp = build_qp(config, tasks, limits, damping)      # P, c, A, b, G, h, lb, ub

Both go through the same :class:`~wbik.core.builder.QPBuilder` that :class:`~wbik.core.solver.IKSolver`
keeps, laid out afresh on every call: convenient for one-off steps, tests and notebooks. A loop
holds an :class:`~wbik.core.solver.IKSolver` instead (buffers laid out once, warm starts).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .backends import DEFAULT_BACKEND, available_backends, make_backend
from .builder import QPBuilder
from .configuration import Configuration
from .limits import Limit
from .qp import QP, QPError
from .tasks import Task


def build_qp(config: Configuration, tasks: Sequence[Task], limits: Sequence[Limit],
             damping: float = 1e-6) -> QP:
    """The QP of one step at ``config`` (arrays of its own)."""
    b = QPBuilder(config.robot, tasks, limits, damping)
    b.fill(config)
    b.fill_constraints(config)
    return b.qp().copy()


def solve_qp(qp: QP, backend: str = DEFAULT_BACKEND) -> np.ndarray:
    """The minimiser of ``qp`` by ``backend`` (raises QPError when there is none)."""
    return make_backend(backend).solve(qp)


def solve_ik(config: Configuration, tasks: Sequence[Task], limits: Sequence[Limit], damping: float = 1e-6,
             backend: str = DEFAULT_BACKEND) -> np.ndarray:
    """The step Δq of one IK iteration at ``config`` (the backend is always called)."""
    return solve_qp(build_qp(config, tasks, limits, damping), backend)


__all__ = ["QP", "QPError", "available_backends", "build_qp", "solve_ik", "solve_qp"]
