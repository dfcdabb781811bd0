"""The one place where tasks and limits become a QP.

For the tangent step Δq (size nv, free-flyer part included):

    minimise    ½ Σ_i ‖W_i (J_i Δq − e*_i)‖² + ½ λ ‖Δq‖²
    subject to  J_h Δq = e*_h                 (hard tasks)
                G Δq ≤ h                      (limit rows)
                lb ≤ Δq ≤ ub                  (limit boxes)

with e*_i = gain_i·e_i + feedforward_i (see :mod:`wbik.core.tasks.task`). So

    P = Σ J_iᵀ W_i² J_i + λ I,        c = −Σ J_iᵀ W_i² e*_i.

:class:`QPBuilder` lays the buffers out once for a list of tasks and limits: every soft row goes
into one matrix ``stacked`` = [J | e*] (m × (nv+1)) with a weight per row (``w``), followed by the
damping rows √λ·I (e = 0); with ``weighted`` = w ∘ stacked, the Gram matrix
``gram`` = weightedᵀ weighted holds P = gram[:nv, :nv] and −c = gram[:nv, nv]: the whole cost in one
matrix product. Tasks fill their rows through their kind's :class:`~wbik.core.tasks.task.RowFiller`
(tracked tasks first, so their rows are a prefix); hard tasks fill A, b; limits fill lb, ub, G, h.

Every fill reads the tasks again — targets, weights, gains, feedforward, from the arrays each task
holds — so whatever a user changed on a task since the last fill is in this one (the rule is in
:mod:`wbik.core.tasks.task`); nothing is cached between fills but the layout. Only adding or
removing a task or a limit needs a new builder.

The compiled kernel (:mod:`wbik.core.kernel`) does the hot part when it is built: the frame and
posture rows with their shaping and weights, the product, the joint-limit boxes and the Cholesky
solve, each one call on these same buffers; the fillers hand it their segments when the builder
first fills (``native_segments``), and keep to Python what it does not do (orientation errors, CoM
rows, hard rows, other limits). ``native=False`` keeps everything in numpy (the same answers: the
rows to the bit, P and the step to rounding).

:meth:`QPBuilder.unconstrained` is the exact shortcut: P ≻ 0, so the QP has one minimiser, and
when the unconstrained one Δq* = −P⁻¹c (one Cholesky solve) satisfies every limit, the KKT
conditions hold with zero multipliers and Δq* *is* the QP's solution: no solver is needed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.linalg import lapack

from . import kernel
from .configuration import Configuration
from .limits import Limit
from .qp import QP
from .robot import Robot
from .tasks import Task
from .tasks.task import RowFiller

_Fill = tuple[Callable[[Configuration, np.ndarray, np.ndarray], None], np.ndarray, np.ndarray]  # fill, J, e


def checked_damping(value: float) -> float:
    """λ as a float, finite and non-negative, or ValueError."""
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"damping must be finite and non-negative, got {value!r}")
    return float(value)


def _groups(tasks: Sequence[Task], robot: Robot, own_fillers: bool = True) -> list[RowFiller[Any]]:
    """Fillers for ``tasks``: one per (filler kind, tracked), tracked groups first, in order of first
    appearance. Without ``own_fillers`` every task fills its own rows (exactly ``dim`` of them: hard
    tasks, whose rows are constraints, cannot carry the padding rows a kind's filler may add)."""
    order: dict[tuple[type[RowFiller[Any]], bool], list[Task]] = {}
    for t in tasks:
        order.setdefault((t.row_filler if own_fillers else RowFiller, bool(t.tracked)), []).append(t)
    keys = sorted(order, key=lambda k: not k[1])  # stable: tracked groups first
    return [kind(order[(kind, tracked)], robot) for kind, tracked in keys]


class QPBuilder:
    """Buffers of one step's QP for fixed lists of tasks and limits; ``fill(config)`` then read."""

    def __init__(self, robot: Robot, tasks: Sequence[Task], limits: Sequence[Limit], damping: float = 1e-6,
                 native: bool = True):
        self.robot = robot
        self.nv = nv = robot.nv
        self.tasks = list(tasks)
        self.limits = list(limits)
        self.tracked = [t for t in self.tasks if t.tracked]
        soft = [t for t in self.tasks if not t.hard]
        hard = [t for t in self.tasks if t.hard]

        # soft rows: [fillers' rows | damping rows]
        self.soft = _groups(soft, robot)
        self.rows_tasks = r = sum(f.rows for f in self.soft)
        self.rows_tracked = sum(f.rows for f in self.soft if f.tasks[0].tracked)
        m = r + nv
        self.stacked = np.zeros((m, nv + 1))
        self.weighted = np.zeros((m, nv + 1))
        self.gram = np.zeros((nv + 1, nv + 1))
        self.w = np.zeros(m)
        self.stacked[r + np.arange(nv), np.arange(nv)] = 1.0
        self.P = self.gram[:nv, :nv]
        self._minus_c = self.gram[:nv, nv]
        self.c = np.zeros(nv)
        # 1 per soft task in filler order, 0 for one switched off (set_enabled): a factor of its weights
        self._enabled = np.ones(len(soft))
        self._task_index: dict[int, int] = {}
        self._soft_views = []
        row = k = 0
        for f in self.soft:
            rows = slice(row, row + f.rows)
            self._soft_views.append((f, self.stacked[rows, :nv], self.stacked[rows, nv], self.w[rows],
                                     self._enabled[k:k + len(f.tasks)]))
            for t in f.tasks:
                self._task_index[id(t)] = k
                k += 1
            row += f.rows
        for f, J, _, _, _ in self._soft_views:
            getattr(f, "prepare", lambda J: None)(J)
        self.damping = damping

        # hard rows: A Δq = b
        self.hard = _groups(hard, robot, own_fillers=False)
        mh = sum(f.rows for f in self.hard)
        A, b = np.zeros((mh, nv)), np.zeros(mh)
        self.A: np.ndarray | None = A if mh else None
        self.b: np.ndarray | None = b if mh else None
        self._hard_views = []
        row = 0
        for f in self.hard:
            self._hard_views.append((f, A[row:row + f.rows], b[row:row + f.rows]))
            getattr(f, "prepare", lambda J: None)(A[row:row + f.rows])
            row += f.rows

        # limits: boxes and rows
        self.lb = np.full(nv, -np.inf)
        self.ub = np.full(nv, np.inf)
        n_in = [lim.inequality_rows(robot) for lim in self.limits]
        G, h = np.zeros((sum(n_in), nv)), np.zeros(sum(n_in))
        self.G: np.ndarray | None = G if sum(n_in) else None
        self.h: np.ndarray | None = h if sum(n_in) else None
        self._rows_limits = []
        row = 0
        for lim, n in zip(self.limits, n_in):
            if n:
                self._rows_limits.append((lim, G[row:row + n], h[row:row + n]))
                row += n

        # residuals of the tracked tasks, in their order
        where = {}
        for f, _, ev, _, _ in self._soft_views:
            for i, t in enumerate(f.tasks):
                where[id(t)] = (f, ev, i)
        for f, _, bv in self._hard_views:
            for i, t in enumerate(f.tasks):
                where[id(t)] = (f, bv, i)
        self._res_where = [where[id(t)] for t in self.tracked]
        f0 = self.soft[0] if self.soft else None
        self._res_simple = (f0 is not None and f0.tasks == self.tracked and not self.hard)
        self.config: Configuration | None = None
        self._wcol = self.w[:, None]
        self._weighted_T = self.weighted.T
        # the compiled kernel (kernel.StepKernel), made at the first fill: it needs the Data it reads
        self.native = native

    @property
    def damping(self) -> float:
        """λ of the damping rows (written into their weights: a change needs no new layout)."""
        return self._damping

    @damping.setter
    def damping(self, value: float) -> None:
        self._damping = checked_damping(value)
        self.w[self.rows_tasks:] = math.sqrt(self._damping)

    @property
    def native(self) -> bool:
        """Whether the compiled kernel fills, multiplies and solves (when it is built; else numpy does)."""
        return self._native

    @native.setter
    def native(self, on: bool) -> None:
        self._native = bool(on) and kernel.AVAILABLE
        self._kernel: kernel.StepKernel | None = None
        self._python_limits = list(self.limits)

    def set_enabled(self, task: Task, enabled: bool) -> None:
        """Switch a soft task's rows off (weight 0) or back on, without a new layout."""
        self._enabled[self._task_index[id(task)]] = 1.0 if enabled else 0.0

    # -- filling --------------------------------------------------------------------------------
    def _make_kernel(self, config: Configuration) -> None:
        """Hand the native fillers' segments to a compiled kernel reading ``config.data``; the rest
        (hard rows, other kinds, the orientation errors) stays with Python."""
        frames: list[kernel.FrameSegment] = []
        postures: list[kernel.PostureSegment] = []
        fills: list[_Fill] = []
        self._python_soft = []
        for f, J, e, w, on in self._soft_views:
            if f.native:
                rest = f.native_segments(config.data, J, e, w, on, frames, postures)
                if rest is not None:
                    fills.append((rest, J, e))
            else:
                fills.append((f.fill, J, e))
                self._python_soft.append((f, e, w, on))
        fills += [(f.fill, Av, bv) for f, Av, bv in self._hard_views]
        boxes: list[kernel.BoxSegment] = []
        speeds: list[kernel.SpeedSegment] = []
        self._python_limits = []
        for lim in self.limits:
            box, speed = lim.native_box(), lim.native_speed()
            if box is not None:
                boxes.append(box)
            elif speed is not None:
                speeds.append(speed)
            else:
                self._python_limits.append(lim)
        self._kernel = kernel.StepKernel(config.data, self.robot.nq, frames, postures, boxes, speeds, self.stacked,
                                         self.w, self.weighted, self.gram, self.lb, self.ub)
        self._python_fills = fills

    def fill(self, config: Configuration) -> None:
        """Rows of every task (read from the tasks now) and P, c at ``config`` (its kinematics computed)."""
        self.config = config
        k = self._kernel
        if self._native and (k is None or k.data is not config.data):
            self._make_kernel(config)
            k = self._kernel
        if k is None:
            for f, J, e, w, on in self._soft_views:
                f.fill(config, J, e)
                f.shape(e)
                f.fill_weights(w, on)
            for f, Av, bv in self._hard_views:
                f.fill(config, Av, bv)
                f.shape(bv)
            np.multiply(self.stacked, self._wcol, out=self.weighted)
            np.dot(self._weighted_T, self.weighted, out=self.gram)
            return
        for fill, J, e in self._python_fills:  # first: the kernel shapes the frame rows Python completes
            fill(config, J, e)
        for f, e, w, on in self._python_soft:
            f.shape(e)
            f.fill_weights(w, on)
        for f, _, bv in self._hard_views:
            f.shape(bv)
        k.fill(config.q)

    def fill_constraints(self, config: Configuration) -> None:
        """lb, ub and G, h at ``config``."""
        lb, ub = self.lb, self.ub
        k = self._kernel
        if k is not None:
            k.bounds(config.q)  # ±inf, then the limits the kernel holds
        else:
            lb.fill(-np.inf)
            ub.fill(np.inf)
        for lim in self._python_limits:
            lim.fill_bounds(config, lb, ub)
        for lim, Gv, hv in self._rows_limits:
            lim.fill_inequality(config, Gv, hv)

    # -- reading --------------------------------------------------------------------------------
    def qp(self) -> QP:
        """The QP of the last fill (``fill_constraints`` must have run at the same configuration)."""
        np.negative(self._minus_c, out=self.c)
        return QP(self.P, self.c, self.A, self.b, self.lb, self.ub, self.G, self.h)

    def residuals(self) -> np.ndarray:
        """‖e_i‖ of each tracked task at the last fill: its plain error, target − value, whatever its shaping."""
        if self._res_simple:
            f, _, ev, _, _ = self._soft_views[0]
            return f.residuals(ev)
        cache: dict[int, np.ndarray] = {}
        out = np.empty(len(self.tracked))
        for i, (f, ev, k) in enumerate(self._res_where):
            r = cache.get(id(f))
            if r is None:
                r = cache[id(f)] = f.residuals(ev)
            out[i] = r[k]
        return out

    def cost(self) -> float:
        """½ Σ ‖W e*‖² over the tracked tasks at the last fill (hard ones included, with their weights)."""
        we = self.weighted[: self.rows_tracked, self.nv]
        total = 0.5 * float(we.dot(we))
        for f, _, bv in self._hard_views:
            for k, t in enumerate(f.tasks):
                if t.tracked:
                    e = bv[f.task_rows(k)] * t.weight
                    total += 0.5 * float(e.dot(e))
        return total

    def weighted_rows(self, tracked_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """J_w = [W_i J_i] and e_w = [W_i e*_i] over the tasks (hard ones with their weights; no damping rows)."""
        stop = self.rows_tracked if tracked_only else self.rows_tasks
        J = [self.weighted[:stop, : self.nv]]
        e = [self.weighted[:stop, self.nv]]
        for f, Av, bv in self._hard_views:
            for k, t in enumerate(f.tasks):
                if tracked_only and not t.tracked:
                    continue
                rows = f.task_rows(k)
                w = np.broadcast_to(t.weight, (f.dims[k],))
                J.append(Av[rows] * w[:, None])
                e.append(bv[rows] * w)
        return np.vstack(J), np.concatenate(e)

    # -- the step -------------------------------------------------------------------------------
    def unconstrained(self, config: Configuration) -> np.ndarray | None:
        """−P⁻¹c when it is the QP's solution (no hard task, every limit admits it), else None."""
        if self.A is not None:
            return None
        x: np.ndarray
        k = self._kernel
        if k is not None:
            if k.solve(config.q) != 0:  # not positive definite, or a limit the kernel holds refuses x
                return None
            x = k.x.copy()
        else:
            _, x, info = lapack.dposv(self.P, self._minus_c)
            if info != 0:
                return None
        for lim in self._python_limits:
            if not lim.admits(config, x):
                return None
        return x
