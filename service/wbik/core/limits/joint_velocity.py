"""Joint velocity limits over one control period."""

from __future__ import annotations

import math

import numpy as np

from ..configuration import Configuration
from ..robot import Robot
from .limit import Limit


class JointVelocityLimit(Limit):
    """−v_max·dt ≤ Δq_j ≤ v_max·dt for every actuated joint (URDF velocity limits, scaled by ``scale``).

    ``dt`` may be changed between steps (a control loop whose period varies).
    """

    def __init__(self, robot: Robot, dt: float, scale: float = 1.0):
        self.robot = robot
        self.scale = float(scale)
        self._dt = self._step_scale = math.nan  # what _step was computed for
        self._step = np.empty(robot.n_joints)  # rewritten in place: the compiled kernel holds it
        self.dt = dt

    @property
    def dt(self) -> float:
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        if value == self._dt and self.scale == self._step_scale:  # a walking tick sets the same dt again
            return
        if not (value > 0 and np.isfinite(value)):
            raise ValueError(f"dt must be positive and finite, got {value!r}")
        self._dt = float(value)
        np.multiply(self.robot.v_max, self._dt, out=self._step)  # v_max·dt·scale, in this order
        np.multiply(self._step, self.scale, out=self._step)
        self._step_scale = self.scale

    def bounds(self, config: Configuration) -> tuple[np.ndarray, np.ndarray]:
        r = self.robot
        lb = np.full(r.nv, -np.inf)
        ub = np.full(r.nv, np.inf)
        lb[r.idx_v] = -self._step
        ub[r.idx_v] = self._step
        return lb, ub

    def fill_bounds(self, config: Configuration, lb: np.ndarray, ub: np.ndarray) -> None:
        v = self.robot.v_sel
        lb[v] = np.maximum(lb[v], -self._step)
        ub[v] = np.minimum(ub[v], self._step)

    def native_speed(self) -> tuple[list[int], np.ndarray]:
        """This limit for the compiled kernel: the joints' v indices and v_max·dt (it computes
        :meth:`fill_bounds` and :meth:`admits` as they are written here)."""
        return [int(i) for i in self.robot.idx_v], self._step

    def admits(self, config: Configuration, dq: np.ndarray) -> bool:
        return bool((np.abs(dq[self.robot.v_sel]) <= self._step).all())
