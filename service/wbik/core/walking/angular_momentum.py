"""The centroidal angular momentum of a step: a task that keeps the body from spinning up.

The robot's angular momentum about its centre of mass is L = A_G,ang(q)·v, with A_G the
centroidal momentum matrix (pinocchio's ``computeCentroidalMap``; v the tangent velocity, floating
base included). Over a control tick v = Δq/dt, so the task

    e = L_target,   J = A_G,ang(q) / dt          (3 rows)

asks the step for the angular momentum L_target (zero by default). A swinging leg spins the body
up (its momentum about the CoM changes sign every step, by about 1.5 N·m·s on a G1 at 0.2 m/s); the
rate of that momentum moves the ZMP by L̇/(m·g) away from where the pendulum puts it. With this task
the arms and waist move against the legs, as a walking person's do.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..configuration import Configuration
from ..tasks import Task


class AngularMomentumTask(Task):
    dim = 3

    def __init__(self, model: pin.Model, weight: float | np.ndarray = 1.0, dt: float = 0.002):
        super().__init__(weight)
        self.name = "angular_momentum"
        self.model = model
        self.data = model.createData()
        self.target = np.zeros(3)
        self.dt = float(dt)

    def error(self, config: Configuration) -> np.ndarray:
        return self.target.copy()

    def jacobian(self, config: Configuration) -> np.ndarray:
        A = pin.computeCentroidalMap(self.model, self.data, config.q)
        J: np.ndarray = A[3:] / self.dt
        return J
