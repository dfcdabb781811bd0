"""The one place where tasks and limits become a QP.

For the tangent step Δq (size nv, free-flyer part included):

    minimise    ½ Σ_i ‖W_i (J_i Δq − e*_i)‖² + ½ λ ‖Δq‖²
    subject to  J_h Δq = e*_h                 (hard tasks)
                G Δq ≤ h                      (limit rows)
                lb ≤ Δq ≤ ub                  (limit boxes)

with e*_i = gain_i·e_i + feedforward_i (see :mod:`wbik.core.tasks.task`). So

    P = Σ J_iᵀ W_i² J_i + λ I,        c = −Σ J_iᵀ W_i² e*_i.

:class:`QPBuilder` lays the buffers out once for a list of tasks and limits: every soft row goes
into one augmented matrix Je = [J | e*] (m × (nv+1)) with a weight per row, followed by the damping
rows √λ·I (e = 0); then with M = (w·Je)ᵀ(w·Je), P = M[:nv, :nv] and c = −M[:nv, nv] — the whole cost
in one matrix product. Tasks fill their rows through their kind's :class:`~wbik.core.tasks.task.RowFiller`
(tracked tasks first, so their rows are a prefix); hard tasks fill A, b; limits fill lb, ub, G, h.
Targets are read at every fill, so moving a target in place needs no rebuild; a change of any
task's weight is picked up at the next fill.

The compiled kernel (:mod:`wbik.core.kernel`) does the hot part when it is built: the frame and
posture rows, the product, the joint-limit box and the Cholesky solve, each one call on these same
buffers; the fillers hand it their segments when the builder first fills (``native_segments``), and
keep to Python what it does not do (orientation errors, CoM rows, hard rows, other limits).
``native=False`` keeps everything in numpy (the tests' reference).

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
        if not (np.isfinite(damping) and damping >= 0):
            raise ValueError(f"damping must be finite and non-negative, got {damping!r}")
        self.robot = robot
        self.nv = nv = robot.nv
        self.tasks = list(tasks)
        self.limits = list(limits)
        self.damping = float(damping)
        self.tracked = [t for t in self.tasks if t.tracked]
        self._disabled: set[int] = set()
        soft = [t for t in self.tasks if not t.hard]
        hard = [t for t in self.tasks if t.hard]

        # soft rows: [fillers' rows | damping rows]
        self.soft = _groups(soft, robot)
        self._soft_rows = []
        r = 0
        for f in self.soft:
            self._soft_rows.append((f, r, r + f.rows))
            r += f.rows
        self.rows_tasks = r
        self.rows_tracked = sum(f.rows for f in self.soft if f.tasks[0].tracked)
        m = r + nv
        self.Je = np.zeros((m, nv + 1))
        self.WJe = np.zeros((m, nv + 1))
        self.M = np.zeros((nv + 1, nv + 1))
        self.w = np.zeros(m)
        self.Je[r + np.arange(nv), np.arange(nv)] = 1.0
        self.P = self.M[:nv, :nv]
        self._mc = self.M[:nv, nv]       # = −c
        self.c = np.zeros(nv)
        self._views = [(f, self.Je[a:b, :nv], self.Je[a:b, nv]) for f, a, b in self._soft_rows]
        for f, Jv, _ in self._views:
            getattr(f, "prepare", lambda J: None)(Jv)

        # hard rows: A Δq = b
        self.hard = _groups(hard, robot, own_fillers=False)
        mh = sum(f.rows for f in self.hard)
        A, b = np.zeros((mh, nv)), np.zeros(mh)
        self.A: np.ndarray | None = A if mh else None
        self.b: np.ndarray | None = b if mh else None
        self._hard_views = []
        r = 0
        for f in self.hard:
            self._hard_views.append((f, A[r:r + f.rows], b[r:r + f.rows]))
            getattr(f, "prepare", lambda J: None)(A[r:r + f.rows])
            r += f.rows

        # limits: boxes and rows
        self.lb = np.full(nv, -np.inf)
        self.ub = np.full(nv, np.inf)
        n_in = [lim.inequality_rows(robot) for lim in self.limits]
        G, h = np.zeros((sum(n_in), nv)), np.zeros(sum(n_in))
        self.G: np.ndarray | None = G if sum(n_in) else None
        self.h: np.ndarray | None = h if sum(n_in) else None
        self._rows_limits = []
        r = 0
        for lim, k in zip(self.limits, n_in):
            if k:
                self._rows_limits.append((lim, G[r:r + k], h[r:r + k]))
                r += k

        # residuals of the tracked tasks, in their order
        where = {}
        for views in (self._views, self._hard_views):
            for f, _, ev in views:
                for k, t in enumerate(f.tasks):
                    if t.tracked:
                        where[id(t)] = (f, ev, k)
        self._res_where = [where[id(t)] for t in self.tracked]
        f0 = self.soft[0] if self.soft else None
        self._res_simple = (f0 is not None and f0.tasks == self.tracked and not self.hard)
        self._shaped = False
        self._weights_version = -1         # of w as a whole (-1: refresh at the next fill)
        self._task_weights_version = -1    # of _w_tasks, the rows' weights with every task on
        self._w_tasks = np.zeros(self.rows_tasks)
        self.config: Configuration | None = None
        # what fill() runs, bound once: the fillers and views, the weight column, M's left factor
        self._fills: list[_Fill] = [(f.fill, Jv, ev) for f, Jv, ev in self._views]
        self._fills += [(f.fill, Av, bv) for f, Av, bv in self._hard_views]
        self._wcol = self.w[:, None]
        self._WJeT = self.WJe.T
        # the compiled kernel (kernel.StepKernel), made at the first fill: it needs the Data it reads
        self.native = native

    @property
    def native(self) -> bool:
        """Whether the compiled kernel fills, multiplies and solves (when it is built; else numpy does)."""
        return self._native

    @native.setter
    def native(self, on: bool) -> None:
        self._native = bool(on) and kernel.AVAILABLE
        self._kernel: kernel.StepKernel | None = None
        self._python_fills = self._fills
        self._python_limits = list(self.limits)

    # -- weights --------------------------------------------------------------------------------
    def _refresh_weights(self) -> None:
        # The tasks' row weights are rebuilt only when a weight changed (Task.weights_version); a
        # task switched off or on (the solve's polishing pass, twice a solve) only copies them back
        # and zeroes its rows: rebuilding them cost a tenth of a Go1 stance solve (measured).
        if self._task_weights_version != Task.weights_version:
            for f, a, b in self._soft_rows:
                self._w_tasks[a:b] = f.row_weights()
            self._task_weights_version = Task.weights_version
        w = self.w
        w[: self.rows_tasks] = self._w_tasks
        if self._disabled:
            for f, a, b in self._soft_rows:
                for k, t in enumerate(f.tasks):
                    if id(t) in self._disabled:
                        w[a:b][f.task_rows(k)] = 0.0
        w[self.rows_tasks:] = math.sqrt(self.damping)
        self._weights_version = Task.weights_version

    def set_enabled(self, task: Task, enabled: bool) -> None:
        """Switch a soft task's rows off (weight 0) or back on, without a new layout."""
        if enabled:
            self._disabled.discard(id(task))
        else:
            self._disabled.add(id(task))
        self._weights_version = -1

    def shaping(self, on: bool) -> None:
        """Apply the tasks' gains and feedforward at every fill (off: plain errors, gain 1)."""
        self._shaped = bool(on)

    # -- filling --------------------------------------------------------------------------------
    def _make_kernel(self, config: Configuration) -> None:
        """Hand the soft fillers' native segments to a compiled kernel reading ``config.data``; the
        rest (hard rows, kinds without segments, the orientation errors) stays with Python."""
        frames: list[kernel.FrameSegment] = []
        postures: list[kernel.PostureSegment] = []
        fills: list[_Fill] = []
        for f, Jv, ev in self._views:
            rest = f.native_segments(config.data, Jv, ev, frames, postures)
            if rest is not None:
                fills.append((rest, Jv, ev))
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
        self._kernel = kernel.StepKernel(config.data, self.robot.nq, frames, postures, boxes, speeds, self.Je, self.w,
                                         self.WJe, self.M, self.lb, self.ub)
        self._python_fills = fills
        # the soft fillers whose segments the kernel shapes (FrameRows) are shaped there; the rest here
        self._python_shapes = [(f.shape, ev) for f, _, ev in self._views if not f.shaped_by_kernel]
        self._python_shapes += [(f.shape, bv) for f, _, bv in self._hard_views]

    def fill(self, config: Configuration) -> None:
        """Rows of every task and P, c at ``config`` (its kinematics already computed)."""
        if self._weights_version != Task.weights_version:
            self._refresh_weights()
        self.config = config
        k = self._kernel
        if self._native and (k is None or k.data is not config.data):
            self._make_kernel(config)
            k = self._kernel
        for fill, J, e in self._python_fills:
            fill(config, J, e)
        if k is not None and not self._shaped:
            k.fill(config.q)
            return
        if k is not None:  # shaped: the kernel's rows, gains and feedforward, then the other fillers'
            k.rows(config.q)
            k.shape()
            for shape, e in self._python_shapes:
                shape(e)
            k.product()
            return
        if self._shaped:
            for f, _, ev in self._views:
                f.shape(ev)
            for f, _, bv in self._hard_views:
                f.shape(bv)
        np.multiply(self.Je, self._wcol, out=self.WJe)
        np.dot(self._WJeT, self.WJe, out=self.M)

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
        np.negative(self._mc, out=self.c)
        return QP(self.P, self.c, self.A, self.b, self.lb, self.ub, self.G, self.h)

    def residuals(self) -> np.ndarray:
        """‖e_i‖ of each tracked task at the last fill (the plain errors when no shaping is on)."""
        if self._res_simple:
            f, _, ev = self._views[0]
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
        """½ Σ ‖W e‖² over the tracked tasks at the last fill (hard ones included, with their weights)."""
        we = self.WJe[: self.rows_tracked, self.nv]
        total = 0.5 * float(we.dot(we))
        for f, _, bv in self._hard_views:
            for k, t in enumerate(f.tasks):
                if t.tracked:
                    e = bv[f.task_rows(k)] * np.broadcast_to(t.weight, (f.dims[k],))
                    total += 0.5 * float(e.dot(e))
        return total

    def weighted_rows(self, tracked_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """J_w = [W_i J_i] and e_w = [W_i e*_i] over the tasks (hard ones with their weights; no damping rows)."""
        stop = self.rows_tracked if tracked_only else self.rows_tasks
        J = [self.WJe[:stop, : self.nv]]
        e = [self.WJe[:stop, self.nv]]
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
            _, x, info = lapack.dposv(self.P, self._mc)
            if info != 0:
                return None
        for lim in self._python_limits:
            if not lim.admits(config, x):
                return None
        return x
