"""Arm swing: the upper body cancels the yaw angular momentum of a biped's legs.

A stepping leg swings forward beside the body while the stance leg sweeps back on the other side:
about the vertical through the centre of mass they carry an angular momentum L_z,legs that changes
sign with every step, and its rate L̇_z,legs must come from the stance sole as a yaw moment of
friction. A sole holds a yaw moment only up to μ·F_z times the spread of its contact area about the
centre of pressure; on the toe or an edge that is little, and a sole asked for more spins about it
(with the whole body). People swing their arms against their legs for this reason.

Each tick :class:`ArmSwing` reads the plan's legs' L_z (the centroidal momentum of the IK's joint
velocities of the legs alone, at the IK's configuration) and gives the upper body (every joint off
the legs: waist, arms, head) the velocity that carries −gain·L_z,legs with the least joint motion
(‖q̇_u‖) and no linear momentum or roll/pitch angular momentum of its own (the centroidal map A_G of
the standing pose):

    q̇_u = K·(−gain·L_z,legs),   K = Aᵀ(A Aᵀ)⁻¹ e_z,   A: rows (p_x, p_y, L_x, L_y, L_z) of A_G

(least kinetic energy instead would move the light wrists most, for little momentum). On the G1
that is mostly the waist's yaw and the shoulders' pitch, one arm forward as the other goes back.

integrated into offsets θ of the upper body's posture that leak back to the standing pose with
``leak_tau`` (the legs' L_z averages zero over a stride: the arms swing about their rest pose, as
an arm swing does). The offsets move the reference of the IK's posture task (or, with ``weight``,
a posture target of their own), so the same QP step tracks them; the closed loop's feedforward
feeds their accelerations forward with the rest.
A turn is the whole body's rotation, not the legs': only the legs' joint velocities count (the
base's are left out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..robot import Robot


@dataclass
class ArmSwingOptions:
    # share of the legs' yaw momentum the upper body carries the other way (0: off). Three quarters of it
    # let Menagerie's G1 walk 0.3 m/s, also in all but the harshest of the late loops tried; all of it made
    # the walks fall once the loop is 12-18 ms late, half of it held less in a loop that misses ticks
    # (docs/walking-bipeds.md)
    gain: float = 0.75
    leak_tau: float = 0.5      # s: the swing's offsets return to the standing pose with this time constant
    # > 0: the offsets are a posture target of their own with this weight (1/rad) on the upper body's joints;
    # 0: they move the posture's own reference (its light weights on the arms, 3e-3: the IK still uses the arms
    # for the CoM; held at weight 1 they cost the kinematic walk 1.3 cm of the whole body's ZMP margin)
    weight: float = 0.0
    max_offset: float = 0.5    # rad: largest offset of any upper-body joint from its standing position


class ArmSwing:
    """See the module docstring. ``upper``: the actuated joints' mask (``robot.joint_names`` order) of
    the upper body; the legs are the joints of ``robot.legs``."""

    def __init__(self, robot: Robot, options: ArmSwingOptions | None = None):
        self.robot = robot
        self.options = o = options or ArmSwingOptions()
        if not (o.gain >= 0.0 and o.leak_tau > 0.0 and o.weight >= 0.0 and o.max_offset >= 0.0):
            raise ValueError(f"arm swing options out of range: {o!r}")
        m = robot.model
        legs = np.zeros(robot.n_joints, dtype=bool)
        for f in robot.feet:
            legs[robot.legs[f]] = True
        self.upper = ~legs
        idx_v = np.asarray(robot.idx_v)
        self._leg_v = idx_v[legs]
        self._upper_v = idx_v[self.upper]
        self.data = m.createData()
        q0 = robot.q_stand
        A = pin.computeCentroidalMap(m, m.createData(), q0)[[0, 1, 3, 4, 5]][:, self._upper_v]
        w_inv = np.ones(len(self._upper_v))
        G = (A * w_inv).dot(A.T)
        # the velocity of the upper body per unit of its own L_z (the other rows held at zero); a
        # rank-deficient A (no upper body, or one that cannot yaw) gives K = 0: no swing
        try:
            y = np.linalg.solve(G, np.array([0.0, 0.0, 0.0, 0.0, 1.0]))
            self.K = w_inv * A.T.dot(y) if np.all(np.isfinite(y)) else np.zeros(len(self._upper_v))
        except np.linalg.LinAlgError:
            self.K = np.zeros(len(self._upper_v))
        self.offset = np.zeros(len(self._upper_v))   # θ, rad
        self.rate = np.zeros(len(self._upper_v))     # θ̇ of the last step, rad/s
        self.legs_momentum = 0.0                       # L_z of the legs at the last step, N·m·s

    @property
    def enabled(self) -> bool:
        return self.options.gain > 0.0 and bool(np.any(self.K))

    def reset(self) -> None:
        self.offset[:] = 0.0
        self.rate[:] = 0.0
        self.legs_momentum = 0.0

    def legs_yaw_momentum(self, q: np.ndarray, v: np.ndarray) -> float:
        """L_z (N·m·s, about the CoM) of the legs' joint velocities alone at ``q``."""
        vl = np.zeros(self.robot.nv)
        vl[self._leg_v] = v[self._leg_v]
        hg = pin.computeCentroidalMomentum(self.robot.model, self.data, q, vl)
        return float(hg.angular[2])

    def step(self, q: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """Advance the offsets by ``dt`` from the plan's configuration ``q`` and tangent velocity ``v``;
        returns the offsets (upper-body joints, rad)."""
        o = self.options
        self.legs_momentum = L = self.legs_yaw_momentum(q, v)
        rate = self.K * (-o.gain * L) - self.offset / o.leak_tau
        new = np.clip(self.offset + rate * dt, -o.max_offset, o.max_offset)
        self.rate = (new - self.offset) / dt
        self.offset = new
        return self.offset
