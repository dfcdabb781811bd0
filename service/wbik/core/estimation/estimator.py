"""The base state estimator: attitude from the IMU, position and velocity from stance legs + IMU.

One :meth:`BaseEstimator.update` per control tick takes a :class:`~wbik.core.measurement.Measurement`,
the gait's planned contacts (and how far through its stance each foot is, so trust can ramp out
before lift-off), dt and optionally the terrain, and returns a :class:`BaseEstimate`:

1. joint velocities: measured, else (q_k − q_{k−1}) / Δt (zero on the first tick);
2. attitude R (:mod:`.orientation`): the IMU quaternion (optionally complementary-filtered with
   the gyro); angular velocity ω: the gyro, else the external twist, else log(R_{k−1}ᵀ R_k) / Δt;
3. legs (:mod:`.leg_kinematics`): r_i = fk_i(q), u_i = ω × r_i + J_i q̇ in base axes;
4. contact trust c_i (:mod:`.contact_trust`);
5. the Kalman filter (:mod:`.kalman`): predict with a = R·a_imu + g, update with f_i − p = R r_i,
   v = −R u_i over stance feet, f_i,z = h(f_i,x, f_i,y) + ``foot_height_offset`` (terrain given) or
   the foot's height at touch-down (no terrain), and the external base position/velocity when the
   measurement carries them and the options allow.

Every step of the update (the attitude filter, the contact trust's ramps, the Kalman prediction,
the differentiated velocities) spans Δt, the time between this measurement and the previous one on
the robot's clock (``Measurement.time``), whatever the control loop's own rate: a measurement that
arrives late or after lost ones is fused at its own instant. Δt falls back to the caller's dt when
the robot's clock did not advance. The caller fuses each measurement once (a loop that ticks faster
than its measurements come propagates the last estimate, :meth:`BaseEstimate.propagated`); a
measurement handed again anyway (the same time and joint positions) holds the differentiated
velocities of the last new one instead of differentiating to zero.

The first update initialises the state from the kinematics: p_xy from the external position, else
``initial_xy``; p_z so the stance feet stand on the terrain (z = 0 without one); v = 0 (or external).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..measurement import Measurement
from ..robot import Robot
from .contact_trust import ContactTrust
from .estimate import BaseEstimate
from .kalman import MIN_TRUST, KalmanNoise, LegKalmanFilter
from .leg_kinematics import LegKinematics
from .orientation import AttitudeFilter

HeightFunction = Callable[[float, float], float]


class HasHeight(Protocol):
    """A terrain: anything with ``height(x, y)`` (e.g. :class:`~wbik.core.walking.terrain.Terrain`)."""

    def height(self, x: float, y: float) -> float: ...


@dataclass
class EstimatorOptions:
    noise: KalmanNoise = field(default_factory=KalmanNoise)
    attitude_tau: float = 0.0          # s; 0 = the IMU quaternion as given, > 0 = complementary filter
    touchdown_ramp: float = 0.02       # s over which a landed foot's trust ramps in
    liftoff_share: float = 0.1         # share of the stance over which trust ramps out before lift-off
    foot_height_offset: float = 0.0    # height of the foot frame above the ground it touches (m)
    # Radius of a rolling ball foot whose centre is the foot frame (0: point feet). With it the
    # filter tracks the feet's contact points (ρ below the centres), which do not move in stance,
    # instead of the centres, which roll forward by ρ·Δθ; then foot_height_offset should be 0.
    foot_radius: float = 0.0
    use_external_position: bool = True  # fuse Measurement.base_position when present
    use_external_velocity: bool = True  # fuse Measurement.base_linear_velocity when present
    initial_xy: tuple[float, float] = (0.0, 0.0)


def _height_function(terrain: HasHeight | HeightFunction | None) -> HeightFunction | None:
    if terrain is None:
        return None
    fn = getattr(terrain, "height", terrain)
    if not callable(fn):
        raise TypeError(f"terrain must be a Terrain or a callable (x, y) -> z, got {type(terrain).__name__}")
    height: HeightFunction = fn
    return height


def _required(name: str, value: ArrayLike | None, size: int) -> np.ndarray:
    a = _vector(name, value, size)
    if a is None:
        raise ValueError(f"measurement {name} is missing")
    return a


_F64 = np.dtype(np.float64)


def _vector(name: str, value: ArrayLike | None, size: int) -> np.ndarray | None:
    if value is None:
        return None
    if type(value) is np.ndarray and value.dtype is _F64 and value.ndim == 1:
        a = value
    else:
        a = np.asarray(value, dtype=float).reshape(-1)
    if a.shape != (size,):
        raise ValueError(f"measurement {name} has {a.size} values, expected {size}")
    if not math.isfinite(a.dot(a)):  # NaN or ±inf anywhere (or a value beyond 1e154, as wrong)
        raise ValueError(f"measurement {name} is not finite")
    return a


class BaseEstimator:
    def __init__(self, robot: Robot, options: EstimatorOptions | None = None):
        self.robot = robot
        self.options = options or EstimatorOptions()
        o = self.options
        self.n_feet = len(robot.feet)
        self.legs = LegKinematics(robot)
        self.attitude = AttitudeFilter(o.attitude_tau)
        self.trust = ContactTrust(self.n_feet, o.touchdown_ramp, o.liftoff_share)
        self.kf = LegKalmanFilter(self.n_feet, o.noise)
        self.gravity = np.array(robot.model.gravity.linear, dtype=float)
        self.initialized = False
        self._q_prev: np.ndarray | None = None
        self._R_prev: np.ndarray | None = None
        self._t_prev = math.nan                 # the previous measurement's time (robot clock)
        self._dq_diff = np.zeros(robot.n_joints)  # the last differentiated joint velocities
        self._w_diff = np.zeros(3)              # the last differentiated angular velocity
        self._td_height = np.full(self.n_feet, np.nan)
        self._heights = np.empty(self.n_feet)     # _stance_heights' answer, refilled every update
        self.last: BaseEstimate | None = None

    def reset(self) -> None:
        """Forget everything: the next update initialises again."""
        self.initialized = False
        self._q_prev = self._R_prev = None
        self._t_prev = math.nan
        self._dq_diff[:] = 0.0
        self._w_diff[:] = 0.0
        self._td_height[:] = np.nan
        self.attitude.reset()
        self.trust.reset()
        self.last = None

    def update(self, measurement: Measurement, dt: float, planned_contacts: Sequence[bool] | None = None,
               stance_progress: Sequence[float | None] | None = None,
               terrain: HasHeight | HeightFunction | None = None) -> BaseEstimate:
        """Fuse one measurement; ``dt`` is used only where the robot's clock did not advance (see the
        module docstring).

        ``planned_contacts``/``stance_progress`` follow ``robot.feet`` (the gait's contact flags and
        each stance foot's progress s ∈ [0, 1], None where unknown). ``terrain``: a
        :class:`~wbik.core.walking.terrain.Terrain` or a callable (x, y) → ground height.
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        m = measurement
        o, nj = self.options, self.robot.n_joints
        q = _required("joint_positions", m.joint_positions, nj)
        dq = _vector("joint_velocities", m.joint_velocities, nj)
        quat = _vector("imu_quat_xyzw", m.imu_quat_xyzw, 4)
        gyro = _vector("imu_gyro", m.imu_gyro, 3)
        acc = _vector("imu_accel", m.imu_accel, 3)
        ext_quat = _vector("base_quat_xyzw", m.base_quat_xyzw, 4)
        ext_p = _vector("base_position", m.base_position, 3)
        ext_v = _vector("base_linear_velocity", m.base_linear_velocity, 3)
        ext_w = _vector("base_angular_velocity", m.base_angular_velocity, 3)
        height_fn = _height_function(terrain)

        # 1. joint velocities (Δt on the robot's clock; a repeated measurement holds the last ones)
        t, q_prev = float(m.time), self._q_prev
        differentiate = dq is None or (gyro is None and ext_w is None)
        repeat = differentiate and q_prev is not None and t == self._t_prev and np.array_equal(q, q_prev)
        span = t - self._t_prev if t > self._t_prev and math.isfinite(t) else dt  # Δt on the robot's clock
        if dq is not None:
            dq_source = "measured"
        else:
            if q_prev is not None and not repeat:
                np.divide(q - q_prev, span, out=self._dq_diff)
            dq = self._dq_diff.copy()
            dq_source = "differentiated"
        self._q_prev = q.copy()  # the caller may reuse its buffer
        self._t_prev = t

        # 2. attitude and angular velocity
        R = self.attitude.update(span, quat, gyro, ext_quat).copy()
        if gyro is not None:
            omega, w_source = gyro, "imu"
        elif ext_w is not None:
            omega, w_source = ext_w, "external"
        else:
            if not repeat and self._R_prev is not None:
                self._w_diff[:] = pin.log3(self._R_prev.T.dot(R)) / span
            omega = self._w_diff.copy()
            w_source = "differentiated"
        self._R_prev = R

        # 3. legs, 4. trust
        rr, uu = self.legs.update(q, dq, omega, angular=o.foot_radius > 0)  # w: for ball feet only
        # ndarray.dot rather than @ on these small arrays: numpy's matmul costs 2–3× more here (measured)
        rel = rr.dot(R.T)                   # R r_i, world axes
        leg_v = -uu.dot(R.T)                # −R u_i
        centres = rel
        if o.foot_radius > 0:               # contact points: d = −ρ ẑ (world), velocity u + w × d
            rho = o.foot_radius
            rel = rel - np.array([0.0, 0.0, rho])
            w = self.legs.w.dot(R.T)             # the feet's angular velocities, world axes
            leg_v = leg_v - rho * np.column_stack([-w[:, 1], w[:, 0], np.zeros(len(w))])  # w × (−ρ ẑ) = ρ(−w_y, w_x, 0)
        c = self.trust.update(span, planned_contacts, None if m.contacts is None else list(m.contacts), stance_progress)

        # 5. filter
        kf = self.kf
        use_p = ext_p if o.use_external_position else None
        use_v = ext_v if o.use_external_velocity else None
        if not self.initialized:
            self._initialize(rel, c, height_fn, use_p, use_v)
        else:
            a_world = None if acc is None else R.dot(acc) + self.gravity
            kf.predict(span, a_world, c)
        heights = self._stance_heights(rel, c, height_fn)
        kf.update(rel, leg_v, c, heights, use_p, use_v)

        x = kf.x.copy()
        std = np.sqrt(np.maximum(kf.P.diagonal()[:6], 0.0))
        est = BaseEstimate(
            time=float(m.time), position=x[0:3], quat_xyzw=self.attitude.quat_xyzw(),
            linear_velocity=x[3:6], angular_velocity=np.array(omega, dtype=float),
            contact_trust=c, feet_positions=x[6:].reshape(self.n_feet, 3), feet_kinematic=x[0:3] + centres,
            position_std=std[0:3], velocity_std=std[3:6],
            orientation_source=self.attitude.source, angular_velocity_source=w_source,
            acceleration_used=acc is not None, joint_velocity_source=dq_source,
        )
        self.last = est
        return est

    def _initialize(self, rel: np.ndarray, c: np.ndarray, height_fn: HeightFunction | None,
                    ext_p: np.ndarray | None, ext_v: np.ndarray | None) -> None:
        o = self.options
        if ext_p is not None:
            p = ext_p.copy()
        else:
            p = np.array([o.initial_xy[0], o.initial_xy[1], 0.0])
            down = c > MIN_TRUST
            if down.any():
                # p_z such that the stance feet stand on the ground: mean of (h_i + offset − (R r_i)_z)
                ground = [(height_fn(p[0] + rel[i, 0], p[1] + rel[i, 1]) if height_fn else 0.0) + o.foot_height_offset
                          for i in np.flatnonzero(down)]
                p[2] = float(np.mean(np.asarray(ground) - rel[down, 2]))
            else:
                p[2] = float(-rel[:, 2].min())  # airborne at start: the lowest foot on z = 0
        v = ext_v.copy() if ext_v is not None else np.zeros(3)
        self.kf.initialize(p, v, p + rel)
        self.initialized = True

    def _stance_heights(self, rel: np.ndarray, c: np.ndarray, height_fn: HeightFunction | None) -> np.ndarray:
        """Ground height under each trusted stance foot (NaN for the others).

        With a terrain: h(f̂_x, f̂_y) + offset at the foot's estimated position. Without: the foot's
        kinematic height p̂_z + (R r_i)_z at the first trusted tick of its stance, held to its end.
        """
        kf, o = self.kf, self.options
        h = self._heights
        h.fill(np.nan)
        td, trust = self._td_height, c.tolist()  # plain floats: four feet cost less than numpy's per-call overhead
        feet = kf.feet
        for i in range(self.n_feet):
            if trust[i] <= MIN_TRUST:
                td[i] = np.nan
                continue
            if height_fn is not None:
                x, y = feet[i, :2].tolist()
                h[i] = float(height_fn(x, y)) + o.foot_height_offset
            else:
                if math.isnan(td[i]):
                    td[i] = kf.position[2] + rel[i, 2]
                h[i] = td[i]
        return h
