"""Centre of mass inside the support polygon."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..configuration import Configuration
from ..robot import Robot
from ..tasks.com import com_and_jacobian
from .limit import Limit


class ComSupportPolygonLimit(Limit):
    """The CoM's ground projection stays inside the stance feet's convex hull, shrunk by ``margin``.

    The hull of the stance points (their x, y) is the set {x : a_iᵀ x + b_i ≤ 0} with unit outward
    normals a_i. Shrinking by the margin m and linearising c(q ⊕ Δq) ≈ c(q) + J_c Δq gives

        a_iᵀ J_c,xy Δq ≤ −b_i − m − a_iᵀ c_xy(q)        i.e.   G Δq ≤ h,  G = A J_c,xy,  h = −b − m − A c_xy.

    Needs at least three stance points that are not collinear (a two-foot trot line has no
    interior). A configuration already outside gets rows that pull the CoM back in; if hard tasks
    forbid that, the QP is infeasible and the step fails rather than breaking the balance rule.
    """

    def __init__(self, robot: Robot, stance_points: ArrayLike, margin: float = 0.0):
        pts = np.asarray(stance_points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3) or pts.shape[0] < 3:
            raise ValueError(f"need at least three stance points of 2 or 3 coordinates, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("stance points must be finite")
        if not (np.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be finite and non-negative, got {margin!r}")
        from scipy.spatial import ConvexHull, QhullError  # on first use: slow to import, seldom needed

        try:
            hull = ConvexHull(pts[:, :2])
        except QhullError:
            raise ValueError("stance points are collinear: the support polygon has no interior") from None
        self.robot = robot
        self.margin = float(margin)
        self.A = hull.equations[:, :2].copy()   # unit outward normals
        self.b = hull.equations[:, 2].copy()
        self.vertices = pts[hull.vertices, :2].copy()  # counter-clockwise

    def signed_distance(self, com_xy: np.ndarray) -> float:
        """Distance from ``com_xy`` to the polygon's boundary (positive inside)."""
        return float(np.min(-(self.A @ np.asarray(com_xy)[:2] + self.b)))

    def inequality_rows(self, robot: Robot) -> int:
        return int(self.A.shape[0])

    def inequality(self, config: Configuration) -> tuple[np.ndarray, np.ndarray]:
        c, J = com_and_jacobian(config)
        G = self.A @ J[:2]
        h = -self.b - self.margin - self.A @ c[:2]
        return G, h
