"""Position of the centre of mass."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..configuration import Configuration
from .task import TargetTask


def com_and_jacobian(config: Configuration) -> tuple[np.ndarray, np.ndarray]:
    """c(q) (3,) and ∂c/∂q (3 × nv) at ``config`` (memoised per configuration; computed in its
    auxiliary data, since pinocchio's CoM Jacobian overwrites the frame Jacobians' data)."""
    memo = config.com_memo
    if memo is None:
        data = config.aux_data
        J = pin.jacobianCenterOfMass(config.robot.model, data, config.q, False)
        memo = (data.com[0].copy(), np.array(J))
        config.com_memo = memo
    return memo


class ComTask(TargetTask):
    """e = c_target − c(q) (3,, world), J = ∂c/∂q, the 3 × nv centre-of-mass Jacobian.

    c(q) = Σ_b m_b p_b(q) / Σ_b m_b over the bodies; J comes from pinocchio's
    ``jacobianCenterOfMass``. ``axes`` selects rows (e.g. ``(0, 1)`` to place only the ground
    projection of the CoM and leave its height free). ``target`` is the task's own array of the
    selected coordinates: assigning copies into it (3 values, or one per axis), writing into it
    moves it.
    """

    def __init__(self, target: ArrayLike, weight: float | ArrayLike = 1.0,
                 hard: bool = False, axes: tuple[int, ...] = (0, 1, 2), gain: float = 1.0):
        self.name = "com"
        self.axes = tuple(int(a) for a in axes)
        if not self.axes or any(a not in (0, 1, 2) for a in self.axes) or len(set(self.axes)) != len(self.axes):
            raise ValueError(f"axes must be distinct values among 0, 1, 2, got {axes!r}")
        self.dim = len(self.axes)
        self._rows = list(self.axes)
        self._target = np.zeros(self.dim)
        super().__init__(weight, hard, gain)
        self.target = target

    def checked_target(self, value: ArrayLike) -> np.ndarray:
        v = np.asarray(value, dtype=float).reshape(-1)
        if v.shape[0] not in (3, self.dim):
            raise ValueError(f"target must have 3 or {self.dim} values, got {v.shape[0]}")
        return v[self._rows] if v.shape[0] == 3 else v

    def error(self, config: Configuration) -> np.ndarray:
        e: np.ndarray = self._target - com_and_jacobian(config)[0][self._rows]
        return e

    def jacobian(self, config: Configuration) -> np.ndarray:
        return com_and_jacobian(config)[1][self._rows]
