"""The compiled kernel of an IK step, and the check that it is there.

:class:`StepKernel` wraps the C kernel of ``step.c`` around one :class:`~wbik.core.builder.QPBuilder`'s
buffers: the rows of the frame and posture tasks, the cost matrix M = (w·Je)ᵀ(w·Je) and the Cholesky
solve of the unconstrained step, each one call from Python. It computes what the numpy path computes
(the frame rows to the bit; M and the step to rounding, M being summed in another order), so a
builder uses it when it is built and falls back to numpy when it is not: ``AVAILABLE`` says which,
``WHY_NOT`` why not. ``WBIK_KERNEL=0`` in the environment switches it off.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

_step: Any
if os.environ.get("WBIK_KERNEL", "1") == "0":  # the numpy path everywhere, to compare or to rule the kernel out
    _step, WHY_NOT = None, "the compiled kernel is switched off (WBIK_KERNEL=0)"
else:
    try:
        from . import _step  # type: ignore[attr-defined, unused-ignore]  # (absent when not built)
    except ImportError as exc:  # built when the package is installed (pyproject.toml: ext-modules)
        _step = None
        WHY_NOT = f"the compiled kernel is not built ({exc}); run `make .venv/.installed` or `pip install -e .`"
    else:
        WHY_NOT = ""

AVAILABLE = _step is not None

# (translation, target, support columns, J rows, e rows, gain (1), feedforward (6), feedforward rows (1))
FrameSegment = tuple[np.ndarray, np.ndarray, list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
PostureSegment = tuple[list[int], np.ndarray, np.ndarray]
BoxSegment = tuple[list[int], list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]
SpeedSegment = tuple[list[int], np.ndarray]  # (v indices, v_max·dt per joint)


def support_columns(model: pin.Model, frame_id: int) -> list[int]:
    """The tangent columns that move a frame: those of its joint and of every joint above it."""
    cols: list[int] = []
    j = int(model.frames[frame_id].parentJoint)
    while j > 0:
        joint = model.joints[j]
        cols += range(joint.idx_v, joint.idx_v + joint.nv)
        j = int(model.parents[j])
    return sorted(cols)


def refine_box(P: np.ndarray, c: np.ndarray, lb: np.ndarray, ub: np.ndarray, x0: np.ndarray, tol: float,
               x: np.ndarray) -> int:
    """The exact refinement of ``x0`` on a box-only QP (refine.py's rounds, compiled) into ``x``:
    1 confirmed, 0 not confirmed, −1 a reduced P was not positive definite (use the numpy form)."""
    if _step is None:
        raise RuntimeError(WHY_NOT)
    done: int = _step.refine_box(P, c, lb, ub, x0, float(tol), x)
    return done


class StepKernel:
    """The compiled rows, product and solve over one builder's buffers and one pinocchio Data.

    ``frames``, ``postures``, ``boxes`` and ``speeds`` are the segments the builder's fillers and
    limits hand over (views into its buffers and theirs); ``Je``, ``w``, ``WJe``, ``M``, ``lb``, ``ub``
    are the builder's own arrays; ``x`` receives the step.
    """

    def __init__(self, data: pin.Data, nq: int, frames: Sequence[FrameSegment], postures: Sequence[PostureSegment],
                 boxes: Sequence[BoxSegment], speeds: Sequence[SpeedSegment], Je: np.ndarray, w: np.ndarray,
                 WJe: np.ndarray, M: np.ndarray, lb: np.ndarray, ub: np.ndarray):
        if _step is None:
            raise RuntimeError(WHY_NOT)
        self.data = data
        self.x = np.zeros(Je.shape[1] - 1)
        self._jw = data.J  # a view of pinocchio's world joint Jacobians, updated in place
        self._k = _step.Kernel(self._jw, list(frames), list(postures), list(boxes), list(speeds), Je, w, WJe, M,
                               self.x, lb, ub, int(nq))
        self.fill = self._k.fill        # fill(q): every segment's rows, then the product
        self.rows = self._k.rows        # rows(q): the segments' rows only (gains and feedforward come next)
        self.shape = self._k.shape      # shape(): the frame segments' gains and feedforward
        self.product = self._k.product  # product(): WJe and M
        self.bounds = self._k.bounds    # bounds(q): lb, ub from ±inf, the box and the speed segments
        self.solve = self._k.solve      # solve(q) -> 0: x = P⁻¹(−c), admitted by every segment; −1: one refuses;
        #                                  > 0: LAPACK's info (P not positive definite)
