"""What the base state estimator believes after one update: :class:`BaseEstimate`.

Conventions (the same as :class:`wbik.core.measurement.Measurement`): positions and linear velocity
in world axes, the attitude as a quaternion world ← base (x y z w), the angular velocity in base
axes. Arrays indexed by foot follow ``robot.feet``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin


@dataclass
class BaseEstimate:
    time: float                      # s, the measurement's clock
    position: np.ndarray             # base origin in the world (3)
    quat_xyzw: np.ndarray            # world ← base
    linear_velocity: np.ndarray      # world axes (3)
    angular_velocity: np.ndarray     # base axes (3)
    contact_trust: np.ndarray        # weight c ∈ [0, 1] of each foot's stance measurements this update
    feet_positions: np.ndarray       # n_feet × 3: the filter's foot states (world)
    feet_kinematic: np.ndarray       # n_feet × 3: p̂ + R·fk_i(q), the feet where the measured joints put them
    position_std: np.ndarray         # √diag of the position covariance (3, m)
    velocity_std: np.ndarray         # √diag of the velocity covariance (3, m/s)
    orientation_source: str = "imu"         # "imu", "filtered", "external" or "gyro" (dead reckoning)
    angular_velocity_source: str = "imu"    # "imu", "external" or "differentiated"
    acceleration_used: bool = True          # False: no accelerometer, constant-velocity prediction
    joint_velocity_source: str = "measured"  # "measured" or "differentiated"

    @property
    def contacts(self) -> np.ndarray:
        """The feet whose stance measurements were used (trust > 0)."""
        return self.contact_trust > 0.0

    @property
    def rotation(self) -> np.ndarray:
        """R = world ← base from the quaternion."""
        R: np.ndarray = pin.Quaternion(np.asarray(self.quat_xyzw, dtype=float)).toRotationMatrix()
        return R

    def propagated(self, tau: float) -> BaseEstimate:
        """The estimate ``tau`` seconds later (a measurement's latency): the base moved on at its
        velocity and turned at its angular velocity; the feet, the trust and the covariances as they
        were. ``tau`` ≤ 0 returns this estimate itself."""
        if not tau > 0.0:
            return self
        R = self.rotation.dot(pin.exp3(np.asarray(self.angular_velocity, dtype=float) * tau))
        return replace(self, time=self.time + tau, position=self.position + self.linear_velocity * tau,
                       quat_xyzw=pin.Quaternion(R).coeffs().copy())
