"""A PD of the base toward its plan: the desired accelerations the stance forces should add.

With the estimate (p, R, v, ω) and the plan (p*, R*, v*, ω*), all world axes:

    a = K_p,z (p* − p)_z ẑ + K_p,xy (p* − p)_xy + K_d,z (v* − v)_z ẑ + K_v,xy (v* − v)_xy
    α = K_p,R · e_R + K_d,R · (ω* − ω),     e_R = log(R* Rᵀ)  (world axes; the z part with the yaw gains
                                                          when ``yaw``, else dropped)

each clamped to a norm bound, and passed to :meth:`Feedforward.compute` as ``base_acceleration``
(the contacts then push m·a and I_G·α on top of the weight). The defaults are critically damped
second-order responses: height and heading at ω_n = 10 rad/s (K_p = ω_n², K_d = 2ω_n), roll and
pitch at ω_n ≈ 7 rad/s, horizontal velocity at 2.5 s⁻¹: the roll, pitch and velocity loops soft
enough not to push against the trunk's rocking within a stride a loop's delay too late
(docs/walking-in-physics.md); horizontal position is not corrected (the plan is re-anchored to
the estimate instead), nor yaw (the IMU's yaw drifts; the heading is the plan's business).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike


@dataclass
class BaseFeedbackGains:
    kp_height: float = 100.0      # s⁻²
    kd_height: float = 20.0       # s⁻¹
    kp_xy: float = 0.0            # s⁻²
    kv_xy: float = 2.5            # s⁻¹
    kp_attitude: float = 50.0     # s⁻², roll and pitch
    kd_attitude: float = 14.0     # s⁻¹
    yaw: bool = False             # correct the heading too, with:
    kp_yaw: float = 100.0         # s⁻²
    kd_yaw: float = 20.0          # s⁻¹
    max_linear: float = 5.0       # m/s², bound on ‖a‖
    max_angular: float = 30.0     # rad/s², bound on ‖α‖


def _clamp(x: np.ndarray, bound: float) -> np.ndarray:
    n = float(np.sqrt(x.dot(x)))
    return x if n <= bound else x * (bound / n)


def base_acceleration(gains: BaseFeedbackGains, position: ArrayLike, rotation: ArrayLike, velocity: ArrayLike,
                      omega: ArrayLike | None, plan_position: ArrayLike, plan_rotation: ArrayLike,
                      plan_velocity: ArrayLike | None = None, plan_omega: ArrayLike | None = None) -> np.ndarray:
    """(a, α) (6, world axes) of the PD in the module docstring; rotations are 3 × 3 world ← base,
    ``omega``/``plan_omega`` angular velocities in world axes (None: zero)."""
    g = gains
    dp = np.asarray(plan_position, float) - np.asarray(position, float)
    dv = (np.zeros(3) if plan_velocity is None else np.asarray(plan_velocity, float)) - np.asarray(velocity, float)
    a = np.array([g.kp_xy * dp[0] + g.kv_xy * dv[0], g.kp_xy * dp[1] + g.kv_xy * dv[1],
                  g.kp_height * dp[2] + g.kd_height * dv[2]])
    e_R = pin.log3(np.asarray(plan_rotation, float).dot(np.asarray(rotation, float).T))
    dw = ((np.zeros(3) if plan_omega is None else np.asarray(plan_omega, float))
          - (np.zeros(3) if omega is None else np.asarray(omega, float)))
    alpha = g.kp_attitude * e_R + g.kd_attitude * dw
    alpha[2] = g.kp_yaw * e_R[2] + g.kd_yaw * dw[2] if g.yaw else 0.0
    return np.concatenate([_clamp(a, g.max_linear), _clamp(alpha, g.max_angular)])
