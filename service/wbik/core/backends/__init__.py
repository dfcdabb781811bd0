"""QP backends: ``daqp`` (default, exact), ``proxqp``, ``osqp`` and any other qpsolvers backend.

``make_backend(name)`` returns a fresh backend object (a solver keeps one: warm starts and solver
workspaces are per solver, never shared between threads).
"""

from __future__ import annotations

import functools

from .backend import Backend
from .daqp_backend import DaqpBackend
from .osqp_backend import OsqpBackend
from .proxqp_backend import ProxqpBackend
from .refine import finish, refine

DEFAULT_BACKEND = "daqp"

_DIRECT = {"daqp": DaqpBackend, "proxqp": ProxqpBackend, "osqp": OsqpBackend}


def available_backends() -> list[str]:
    """The backends a solver can use here: daqp, proxqp and osqp (direct) and what qpsolvers finds installed
    (a fresh list each call: the caller may change it)."""
    return list(_installed())


@functools.cache
def _installed() -> tuple[str, ...]:
    """qpsolvers is imported here, on first use, not with the core: it imports scipy's optimisers and
    sparse matrices and probes every solver it knows, a start-up cost that a tool reading a log or a
    worker that never leaves daqp should not pay."""
    import qpsolvers

    return tuple(sorted(set(_DIRECT) | set(qpsolvers.available_solvers)))


def make_backend(name: str) -> Backend:
    if name in _DIRECT:
        return _DIRECT[name]()
    from .qpsolvers_backend import QpsolversBackend  # on first use, as above

    return QpsolversBackend(name)  # raises ValueError for an unknown name


__all__ = ["Backend", "DEFAULT_BACKEND", "DaqpBackend", "OsqpBackend", "ProxqpBackend",
           "available_backends", "finish", "make_backend", "refine"]
