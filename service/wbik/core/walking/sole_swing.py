"""A flat foot's swing: the sole kept parallel to the ground, lifted by a clearance, turned on the way.

The foot frame's position follows :class:`~wbik.core.walking.swing.SwingTrajectory` (a quintic
blend σ(s) horizontally, a bump to ``apex`` above the higher end vertically: zero velocity and
acceleration at lift-off and touch-down) and its heading turns from ψ₀ to ψ₁ along the same blend,
ψ(s) = ψ₀ + σ(s)·wrap(ψ₁ − ψ₀); roll and pitch stay zero (flat ground: the sole parallel to it).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .swing import SwingTrajectory, blend


class SoleSwing:
    def __init__(self, start: ArrayLike, start_yaw: float, end: ArrayLike, end_yaw: float, duration: float,
                 apex: float):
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
        p, v = self.path.evaluate(t)
        s = min(max(t / self.duration, 0.0), 1.0)
        sig, dsig = blend(s)
        return p, self.start_yaw + self.turn * sig, v, self.turn * dsig / self.duration
