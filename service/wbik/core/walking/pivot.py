"""The legs' pivot: the pendulum a biped with heavy legs really is.

The linear inverted pendulum treats the body as a point mass: a horizontal acceleration c̈ of the
centre of mass moves the ZMP by −(h/g)·c̈, h the CoM's height. A biped moves its CoM by moving the
pelvis over feet that stay on the ground, so its legs lean about the ankles as the CoM goes: the
mass above the CoM moves further than the CoM, the legs' mass below it less, and the body gains a
centroidal angular momentum in proportion to its linear momentum,

    L_y = κ_x·m·ċ_x,   L_x = −κ_y·m·ċ_y.

Its rate adds to the moment the ground must supply, and the ZMP of the whole body is

    p = c − (h + κ)/g · c̈,

the pendulum's own law with the height h + κ: :func:`leg_pivot` computes κ from the robot model at
a standing configuration (the CoM moved by the pelvis, its attitude and the upper body held, the
feet fixed: the way the walking IK moves it). On the G1, whose legs are 44 % of its mass,
κ ≈ 0.11 m against h = 0.67 m; Talos' κ ≈ 0.12 m against 0.88 m. A plan on h alone asks the robot
for accelerations it makes only with a ZMP 16 % further out, and the DCM feedback finds the
difference at the sole's edge (docs/walking-bipeds.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..robot import Robot


def leg_pivot(robot: Robot, q: np.ndarray, feet: Sequence[str] | None = None) -> float:
    """κ (m): the mean over x and y of the centroidal angular momentum per unit linear momentum when
    the CoM moves at configuration ``q`` by a translation of the base (its attitude held) with the
    joints of the legs keeping ``feet`` (default ``robot.feet``) fixed and every other joint still."""
    m = robot.model
    d = m.createData()
    feet = list(robot.feet if feet is None else feet)
    pin.computeJointJacobians(m, d, q)
    pin.framesForwardKinematics(m, d, q)
    J_feet = np.vstack([pin.getFrameJacobian(m, d, robot.frame_id(f), pin.LOCAL_WORLD_ALIGNED) for f in feet])
    J_com = pin.jacobianCenterOfMass(m, d, q)
    A_g = pin.computeCentroidalMap(m, d, q)
    mass = float(pin.computeTotalMass(m))
    legs = [int(robot.idx_v[j]) for f in feet for j in robot.legs[f]]
    cols = [0, 1, 2, *legs]                 # the base's translation (base axes) and the legs' joints
    A = np.vstack([J_feet[:, cols], J_com[:, cols]])
    kappa = []
    for axis, (row, sign) in enumerate(((4, 1.0), (3, -1.0))):   # ċ_x → L_y; ċ_y → −L_x
        b = np.zeros(A.shape[0])
        b[len(feet) * 6 + axis] = 1.0      # feet still, the CoM at 1 m/s along the axis
        x = np.linalg.lstsq(A, b, rcond=None)[0]
        v = np.zeros(m.nv)
        v[cols] = x
        kappa.append(sign * float(A_g[row].dot(v)) / mass)
    return float(np.mean(kappa))
