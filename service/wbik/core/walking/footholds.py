"""Footholds by the Raibert heuristic, clamped to the leg's reach and projected on the terrain.

For a foot that lifts off now and lands after the remaining swing time, with p_hip the ground point
under its hip at touch-down (predicted from the base's current velocity), v the base's horizontal
velocity, v_cmd the commanded one, ω = (0, 0, ω_z) the yaw rate and h the base height:

    p = p_hip + (T_stance / 2)·v + k·(v − v_cmd) + ½·√(h/g)·(v × ω)

The first term centres the stance on the hip, the second steps further out when the base is faster
than asked (Raibert's velocity feedback), the third leans the step into a turn (centrifugal term).
The horizontal offset p − p_hip is clamped to a disc of radius ``max_reach``, then z = terrain(x, y).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .terrain import Terrain


@dataclass
class FootholdOptions:
    feedback_gain: float = 0.03   # k (s)
    max_reach: float = 0.12       # horizontal radius around the hip's ground point (m)
    gravity: float = 9.81


def raibert_offset(v: ArrayLike, v_cmd: ArrayLike, omega_z: float, stance_duration: float,
                   height: float, options: FootholdOptions) -> np.ndarray:
    """The horizontal offset from the hip's ground point (2,), before clamping."""
    v_xy = np.asarray(v, dtype=float)[:2]
    v_cmd_xy = np.asarray(v_cmd, dtype=float)[:2]
    # v × (0,0,ω)
    centrifugal = 0.5 * math.sqrt(max(height, 0.0) / options.gravity) * np.array([v_xy[1], -v_xy[0]]) * omega_z
    offset: np.ndarray = 0.5 * stance_duration * v_xy + options.feedback_gain * (v_xy - v_cmd_xy) + centrifugal
    return offset


def clamp_disc(offset: ArrayLike, radius: float) -> np.ndarray:
    o = np.asarray(offset, dtype=float)
    n = float(np.linalg.norm(o))
    clamped: np.ndarray = o if n <= radius else o * (radius / n)
    return clamped


def foothold(hip_ground: Sequence[float] | np.ndarray, v: Sequence[float] | np.ndarray,
             v_cmd: Sequence[float] | np.ndarray, omega_z: float,
             stance_duration: float, height: float, terrain: Terrain, options: FootholdOptions) -> np.ndarray:
    """The landing point (3,) in world coordinates; ``hip_ground`` is (x, y) of the hip at touch-down.
    The same as :func:`raibert_offset` and :func:`clamp_disc`, in scalars (it runs for every swinging foot
    every tick)."""
    vx, vy = float(v[0]), float(v[1])
    k, half = options.feedback_gain, 0.5 * stance_duration
    lean = 0.5 * math.sqrt(max(height, 0.0) / options.gravity) * omega_z
    ox = half * vx + k * (vx - float(v_cmd[0])) + lean * vy
    oy = half * vy + k * (vy - float(v_cmd[1])) - lean * vx
    n = math.hypot(ox, oy)
    if n > options.max_reach:
        ox, oy = ox * (options.max_reach / n), oy * (options.max_reach / n)
    x, y = float(hip_ground[0]) + ox, float(hip_ground[1]) + oy
    return np.array([x, y, terrain.height(x, y)])
