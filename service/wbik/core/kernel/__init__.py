"""The compiled kernel of an IK step, optional, and the check that it is there.

:class:`StepKernel` wraps the C kernel of ``step.c`` around one :class:`~wbik.core.builder.QPBuilder`'s
buffers: the rows of the frame and posture tasks with their shaping and weights, the Gram matrix of
the weighted rows (P and −c) and the Cholesky solve of the unconstrained step, each one call from
Python. It computes what the numpy path computes (the rows to the bit; P and the step to rounding,
the products being summed in another order), so a builder uses it when it is there and takes the numpy path when it is
not. ``AVAILABLE`` says which; ``WHY_NOT`` is empty when it is available and says why not otherwise.
``WBIK_KERNEL=0`` in the environment, read at import, switches it off (``SWITCHED_OFF``).

The kernel calls LAPACK's ``dposv`` from scipy (``scipy.linalg.cython_lapack``, scipy's public
Cython interface): its capsule's C signature is checked here, with the type name Cython gives to
scipy's ``double`` read as ``double``, before the pointer is handed to the kernel.
"""

from __future__ import annotations

import ctypes
import os
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

SWITCHED_OFF = os.environ.get("WBIK_KERNEL", "1") == "0"

_DPOSV = "void (char *, int *, int *, double *, int *, double *, int *, int *)"
_CYTHON_TYPE = re.compile(r"\b__pyx_t_\w+?_d\b")  # Cython's mangled name of scipy's ``ctypedef double d``


def _signature(name: bytes | None) -> str:
    """A capsule's C signature with Cython's mangled name of ``double`` read as ``double``."""
    return " ".join(_CYTHON_TYPE.sub("double", (name or b"").decode()).split())


def _dposv_capsule() -> object:
    """scipy's dposv capsule after its signature was checked (ImportError when it is not that function)."""
    from scipy.linalg import cython_lapack

    capsule = cython_lapack.__pyx_capi__["dposv"]
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    signature = _signature(get_name(capsule))
    if signature != _DPOSV:
        raise ImportError(f"scipy's dposv has an unexpected signature ({signature!r})")
    return capsule


def _load() -> tuple[Any, str]:
    if SWITCHED_OFF:  # the numpy path everywhere, to compare or to rule the kernel out
        return None, "the compiled kernel is switched off (WBIK_KERNEL=0)"
    try:
        from . import _step  # type: ignore[attr-defined, unused-ignore]  # (absent when not built)
    except ImportError as exc:  # built when the package is installed (pyproject.toml: ext-modules)
        return None, f"the compiled kernel is not built ({exc}); run `make .venv/.installed` or `pip install -e .`"
    try:
        _step.set_dposv(_dposv_capsule())
    except (ImportError, KeyError, AttributeError, TypeError, ValueError) as exc:
        return None, f"the compiled kernel cannot call LAPACK's dposv: {exc}"
    return _step, ""


_step, WHY_NOT = _load()
AVAILABLE = _step is not None

# (translation, target, support columns, J rows, e rows, w rows, weight, enabled, gain (1), feedforward,
#  feedforward rows (1)); the last five are a task's own arrays (Task.weight, Task.shaping_arrays)
FrameSegment = tuple[np.ndarray, np.ndarray, list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                     np.ndarray, np.ndarray, np.ndarray]
# (q indices, ref, e rows, w rows, weight, enabled, gain (1), feedforward, feedforward rows (1))
PostureSegment = tuple[list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                       np.ndarray]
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
    limits hand over (views into its buffers and the tasks' and limits' own arrays); ``stacked``,
    ``w``, ``weighted``, ``gram``, ``lb``, ``ub`` are the builder's arrays; ``x`` receives the step.
    """

    def __init__(self, data: pin.Data, nq: int, frames: Sequence[FrameSegment], postures: Sequence[PostureSegment],
                 boxes: Sequence[BoxSegment], speeds: Sequence[SpeedSegment], stacked: np.ndarray, w: np.ndarray,
                 weighted: np.ndarray, gram: np.ndarray, lb: np.ndarray, ub: np.ndarray):
        if _step is None:
            raise RuntimeError(WHY_NOT)
        self.data = data
        self.x = np.zeros(stacked.shape[1] - 1)
        self._jw = data.J  # a view of pinocchio's world joint Jacobians, updated in place
        self._k = _step.Kernel(self._jw, list(frames), list(postures), list(boxes), list(speeds), stacked, w,
                               weighted, gram, self.x, lb, ub, int(nq))
        self.fill = self._k.fill        # fill(q): every segment's rows, shaping and weights, then the product
        self.bounds = self._k.bounds    # bounds(q): lb, ub from ±inf, the box and the speed segments
        self.solve = self._k.solve      # solve(q) -> 0: x = P⁻¹(−c), admitted by every segment; −1: one refuses;
        #                                  > 0: LAPACK's info (P not positive definite)
