"""Base attitude from the IMU: the quaternion as given, or a complementary filter of gyro and quaternion.

The IMU's own attitude estimate (world ← base) is taken as the truth by default: most legged
robots' IMUs fuse gyro, accelerometer (and sometimes magnetometer) on board, so roll and pitch are
observable through gravity and yaw drifts as the IMU's yaw drifts. Nothing here can do better on
yaw without an external heading.

With a time constant τ > 0 the attitude is a complementary filter on SO(3):

    predict   R̂ ← R̂ · exp([ω]× dt)                      (gyro, base axes)
    correct   R̂ ← R̂ · exp(α · log(R̂ᵀ R_imu)),  α = dt / (τ + dt)

i.e. the gyro shapes the attitude at high frequency and the IMU quaternion pulls it back with time
constant τ (useful when the IMU's quaternion is noisy or quantised). τ = 0 passes the quaternion
through. Fallbacks, reported by :attr:`AttitudeFilter.source`: no quaternion → the external base
quaternion if measured → else, once initialised, integration of the gyro alone ("gyro", dead
reckoning, drifts in all three angles) → else :class:`MissingMeasurementError`.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin


class MissingMeasurementError(ValueError):
    """A measurement the estimator cannot do without is absent (e.g. no attitude at all)."""


def unit_quat(quat_xyzw: np.ndarray) -> np.ndarray:
    """The quaternion (x y z w) divided by its norm (a new array); ValueError when it is no rotation."""
    q = np.asarray(quat_xyzw, dtype=float)
    n = math.sqrt(float(q.dot(q)))
    if not (n > 1e-9 and math.isfinite(n)):
        raise ValueError(f"quaternion {q!r} is not a rotation (norm {n})")
    unit: np.ndarray = q / n
    return unit


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Quaternion (x y z w) of a rotation matrix, with w ≥ 0."""
    q: np.ndarray = pin.Quaternion(R).coeffs().copy()
    return q if q[3] >= 0 else -q


class AttitudeFilter:
    """World ← base rotation per tick; see the module docstring for the model."""

    def __init__(self, tau: float = 0.0):
        if not (tau >= 0 and np.isfinite(tau)):
            raise ValueError(f"attitude filter time constant must be ≥ 0, got {tau!r}")
        self.tau = float(tau)
        self.R: np.ndarray | None = None
        self.source = "none"
        self._quat: np.ndarray | None = None  # the measured quaternion when passed through unchanged

    def reset(self) -> None:
        self.R = None
        self.source = "none"
        self._quat = None

    def quat_xyzw(self) -> np.ndarray:
        """The attitude as a quaternion (x y z w, w ≥ 0; a new array)."""
        if self._quat is not None:
            return self._quat.copy()
        if self.R is None:
            raise RuntimeError("no attitude yet: the filter has not been updated")
        return matrix_to_quat(self.R)

    def update(self, dt: float, quat_imu: np.ndarray | None, gyro: np.ndarray | None,
               quat_external: np.ndarray | None = None) -> np.ndarray:
        """The attitude after this tick (a 3 × 3 rotation, world ← base)."""
        measured = quat_imu if quat_imu is not None else quat_external
        self._quat = None
        if measured is not None:
            q = unit_quat(measured)
            Rm = pin.Quaternion(q).toRotationMatrix()
            if self.tau <= 0.0 or self.R is None:
                self.R = Rm
                self.source = "imu" if quat_imu is not None else "external"
                self._quat = q if q[3] >= 0 else -q
            else:
                R = self.R.dot(pin.exp3(np.asarray(gyro, float) * dt)) if gyro is not None else self.R
                alpha = dt / (self.tau + dt)
                self.R = R.dot(pin.exp3(alpha * pin.log3(R.T.dot(Rm))))
                self.source = "filtered" if quat_imu is not None else "external"
            return self.R
        if self.R is not None and gyro is not None:
            self.R = self.R.dot(pin.exp3(np.asarray(gyro, float) * dt))
            self.source = "gyro"
            return self.R
        raise MissingMeasurementError(
            "no attitude: the measurement has no IMU quaternion and no external base orientation"
            + ("" if self.R is None else ", and no gyro to integrate"))
