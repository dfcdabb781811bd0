"""The rows of frame tasks (positions and poses), filled together from one pinocchio pass.

Every frame task takes six rows, linear then angular, whose Jacobian is the frame's 6 × nv
LOCAL_WORLD_ALIGNED Jacobian: all of them are copied from pinocchio's data in one concatenation,
all translation errors p_target − p(q) come from one subtraction, and each oriented task adds
log₃(R_target R(q)ᵀ). A position task leaves its angular rows at zero error and zero weight, so
they add nothing to the cost.

The tasks' targets, gains and feedforward live in the filler's arrays (``T``, ``G``, ``FF``,
``NFF``), written in place by the tasks' setters: the compiled kernel reads them there at every
fill, and a walking tick's shaping is one loop in C instead of ten numpy calls.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, TypeGuard

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..configuration import Configuration
from ..kernel import FrameSegment, PostureSegment, support_columns
from ..robot import Robot
from .task import RowFiller, Task, checked_gain

if TYPE_CHECKING:
    from .frame_pose import FramePoseTask
    from .frame_position import FramePositionTask

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class FrameRows(RowFiller["FrameTask"]):
    """The rows of frame tasks. The tasks' target translations live in this filler's k × 3 array
    (each task's ``target_translation`` is a row of it, written in place by its setters), so all
    errors are one subtraction. A task taken into another filler moves there; every filler checks
    one counter at each fill and takes its tasks back when some filler has moved any."""

    generation = 0  # bumped whenever a filler binds tasks' target storage
    shaped_by_kernel = True

    def __init__(self, tasks: Sequence[FrameTask], robot: Robot) -> None:
        super().__init__(tasks, robot)
        k = len(self.tasks)
        self.dims = [6] * k
        self.starts = np.arange(0, 6 * k, 6)
        self.model = robot.model
        self.fids = [robot.frame_id(t.frame) for t in self.tasks]
        self.oriented = [i for i, t in enumerate(self.tasks) if t.oriented]
        self.T = np.zeros((k, 3))
        self.G = np.ones(k)            # each task's gain
        self.FF = np.zeros((k, 6))     # each task's feedforward, in its first NFF rows
        self.NFF = np.zeros(k)         # 0 (none), 3 or 6 (a float: the kernel reads doubles)
        self._bind_targets()
        self._data: pin.Data | None = None
        self._rot = np.zeros((3, 3))

    def _bind_targets(self) -> None:
        for i, t in enumerate(self.tasks):
            t.store_translation_in(self.T[i])
            t.store_shaping_in(self.G[i:i + 1], self.FF[i], self.NFF[i:i + 1])
            t.laid_out = (self, i)
        FrameRows.generation += 1
        self._generation = FrameRows.generation

    def _bind(self, data: pin.Data) -> None:
        """Views into ``data.oMf`` (pinocchio updates them in place)."""
        self._data = data
        self._trans = [data.oMf[f].translation for f in self.fids]
        self._rots = [(i, t, data.oMf[self.fids[i]].rotation.T)  # Rᵀ views
                      for i, t in enumerate(self.tasks) if _oriented(t)]

    def fill(self, config: Configuration, J: np.ndarray, e: np.ndarray) -> None:
        self._rotations(config, J, e)
        np.concatenate([pin.getFrameJacobian(self.model, config.data, f, _LWA) for f in self.fids], out=J)
        E = e.reshape(len(self.fids), 6)
        np.subtract(self.T, self._trans, out=E[:, :3])

    def _rotations(self, config: Configuration, J: np.ndarray, e: np.ndarray) -> None:
        """The orientation errors log₃(R_target R(q)ᵀ) (after binding to the data and the targets)."""
        if config.data is not self._data:
            self._bind(config.data)
        if self._generation != FrameRows.generation:
            self._bind_targets()
        if self._rots:
            E = e.reshape(len(self.fids), 6)
            rot = self._rot
            for i, task, Rt in self._rots:
                E[i, 3:] = pin.log3(np.dot(task.target_rotation, Rt, out=rot))

    def native_segments(self, data: pin.Data, J: np.ndarray, e: np.ndarray, frames: list[FrameSegment],
                        postures: list[PostureSegment]) -> Callable[[Configuration, np.ndarray, np.ndarray], None]:
        """Hand the Jacobians and translation errors to the compiled kernel (one segment per task);
        what is left for Python to fill (the orientation errors) is returned."""
        for i, f in enumerate(self.fids):
            frames.append((data.oMf[f].translation, self.T[i], support_columns(self.model, f),
                           J[6 * i:6 * i + 6], e[6 * i:6 * i + 6], self.G[i:i + 1], self.FF[i], self.NFF[i:i + 1]))
        return self._rotations

    def residuals(self, e: np.ndarray) -> np.ndarray:
        E = e.reshape(len(self.fids), 6)
        norms: np.ndarray = np.sqrt(np.add.reduce(E * E, axis=1))
        return norms

    def row_weights(self) -> np.ndarray:
        w = np.zeros((len(self.tasks), 6))
        for i, t in enumerate(self.tasks):
            w[i, : 6 if t.oriented else 3] = np.broadcast_to(t.weight, (6 if t.oriented else 3,))
        return w.reshape(-1)

    def shape(self, e: np.ndarray) -> None:
        for task, start in zip(self.tasks, self.starts):
            ff = task.feedforward
            if task.gain != 1.0 or ff is not None:
                rows = e[start:start + 6]
                if task.gain != 1.0:
                    rows *= task.gain
                if ff is not None:
                    rows[: len(ff)] += ff


class FrameTask(Task):
    """A task on one frame whose rows :class:`FrameRows` fills: six rows (linear, angular), its target
    translation kept in the filler's array; an ``oriented`` one (a :class:`FramePoseTask`) also has
    a target rotation."""

    row_filler = FrameRows
    oriented = False
    frame: str
    dim: int
    # a filler's (gain, feedforward rows count, the feedforward's first 3 and 6 entries), when bound
    _shaping: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    _feedforward: np.ndarray | None = None
    #: the filler holding this task's target, gain and feedforward, and the task's row in its arrays
    laid_out: tuple[FrameRows, int] | None = None

    def store_translation_in(self, storage: np.ndarray) -> None:
        """Keep the target translation in ``storage`` (a row of a filler's array) from now on."""
        raise NotImplementedError

    def store_shaping_in(self, gain: np.ndarray, feedforward: np.ndarray, rows: np.ndarray) -> None:
        """Keep the gain (``gain[0]``) and the feedforward (the first ``rows[0]`` entries of
        ``feedforward``, 6 of them) in a filler's arrays from now on."""
        ff = None if self._feedforward is None else self._feedforward.copy()  # it may be a view of these arrays
        self._shaping = (gain, rows, feedforward[:3], feedforward)
        gain[0] = self._gain
        feedforward[:] = 0.0
        self._feedforward = None
        self.feedforward = ff

    @property
    def gain(self) -> float:
        return self._gain

    @gain.setter
    def gain(self, value: float) -> None:
        self._gain = checked_gain(value)
        if self._shaping is not None:
            self._shaping[0][0] = self._gain

    @property
    def feedforward(self) -> np.ndarray | None:
        """The change the target makes over the step (``dim`` entries, or 3 for the translation
        alone), or None. Assigning copies it (into the filler's array once the task is laid out);
        writing into the returned array changes it in place."""
        return self._feedforward

    @feedforward.setter
    def feedforward(self, value: ArrayLike | None) -> None:
        s = self._shaping
        if value is None:
            self._feedforward = None
            if s is not None:
                s[1][0] = 0.0
            return
        try:
            n = len(value)  # type: ignore[arg-type]
        except TypeError:
            n = -1  # a scalar
        if n != 3 and n != self.dim:
            got = "a scalar" if n < 0 else f"{n} entries"
            sizes = "3" if self.dim == 3 else f"3 or {self.dim}"
            raise ValueError(f"feedforward of {self.name!r} must have {sizes} entries, got {got}")
        if s is None:
            v = np.array(value, dtype=float)
            if v.shape != (n,):
                raise ValueError(f"feedforward of {self.name!r} must be a vector, got shape {v.shape}")
            self._feedforward = v
            return
        view = s[2] if n == 3 else s[3]
        view[:] = value  # numpy refuses what does not fit
        self._feedforward = view
        s[1][0] = n


def _oriented(task: FrameTask) -> TypeGuard[FramePoseTask]:
    return task.oriented


class FrameTargets:
    """The targets, feedforward and gain of several frame position tasks, written at once.

    A walking tick moves every foot's target and feedforward and sets their gain: through each
    task's setters that is a dozen numpy calls (~30 µs a tick on the bench's VM), through the rows
    the tasks hold in one filler's arrays three. While the tasks are not in consecutive rows of
    one filler (not laid out yet, or laid out among other tasks), their setters are used.
    """

    def __init__(self, tasks: Sequence[FramePositionTask]):
        self.tasks = list(tasks)
        self._generation = -1
        self._block: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]] | None = None

    def _find_rows(self) -> None:
        self._generation = FrameRows.generation
        self._block = None
        where: list[tuple[FrameRows, int]] = []
        for task in self.tasks:
            if task.laid_out is None:
                return
            where.append(task.laid_out)
        if not where:
            return
        filler, first = where[0]
        rows = range(first, first + len(where))
        if any(f is not filler for f, _ in where) or [i for _, i in where] != list(rows):
            return
        block = slice(rows.start, rows.stop)
        self._block = (filler.T[block], filler.FF[block, :3], filler.NFF[block], filler.G[block],
                       [filler.FF[i, :3] for i in rows])

    def set(self, targets: np.ndarray, feedforward: np.ndarray | None, gain: float) -> None:
        """Row i of ``targets`` (k × 3) and of ``feedforward`` (k × 3, or None) to task i; ``gain`` to all."""
        if self._generation != FrameRows.generation:
            self._find_rows()
        block = self._block
        if block is None:
            for i, task in enumerate(self.tasks):
                task.target = targets[i]
                task.feedforward = None if feedforward is None else feedforward[i]
                task.gain = gain
            return
        T, FF, NFF, G, views = block
        g = checked_gain(gain)
        if np.shape(targets) != T.shape or (feedforward is not None and np.shape(feedforward) != T.shape):
            raise ValueError(f"targets and feedforward must be {T.shape[0]} × 3 arrays")
        T[:] = targets
        G[:] = g
        if feedforward is None:
            NFF[:] = 0.0
            for task in self.tasks:
                task._gain, task._feedforward = g, None
        else:
            FF[:] = feedforward
            NFF[:] = 3.0
            for task, view in zip(self.tasks, views):
                task._gain, task._feedforward = g, view
