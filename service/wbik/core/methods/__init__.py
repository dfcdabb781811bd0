"""IK methods: one interface (:class:`Method`), one file per method, selectable by name.

The default step is the QP itself (``IKSolver(method="qp")``: the solver's builder and backend).
The textbook methods are thin variants over the same builder: each reads the weighted rows the
QP is made of and computes its own step, ``method.step(solver, builder) -> Δq``. ``METHODS`` maps
each name to its class; a solver makes its own instance (``make_method``), which holds the method's
parameters (set from a solve's options by ``configure``) and whatever it keeps between steps.

=====================  ============================================================================
``qp``                 the weighted QP with hard tasks and limits (default; the solver's backend)
``pinv``               J⁺e, J⁺ = Jᵀ(JJᵀ)⁻¹ (SVD; least-norm)
``weighted_pinv``      M⁻¹Jᵀ(JM⁻¹Jᵀ)⁻¹e, metric M from ``metric`` or the velocity limits
``dls``                Jᵀ(JJᵀ + λ²I)⁻¹e, λ = ``dls_lambda``
``nullspace``          J⁺e + (I − J⁺J)k∇w, w = Σ leg manipulability, k = ``nullspace_gain``
``jacobian_transpose`` αJᵀe, Cauchy step then Armijo backtracking
``gauss_newton``       (JᵀJ + εI)⁻¹Jᵀe with backtracking
``newton``             −H⁻¹∇f with the second-order term, H made positive definite, backtracking
``placo``              placo's KinematicsSolver, one step, on the same tasks (the reference)
=====================  ============================================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import Method
from .dls import DLSMethod
from .gauss_newton import GaussNewtonMethod
from .jacobian_transpose import JacobianTransposeMethod
from .newton import NewtonMethod
from .nullspace import NullspaceMethod
from .pinv import PinvMethod
from .placo_reference import PlacoMethod
from .weighted_pinv import WeightedPinvMethod

if TYPE_CHECKING:
    from ..problem import IKOptions

METHODS: dict[str, type[Method]] = {
    m.name: m
    for m in (
        PinvMethod,
        WeightedPinvMethod,
        DLSMethod,
        NullspaceMethod,
        JacobianTransposeMethod,
        GaussNewtonMethod,
        NewtonMethod,
        PlacoMethod,
    )
}

#: every method a solve accepts, the QP first
METHOD_NAMES: tuple[str, ...] = ("qp", *METHODS)


def make_method(name: str, options: IKOptions | None = None) -> Method:
    """A new instance of method ``name`` (not ``qp``), its parameters from ``options`` when given."""
    kind = METHODS.get(name)
    if kind is None:
        raise ValueError(f"unknown method {name!r}; available: {list(METHOD_NAMES)}")
    method = kind()
    if options is not None:
        method.configure(options)
    return method


__all__ = ["METHODS", "METHOD_NAMES", "Method", "make_method"]
