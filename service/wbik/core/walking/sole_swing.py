"""A flat foot's swing: the sole kept parallel to the ground, lifted by a clearance, turned on the way.

The foot frame's height follows the bump of :class:`~wbik.core.walking.swing.SwingTrajectory`
(to ``apex`` above the higher end, over the whole swing s ∈ [0, 1]); horizontally it moves along
the quintic blend σ only between ``rise`` and 1 − ``rise`` of the swing,

    p_xy(s) = p₀ + (p₁ − p₀)·σ(s'),   s' = clamp((s − rise) / (1 − 2·rise), 0, 1),

so with ``rise`` > 0 the sole leaves the ground straight up and comes down straight onto its
landing. The default is 0 (the blend over the whole swing): measured on the G1 in MuJoCo, a rise
of 0.15 did not shorten the time a lifting foot still touches the ground (7–17 % of a single
support either way: the bump's first millimetres are slower than the legs' tracking) and it
doubles the horizontal acceleration, whose reaction on the body moves the centre of pressure
(docs/walking-bipeds.md). Its heading turns from ψ₀ to ψ₁ along the same horizontal blend; roll
and pitch stay zero (flat ground: the sole parallel to it). Every component starts and ends with
zero velocity and acceleration.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .swing import SwingTrajectory, blend


class SoleSwing:
    def __init__(self, start: ArrayLike, start_yaw: float, end: ArrayLike, end_yaw: float, duration: float,
                 apex: float, rise: float = 0.0):
        if not 0.0 <= rise < 0.5:
            raise ValueError(f"rise must be in [0, 0.5), got {rise!r}")
        self.rise = float(rise)
        self.apex = float(apex)
        self.path = SwingTrajectory(start, end, duration, apex)
        self.start_yaw = float(start_yaw)
        self.turn = math.remainder(float(end_yaw) - self.start_yaw, math.tau)
        self.duration = self.path.duration

    def retarget(self, end: ArrayLike, end_yaw: float) -> None:
        """Move the landing (the path keeps its start, timing and clearance): a step adjusted mid-swing."""
        self.path = SwingTrajectory(self.path.start, end, self.duration, self.apex)
        self.turn = math.remainder(float(end_yaw) - self.start_yaw, math.tau)

    @property
    def end(self) -> np.ndarray:
        return self.path.end

    @property
    def end_yaw(self) -> float:
        return self.start_yaw + self.turn

    def evaluate(self, t: float) -> tuple[np.ndarray, float, np.ndarray, float]:
        """(position, heading, velocity, yaw rate) at time t after lift-off (clamped to the swing)."""
        T, r = self.duration, self.rise
        s = min(max(t / T, 0.0), 1.0)
        # vertical: the bump over the whole swing (the path's own z); horizontal: the blend over [r, 1 − r]
        pz, vz = self.path.evaluate(t)
        span = 1.0 - 2.0 * r
        u = min(max((s - r) / span, 0.0), 1.0)
        pxy, vxy = self.path.evaluate(u * T)
        sig, dsig = blend(u)
        rate = 1.0 / span if 0.0 < (s - r) < span else 0.0    # du/ds inside the moving window
        p = np.array((pxy[0], pxy[1], pz[2]))
        v = np.array((vxy[0] * rate, vxy[1] * rate, vz[2]))
        return p, self.start_yaw + self.turn * sig, v, self.turn * dsig * rate / T
