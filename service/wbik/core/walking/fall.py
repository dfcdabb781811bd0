"""A fall seen in the base estimate: the test of :class:`~wbik.core.walking.controller.FallOptions`.

:func:`fall_reason` says why the estimated trunk counts as fallen (tilted more than ``tilt`` from
the ground's normal under it, or lower than ``height_share`` of the planned height above that
ground), or "" when it does not; the controller declares the fall once that has lasted ``persist``.
"""

from __future__ import annotations

import math

import numpy as np

from ..estimation import BaseEstimate
from .terrain import Terrain


def fall_reason(est: BaseEstimate, terrain: Terrain, planned_z: float, tilt_limit: float, height_share: float) -> str:
    """Why ``est`` is fallen on ``terrain`` with the base planned at height ``planned_z`` (world), or ""."""
    x, y = float(est.position[0]), float(est.position[1])
    gx, gy = terrain.gradient(x, y)
    normal = np.array([-gx, -gy, 1.0]) / math.sqrt(1.0 + gx * gx + gy * gy)
    tilt = math.acos(float(np.clip(est.rotation[:, 2].dot(normal), -1.0, 1.0)))
    if tilt > tilt_limit:
        return f"the trunk is tilted {tilt:.2f} rad from the ground's normal (limit {tilt_limit:g})"
    ground = terrain.height(x, y)
    height, low = float(est.position[2]) - ground, height_share * (planned_z - ground)
    return f"the trunk is {height:.3f} m above the ground (limit {low:.3f})" if height < low else ""
