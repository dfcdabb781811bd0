"""Joint position limits."""

from __future__ import annotations

import numpy as np

from ..configuration import Configuration
from ..robot import Robot
from .limit import Limit


class JointPositionLimit(Limit):
    """q_min ≤ q ⊕ Δq ≤ q_max for every actuated one-dof joint: q_min − q ≤ Δq_j ≤ q_max − q.

    Exact (not linearised) because a one-dof joint integrates additively. A configuration already
    outside its limits gets a bound of zero toward the outside, so the step never makes it worse.
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        self._mid = 0.5 * (robot.q_max + robot.q_min)
        self._half = 0.5 * (robot.q_max - robot.q_min)
        self._buf = np.zeros(robot.n_joints)

    def bounds(self, config: Configuration) -> tuple[np.ndarray, np.ndarray]:
        r = self.robot
        lb = np.full(r.nv, -np.inf)
        ub = np.full(r.nv, np.inf)
        self.fill_bounds(config, lb, ub)
        return lb, ub

    def fill_bounds(self, config: Configuration, lb: np.ndarray, ub: np.ndarray) -> None:
        r = self.robot
        qj = config.q[r.q_sel]
        v = r.v_sel
        lb[v] = np.maximum(lb[v], np.minimum(r.q_min - qj, 0.0))
        ub[v] = np.minimum(ub[v], np.maximum(r.q_max - qj, 0.0))

    def native_box(self) -> tuple[list[int], list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """This limit for the compiled kernel: the joints' q and v indices, q_min, q_max, mid, half
        (it computes :meth:`fill_bounds` and :meth:`admits` as they are written here)."""
        r = self.robot
        return [int(i) for i in r.idx_q], [int(i) for i in r.idx_v], r.q_min, r.q_max, self._mid, self._half

    def admits(self, config: Configuration, dq: np.ndarray) -> bool:
        """q_min ≤ q_j + Δq_j ≤ q_max: never looser than the box (which allows a zero step toward
        the outside from a configuration already beyond a limit)."""
        r, b = self.robot, self._buf
        np.add(config.q[r.q_sel], dq[r.v_sel], out=b)   # q_j + Δq_j, then |· − mid| − half ≤ 0 for every joint
        np.subtract(b, self._mid, out=b)
        np.abs(b, out=b)
        np.subtract(b, self._half, out=b)
        return bool(np.maximum.reduce(b) <= 0.0)
