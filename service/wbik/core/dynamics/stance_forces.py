"""Stance-force distribution: the contact forces that hold the base, as a small QP.

For k stance feet with world forces f_i (the ground pushing on the foot), the base rows of the
floating-base equations of motion M v̇ + h = Sᵀτ + Σ J_iᵀ f_i read, statically,

    A f = b,   A = [J_1,baseᵀ … J_k,baseᵀ] (6 × 3k),   b = g_base(q) + w_extra

with J_i,base the base columns of foot i's linear Jacobian (world axes) and w_extra the base
generalised force of any extra wrench the contacts must supply (a desired acceleration). Each f_i
is written in its contact frame, f_i = C_i f̂_i (:mod:`.friction_cone`), and the QP is

    minimise    ‖W (A f − b)‖² + ε ‖f‖²
    subject to  |f̂_t1|, |f̂_t2| ≤ μ f̂_n,   f_min ≤ f̂_n ≤ f_max        (per stance foot)

solved in scaled units: x = f̂/s with s = m·g the weight, Â = D·A·blkdiag(C_i) and b̂ = D·b/s with
D = diag(W_f, W_f, W_f, W_τ/L, W_τ/L, W_τ/L) (L the feet's mean distance from the base), i.e.

    P = 2(ÂᵀÂ + εI),   c = −2Âᵀb̂,

so every row is O(1) and only the ratio ε/W² matters: with balance achievable inside the cones the
residual ‖Af − b‖ is of order ε/W²·s (measured ≤ 2e-10·s on random stances), and among the
balancing distributions the least-norm one is chosen. When no balancing
distribution exists (two feet whose line misses the centre of mass, too little friction) the QP
still returns the closest one inside the cones; the residual says by how much it misses.

Because P = 2(ÂᵀÂ + εI) ≻ 0 the minimiser is unique; when the unconstrained minimiser
x* = −P⁻¹c (one Cholesky solve) already satisfies every cone and bound, it is the solution (KKT with
zero multipliers) and no solver is called. Otherwise :meth:`StanceForceQP._solve` hands the QP to
one of the core's backends (:mod:`wbik.core.backends`; daqp by default, exact on its active set).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..backends import Backend, make_backend
from ..qp import QP, QPError
from .friction_cone import pyramid_rows

# per number of stance feet: lb, ub, G, h, [G; −I; I], [h; −lb; ub], a 6 × 3k scratch
_Buffers = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]

DEFAULT_BACKEND = "daqp"  # dual active set: exact on its active constraints
RETRY_BACKEND = "proxqp"  # proximal interior point: what solves a stance the backend gave up on


@dataclass
class StanceForceOptions:
    mu: float = 0.6                    # friction coefficient of the pyramid
    f_min: float = 0.0                 # N, least normal force of a stance foot
    f_max: float | None = None         # N, largest normal force of a stance foot (None: 2·m·g)
    weight_force: float = 1.0          # W on the (scaled) force rows
    weight_torque: float = 1.0         # W on the (scaled) torque rows
    regularization: float = 1e-10      # ε, scaled units: residual ≈ ε/W² of the weight
    backend: str = DEFAULT_BACKEND

    def validate(self) -> None:
        if not (np.isfinite(self.mu) and self.mu > 0):
            raise ValueError(f"friction coefficient must be positive, got {self.mu!r}")
        if not (np.isfinite(self.f_min) and self.f_min >= 0):
            raise ValueError(f"f_min must be ≥ 0, got {self.f_min!r}")
        if self.f_max is not None and not (np.isfinite(self.f_max) and self.f_max > self.f_min):
            raise ValueError(f"f_max must exceed f_min ({self.f_min}), got {self.f_max!r}")
        for name in ("weight_force", "weight_torque", "regularization"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")


@dataclass
class StanceForceResult:
    forces: np.ndarray        # k × 3, world axes (N)
    residual: np.ndarray      # A f − b (6): base force (N) then torque about the base origin (N·m), base axes
    solver_called: bool       # False: the unconstrained minimiser was inside the cones


class StanceForceQP:
    """The QP of the module docstring for one robot's scales, with per-stance-count buffers cached.

    ``weight`` is s = m·g (N) and ``length`` L (m), the scales of the force and torque rows.
    """

    def __init__(self, weight: float, length: float, options: StanceForceOptions | None = None):
        self.options = o = options or StanceForceOptions()
        o.validate()
        if not (weight > 0 and length > 0):
            raise ValueError("the force and length scales must be positive")
        self.weight, self.length = float(weight), float(length)
        self.f_max = o.f_max if o.f_max is not None else 2.0 * self.weight
        self.dw = np.array([o.weight_force] * 3 + [o.weight_torque / length] * 3)
        self._Gf = pyramid_rows(o.mu)
        self._cache: dict[int, _Buffers] = {}
        self.backend = make_backend(o.backend)   # one per QP object (backends keep workspaces)
        self._retry: Backend | None = None       # made when the backend first fails
        self.retries = 0                         # solves the retry backend did after the backend failed

    def _solve(self, P: np.ndarray, c: np.ndarray, G: np.ndarray,
               h: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        """min ½ xᵀPx + cᵀx s.t. G x ≤ h, lb ≤ x ≤ ub, by the core's backend; when an active-set backend
        gives up (daqp cycles on some degenerate stances: the cones' rows and the box meet at one vertex),
        once more by :data:`RETRY_BACKEND`, an interior-point method that does not cycle (``retries``
        counts those calls). Raises QPError when that fails too."""
        qp = QP(P, c, None, None, lb, ub, G, h)
        try:
            return self.backend.solve(qp)
        except QPError:
            if self.backend.name == RETRY_BACKEND:
                raise
            if self._retry is None:
                self._retry = make_backend(RETRY_BACKEND)
            self.retries += 1
            return self._retry.solve(qp)

    def _buffers(self, k: int) -> _Buffers:
        hit = self._cache.get(k)
        if hit is None:
            o, s, n = self.options, self.weight, 3 * k
            lb = np.tile([-o.mu * self.f_max / s, -o.mu * self.f_max / s, o.f_min / s], k)
            ub = np.tile([o.mu * self.f_max / s, o.mu * self.f_max / s, self.f_max / s], k)
            G = np.zeros((4 * k, n))
            for i in range(k):
                G[4 * i:4 * i + 4, 3 * i:3 * i + 3] = self._Gf
            # every inequality at once for the shortcut's test: [G; −I; I] x ≤ [0; −lb; ub]
            Gall = np.vstack([G, -np.eye(n), np.eye(n)])
            hall = np.concatenate([np.zeros(4 * k), -lb, ub])
            hit = self._cache[k] = (lb, ub, G, np.zeros(4 * k), Gall, hall, np.empty((6, n)))
        return hit

    def solve(self, A: np.ndarray, b: np.ndarray, frames: list[np.ndarray | None]) -> StanceForceResult:
        """Forces for ``A`` (6 × 3k), ``b`` (6) and contact frames C_i (None: flat ground, C = I).

        Raises :class:`~wbik.core.qp.QPError` when the backend fails.
        """
        o, s = self.options, self.weight
        k = len(frames)
        n = 3 * k
        lb, ub, G, h, Gall, hall, AC = self._buffers(k)
        # Â = D_w · A · blkdiag(C_i), x = f̂ / s
        tilted = any(C is not None for C in frames)
        if tilted:
            for i, C in enumerate(frames):
                AC[:, 3 * i:3 * i + 3] = A[:, 3 * i:3 * i + 3] if C is None else A[:, 3 * i:3 * i + 3].dot(C)
        else:
            AC[:] = A
        Ah = self.dw[:, None] * AC
        P = Ah.T.dot(Ah)
        P.flat[::n + 1] += o.regularization
        P *= 2.0
        c = (-2.0 / s) * Ah.T.dot(self.dw * b)
        # shortcut: the unconstrained minimiser, when it satisfies the cones and bounds
        _, x, info = lapack.dposv(P, -c)
        solver_called = not (info == 0 and (Gall.dot(x) <= hall).all())
        if solver_called:
            x = self._solve(P, c, G, h, lb, ub)
        f = s * x.reshape(k, 3)
        if tilted:
            f = np.array([fh if C is None else C.dot(fh) for C, fh in zip(frames, f)])
        return StanceForceResult(f, A.dot(f.reshape(-1)) - b, solver_called)


__all__ = ["DEFAULT_BACKEND", "QPError", "StanceForceOptions", "StanceForceQP", "StanceForceResult"]
