"""The linear Kalman filter of the base position and velocity, fused from IMU and stance legs.

State (world axes), for n feet:  x = [p (3), v (3), f_1 (3), …, f_n (3)],  N = 6 + 3n:
p the base origin, v its velocity, f_i the position of foot i.

Process (the attitude R = world ← base is taken as known this tick, which keeps the filter linear):

    p ← p + v·dt + ½ a·dt²,   v ← v + a·dt,   f_i ← f_i,     a = R·a_imu + g

(a_imu the accelerometer's specific force in base axes, g = (0, 0, −9.81)), with the covariance
P ← F P Fᵀ + Q, F = [[I, dt·I, 0], [0, I, 0], [0, 0, I]] and Q block diagonal:

    Q_p = σ_p²·dt·I     Q_v = σ_a²·dt·I     Q_fi = (σ_f,stance² + (1 − c_i)·σ_f,swing²)·dt·I

where c_i ∈ [0, 1] is foot i's contact trust: a stance foot is a slowly slipping anchor, a swinging
foot is free.

Measurements, stacked into one update z = H x + noise:

* every foot: f_i − p = R·r_i (r_i from forward kinematics, base axes), variance σ_r²;
* stance feet (c_i > 0): the foot does not slide, v = −R·u_i (u_i = ω × r_i + J_i q̇), variance
  σ_u² / c_i per foot. Measurements of the same v with independent noises combine exactly into
  one: v = Σ c_i (−R u_i) / Σ c_i with variance σ_u² / Σ c_i (information adds);
* stance feet: the foot's height f_i,z = h_i (the terrain under it, or its height at touch-down),
  variance σ_h² / c_i;
* optionally an external base position (σ_ext,p²) and velocity (σ_ext,v²).

Update: S = H P Hᵀ + R_n, K = P Hᵀ S⁻¹, x ← x + K (z − H x), P ← P − K H P (symmetrised).

Observability: v and the base height are observable from the legs (and the terrain); the
horizontal position is not — p_xy and the feet drift together, as a random walk whose covariance
the filter reports.

"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack


@dataclass
class KalmanNoise:
    """Standard deviations of the filter's noises (see the module docstring)."""

    position_process: float = 0.005      # σ_p, m/√s: unmodelled base motion
    acceleration: float = 0.5            # σ_a, m/s^1.5: accelerometer noise, bias, attitude error
    acceleration_missing: float = 5.0    # σ_a without an accelerometer (constant-velocity model)
    foot_stance: float = 0.005           # σ_f,stance, m/√s: slip of a stance foot
    foot_swing: float = 5.0              # σ_f,swing, m/√s: a swinging foot moves freely
    kinematics: float = 0.005            # σ_r, m: foot position from the joints (joint noise, model error)
    leg_velocity: float = 0.08           # σ_u, m/s: foot velocity from the joints, per foot at full trust
    foot_height: float = 0.005           # σ_h, m: the stance foot's height against the terrain
    external_position: float = 0.002     # σ_ext,p, m
    external_velocity: float = 0.02      # σ_ext,v, m/s
    initial_position: float = 0.01       # σ of p at start, m
    initial_velocity: float = 0.1        # σ of v at start, m/s

    def validate(self) -> None:
        for name, value in vars(self).items():
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"estimator noise {name} must be positive and finite, got {value!r}")


# Trust below this: the foot's stance rows are left out (their variance would be ≥ 1000× nominal).
MIN_TRUST = 1e-3


class LegKalmanFilter:
    def __init__(self, n_feet: int, noise: KalmanNoise | None = None):
        self.noise = noise or KalmanNoise()
        self.noise.validate()
        nz = self.noise
        self.n_feet = n = n_feet
        self.N = N = 6 + 3 * n
        self.x = np.zeros(N)
        self.P = np.eye(N)
        self._q = np.empty(N)                   # process noise diagonal (filled per tick)
        self._q_feet = self._q[6:].reshape(n, 3)
        self._q_key: tuple[float, bool] | None = None  # (dt, accelerometer) of the cached constant part
        self._q_base = np.zeros(N)
        # Every measurement row the filter can use, in a fixed order; a tick selects its rows.
        #   [0, 3n)          f_i − p          (all feet)
        #   [3n, 3n+3)       v                (fused stance-leg velocity)
        #   [3n+3, 4n+3)     f_i,z            (stance foot heights)
        #   [4n+3, 4n+6)     p                (external position)
        #   [4n+6, 4n+9)     v                (external velocity)
        self._o_vel, self._o_h, self._o_ep, self._o_ev = 3 * n, 3 * n + 3, 4 * n + 3, 4 * n + 6
        M = 4 * n + 9
        H = np.zeros((M, N))
        k = np.arange(3 * n)
        H[k, k % 3] = -1.0
        H[k, 6 + k] = 1.0
        H[self._o_vel + np.arange(3), 3 + np.arange(3)] = 1.0
        H[self._o_h + np.arange(n), 6 + 3 * np.arange(n) + 2] = 1.0
        H[self._o_ep + np.arange(3), np.arange(3)] = 1.0
        H[self._o_ev + np.arange(3), 3 + np.arange(3)] = 1.0
        self._H = H
        self._z = np.zeros(M)
        self._r = np.zeros(M)
        self._r[:3 * n] = nz.kinematics ** 2
        self._r[self._o_ep:self._o_ep + 3] = nz.external_position ** 2
        self._r[self._o_ev:self._o_ev + 3] = nz.external_velocity ** 2
        self._rows_feet = np.arange(3 * n)
        self._rows_vel = self._o_vel + np.arange(3)
        self._rows_ep = self._o_ep + np.arange(3)
        self._rows_ev = self._o_ev + np.arange(3)
        # (stance feet, height feet, ext p, ext v) → rows, H, stance and height indices
        self._rows_cache: dict[tuple[tuple[int, ...], tuple[int, ...], bool, bool],
                               tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}

    # views of the state
    @property
    def position(self) -> np.ndarray:
        return self.x[0:3]

    @property
    def velocity(self) -> np.ndarray:
        return self.x[3:6]

    @property
    def feet(self) -> np.ndarray:
        return self.x[6:].reshape(self.n_feet, 3)

    def initialize(self, position: np.ndarray, velocity: np.ndarray, feet: np.ndarray) -> None:
        """Start at (p, v, f_i) with f_i = p + R r_i: the feet share the base's position uncertainty
        (cov(f_i, p) = cov(f_i, f_j) = σ_p0² I) plus each its own kinematic error σ_r² I, so the feet
        tell nothing about the absolute position that the base did not already know."""
        nz, n = self.noise, self.n_feet
        self.x[0:3] = position
        self.x[3:6] = velocity
        self.x[6:] = np.asarray(feet, dtype=float).reshape(-1)
        P = np.zeros((self.N, self.N))
        pos = [0, 1, 2] + [6 + 3 * i + a for i in range(n) for a in range(3)]  # p and every f_i
        axis = np.array(pos) % 3                                                  # x, y or z of each
        same_axis = axis[:, None] == axis[None, :]
        P[np.ix_(pos, pos)] = nz.initial_position ** 2 * same_axis
        P[3:6, 3:6] = nz.initial_velocity ** 2 * np.eye(3)
        P[np.arange(6, self.N), np.arange(6, self.N)] += nz.kinematics ** 2
        self.P = P

    def predict(self, dt: float, acceleration: np.ndarray | None, trust: np.ndarray) -> None:
        """Advance by dt with the world acceleration a (None: constant velocity, σ_a inflated)."""
        n, x, P = self.noise, self.x, self.P
        key = (dt, acceleration is not None)
        if key != self._q_key:
            sa = n.acceleration if acceleration is not None else n.acceleration_missing
            q = self._q
            q[0:3] = n.position_process ** 2 * dt
            q[3:6] = sa * sa * dt
            q[6:] = (n.foot_stance ** 2 + n.foot_swing ** 2) * dt
            self._q_base, self._q_key = q.copy(), key
        trust = np.asarray(trust, dtype=float)  # (a float32 trust would round the products to float32)
        if acceleration is not None:
            acceleration = np.asarray(acceleration, dtype=float)
            x[0:3] += x[3:6] * dt + (0.5 * dt * dt) * acceleration
            x[3:6] += acceleration * dt
        else:
            x[0:3] += x[3:6] * dt
        # P ← F P Fᵀ: the p rows, then the p columns, gain dt × the v ones
        P[0:3, :] += dt * P[3:6, :]
        P[:, 0:3] += dt * P[:, 3:6]
        q = self._q
        q[:] = self._q_base
        self._q_feet -= (n.foot_swing ** 2 * dt) * trust[:, None]   # trust ∈ [0, 1]
        P.flat[::self.N + 1] += q

    def update(self, rel_feet: np.ndarray, leg_velocity: np.ndarray, trust: np.ndarray, heights: np.ndarray,
               external_position: np.ndarray | None = None, external_velocity: np.ndarray | None = None) -> None:
        """One stacked update (see the module docstring).

        ``rel_feet`` = R·r_i and ``leg_velocity`` = −R·u_i (n × 3, world axes); ``heights`` the
        stance feet's ground heights (NaN: no height row for that foot).
        """
        nz, z, r, n = self.noise, self._z, self._r, self.n_feet
        arr = np.asarray  # float64, as in predict
        rel_feet, leg_velocity = arr(rel_feet, dtype=float), arr(leg_velocity, dtype=float)
        trust, heights = arr(trust, dtype=float), arr(heights, dtype=float)
        tr = trust.tolist()
        hs = heights.tolist()
        stance = tuple(i for i in range(n) if tr[i] > MIN_TRUST)
        hfeet = tuple(i for i in stance if hs[i] == hs[i])           # finite heights (NaN ≠ NaN)
        key = (stance, hfeet, external_position is not None, external_velocity is not None)
        hit = self._rows_cache.get(key)
        if hit is None:
            parts = [self._rows_feet]
            if stance:
                parts.append(self._rows_vel)
                parts.append(self._o_h + np.array(hfeet, dtype=int))
            if key[2]:
                parts.append(self._rows_ep)
            if key[3]:
                parts.append(self._rows_ev)
            rows = np.concatenate(parts)
            hit = self._rows_cache[key] = (rows, self._H[rows], np.array(stance, dtype=int), np.array(hfeet, dtype=int))
        rows, H, st, hf = hit
        z[:3 * n] = rel_feet.reshape(-1)
        if stance:
            c = trust[st]
            w = float(c.sum())
            z[self._o_vel:self._o_vel + 3] = c.dot(leg_velocity[st]) / w
            r[self._o_vel:self._o_vel + 3] = nz.leg_velocity ** 2 / w
            if hfeet:
                z[self._o_h + hf] = heights[hf]
                r[self._o_h + hf] = nz.foot_height ** 2 / trust[hf]
        if key[2]:
            z[self._o_ep:self._o_ep + 3] = external_position
        if key[3]:
            z[self._o_ev:self._o_ev + 3] = external_velocity
        P = self.P
        # ndarray.dot rather than @: numpy's matmul has more overhead on matrices this small
        HP = H.dot(P)
        S = HP.dot(H.T)
        S.flat[::len(rows) + 1] += r[rows]
        _, X, info = lapack.dposv(S, HP)       # X = S⁻¹ H P, so K = P Hᵀ S⁻¹ = Xᵀ
        if info != 0:
            raise np.linalg.LinAlgError(
                f"estimator innovation covariance is not positive definite (lapack info {info})")
        self.x += X.T.dot(z[rows] - H.dot(self.x))
        P -= X.T.dot(HP)
        P += P.T                               # symmetrise (numpy buffers the overlapping transpose)
        P *= 0.5

    def position_std(self) -> np.ndarray:
        std: np.ndarray = np.sqrt(np.maximum(self.P.diagonal()[0:3], 0.0))
        return std

    def velocity_std(self) -> np.ndarray:
        std: np.ndarray = np.sqrt(np.maximum(self.P.diagonal()[3:6], 0.0))
        return std
