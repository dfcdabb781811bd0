"""What a robot measures at one instant, in the core's terms (numpy arrays, the robot's joint order).

The transport edge decodes a ``RobotMeasurement`` message into a :class:`Measurement`; the
simulator produces one directly. Conventions:

* joint arrays follow ``robot.joint_names`` (size ``n_joints``);
* ``imu_quat_xyzw`` is the base's attitude, world ← base (x y z w);
* ``imu_gyro`` is the base's angular velocity in base axes (rad/s);
* ``imu_accel`` is the specific force in base axes (m/s²): a = R_baseᵀ (p̈ − g), about (0, 0, +9.81)
  at rest on flat ground;
* ``contacts`` (optional) follow ``robot.feet``;
* ``base_*`` (optional) is an external measurement of the base (motion capture, a simulator's
  ground truth): position and orientation in the world, linear velocity in world axes, angular
  velocity in base axes.

Anything not measured is None.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Measurement:
    time: float                                   # s, the robot's clock (NaN: not stamped)
    joint_positions: np.ndarray                   # rad (n_joints)
    joint_velocities: np.ndarray | None = None    # rad/s (n_joints)
    joint_torques: np.ndarray | None = None       # N·m (n_joints)
    imu_quat_xyzw: np.ndarray | None = None       # world ← base
    imu_gyro: np.ndarray | None = None            # rad/s, base axes
    imu_accel: np.ndarray | None = None           # m/s², base axes, specific force
    contacts: np.ndarray | None = None            # bool per foot (robot.feet order)
    base_position: np.ndarray | None = None       # world
    base_quat_xyzw: np.ndarray | None = None      # world ← base
    base_linear_velocity: np.ndarray | None = None   # world axes
    base_angular_velocity: np.ndarray | None = None  # base axes
