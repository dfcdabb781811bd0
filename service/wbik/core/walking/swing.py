"""Swing-foot trajectories: from lift-off to touch-down, smooth, with a clearance apex.

With s = t / T ∈ [0, 1] the swing progress, the horizontal path is the quintic (minimum-jerk) blend

    p_xy(s) = p₀ + (p₁ − p₀)·σ(s),   σ(s) = 10s³ − 15s⁴ + 6s⁵,

and the height adds a bump to the same blend,

    z(s) = z₀ + (z₁ − z₀)·σ(s) + b·β(s),   β(s) = 64·s³(1 − s)³,  b = z_top − (z₀ + z₁)/2,

where z_top = max(z₀, z₁, highest ground on the way) + apex. σ and β have zero first and second
derivatives at s = 0 and s = 1, so the foot leaves and lands with zero velocity and acceleration;
β(½) = 1 and σ(½) = ½, so z(½) = z_top. Velocities are dp/dt = (dp/ds) / T.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def blend(s: float) -> tuple[float, float]:
    """σ(s) and dσ/ds."""
    s2 = s * s
    return s2 * s * (10.0 - 15.0 * s + 6.0 * s2), 30.0 * s2 * (1.0 - s) ** 2


def bump(s: float) -> tuple[float, float]:
    """β(s) = 64 s³(1−s)³ and dβ/ds."""
    u = 1.0 - s
    return 64.0 * s**3 * u**3, 192.0 * s * s * u * u * (u - s)


class SwingTrajectory:
    def __init__(self, start: ArrayLike, end: ArrayLike, duration: float, apex: float = 0.06,
                 ground_top: float | None = None):
        if not duration > 0:
            raise ValueError(f"swing duration must be positive, got {duration!r}")
        self.start = np.asarray(start, dtype=float).copy()
        self.end = np.asarray(end, dtype=float).copy()
        self.duration = float(duration)
        self.apex = float(apex)
        z0, z1 = self.start[2], self.end[2]
        top = max(z0, z1, ground_top if ground_top is not None else -np.inf) + apex
        self.apex_z = top
        self._b = float(top - 0.5 * (z0 + z1))
        # as plain floats: a 3-vector's numpy arithmetic costs more than the arithmetic (same values)
        self._p0 = self.start.tolist()
        self._d = (self.end - self.start).tolist()

    def retarget(self, end: ArrayLike, ground_top: float | None = None) -> None:
        """Move the landing point (the path keeps its start, duration and clearance above the new end)."""
        self.end = np.asarray(end, dtype=float).copy()
        z0, z1 = self.start[2], self.end[2]
        top = max(z0, z1, ground_top if ground_top is not None else -np.inf) + self.apex
        self.apex_z = top
        self._b = float(top - 0.5 * (z0 + z1))
        self._d = (self.end - self.start).tolist()

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at time t after lift-off (clamped to [0, T])."""
        s = min(max(t / self.duration, 0.0), 1.0)
        sig, dsig = blend(s)
        b, db = bump(s)
        (x0, y0, z0), (dx, dy, dz), T, bz = self._p0, self._d, self.duration, self._b
        p = np.array((x0 + dx * sig, y0 + dy * sig, (z0 + dz * sig) + bz * b))
        v = np.array((dx * dsig / T, dy * dsig / T, (dz * dsig + bz * db) / T))
        return p, v
