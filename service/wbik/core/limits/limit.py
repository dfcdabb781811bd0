"""The limit interface: hard constraints on the step Δq, and how limits put them into the QP.

Two forms, either or both:

* a box ``lb ≤ Δq ≤ ub`` (±inf where free): :meth:`Limit.fill_bounds` intersects the limit's box
  into the builder's ``lb, ub`` in place (:meth:`Limit.bounds` returns it as new arrays);
* general rows ``G Δq ≤ h``: :meth:`Limit.inequality_rows` says how many, :meth:`Limit.fill_inequality`
  writes them (:meth:`Limit.inequality` returns them).

:meth:`Limit.admits` tells whether a step satisfies the limit; the QP builder uses it to accept the
unconstrained minimiser without calling a solver when every limit admits it.
"""

from __future__ import annotations

import numpy as np

from ..configuration import Configuration
from ..robot import Robot


class Limit:
    def bounds(self, config: Configuration) -> tuple[np.ndarray, np.ndarray]:
        nv = config.robot.nv
        return np.full(nv, -np.inf), np.full(nv, np.inf)

    def fill_bounds(self, config: Configuration, lb: np.ndarray, ub: np.ndarray) -> None:
        lower, upper = self.bounds(config)
        np.maximum(lb, lower, out=lb)
        np.minimum(ub, upper, out=ub)

    def inequality_rows(self, robot: Robot) -> int:
        """How many rows of G Δq ≤ h this limit adds (0: a box only)."""
        return 0

    def inequality(self, config: Configuration) -> tuple[np.ndarray, np.ndarray] | None:
        return None

    def fill_inequality(self, config: Configuration, G: np.ndarray, h: np.ndarray) -> None:
        rows = self.inequality(config)
        if rows is not None:
            G[:] = rows[0]
            h[:] = rows[1]

    def native_box(self) -> tuple[list[int], list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """This limit as a box segment of the compiled kernel (see :mod:`wbik.core.kernel`), or None:
        Python fills its bounds and checks its steps (the default)."""
        return None

    def native_speed(self) -> tuple[list[int], np.ndarray] | None:
        """This limit as a speed segment of the compiled kernel, −s ≤ Δq_v ≤ s: the v indices and s,
        an array the limit rewrites in place (see :mod:`wbik.core.kernel`); None by default."""
        return None

    def admits(self, config: Configuration, dq: np.ndarray) -> bool:
        """Whether the step ``dq`` satisfies this limit."""
        lb, ub = self.bounds(config)
        if not bool(np.all(dq >= lb) and np.all(dq <= ub)):
            return False
        rows = self.inequality(config)
        return rows is None or bool(np.all(rows[0] @ dq <= rows[1]))
