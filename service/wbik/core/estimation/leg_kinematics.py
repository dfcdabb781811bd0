"""Each foot relative to the base, from the measured joints: position and velocity in base axes.

With the free-flyer at the identity (base frame = world frame) and generalised velocity
v = (0, ω, q̇) — linear base velocity zero, angular ω in base axes — pinocchio's forward kinematics
give, for the foot frame i,

    r_i   = fk_i(q)                  position of the foot relative to the base origin, base axes
    u_i   = ω × r_i + J_i(q) q̇       velocity of the foot relative to the base origin, base axes

(J_i the joints' columns of the foot's linear Jacobian) and w_i, the foot's angular velocity in
base axes. In the world, with R = world ← base, p_foot − p_base = R r_i and ṗ_foot = v_base + R u_i,
so a foot that does not slide gives v_base = −R u_i. A ball foot of radius ρ rolls: the point that
does not slide is its contact point, ρ below the foot frame (its centre), whose velocity relative
to the base is u_i + w_i × d with d = −ρ Rᵀẑ. One pinocchio pass serves every foot.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..robot import Robot

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class LegKinematics:
    def __init__(self, robot: Robot):
        robot.require_floating("base state estimation")
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.foot_ids = [robot.frame_id(f) for f in robot.feet]
        self.q = pin.neutral(robot.model)      # base at the identity
        self.v = np.zeros(robot.nv)
        self.r = np.zeros((len(self.foot_ids), 3))
        self.u = np.zeros((len(self.foot_ids), 3))
        self.w = np.zeros((len(self.foot_ids), 3))

    def update(self, joints: np.ndarray, joint_velocities: np.ndarray,
               omega_base: np.ndarray, angular: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(r, u): n_feet × 3 arrays in base axes (buffers reused by the next call); with ``angular``,
        the feet's angular velocities are left in ``w`` (else ``w`` keeps its last values)."""
        r = self.robot
        self.q[r.q_sel] = joints       # slices when the joints are contiguous (a Go1's are)
        self.v[3:6] = omega_base
        self.v[r.v_sel] = joint_velocities
        m, d, rr, u, w = self.model, self.data, self.r, self.u, self.w
        pin.forwardKinematics(m, d, self.q, self.v)
        placement, velocity = pin.updateFramePlacement, pin.getFrameVelocity
        for k, fid in enumerate(self.foot_ids):
            rr[k] = placement(m, d, fid).translation
            vel = velocity(m, d, fid, _LWA)
            u[k] = vel.linear
            if angular:
                w[k] = vel.angular
        return rr, u
