"""Flat soles: where a biped's feet touch the ground, and the support polygons they make.

A :class:`Sole` is a convex polygon in the plane of the sole, given in the foot frame's (x, y),
``depth`` metres below the frame along its −z axis (a G1's ankle-roll frame stands 3.5 cm above
its sole; a Talos' sole frame is on it, depth 0). With the foot flat on the ground at pose
(x, y, ψ) the frame stands ``depth`` above the ground and the sole's corners are at

    cᵢ = (x, y) + R(ψ)·(uᵢ, vᵢ).

The support polygon is the sole of the stance foot in single support, the convex hull of both
soles in double support. :func:`margin` is the signed distance of a point to a convex polygon's
boundary (positive inside), :func:`clamp_into` the point moved into the polygon shrunk by a margin.

Where soles come from (:func:`robot_soles`): the table :data:`SOLES` for named robots whose URDF
has mesh collisions only (Talos: the 0.2 × 0.13 m sole of its contact models), else the foot
link's primitive collision geometry (four or more spheres on one plane: their centres, the plane
lowered by their radius — the G1's URDF; or a box: its bottom face).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..robot import Robot


@dataclass(frozen=True)
class Sole:
    """One foot's sole: ``corners`` (k × 2, counter-clockwise convex polygon, foot frame) ``depth`` below it."""

    frame: str
    corners: np.ndarray
    depth: float
    center: np.ndarray = field(init=False)                 # the bounding box's centre (foot frame x, y)
    box: tuple[float, float, float, float] = field(init=False)  # (x_min, x_max, y_min, y_max), foot frame
    _center: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners, dtype=float).reshape(-1, 2)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        object.__setattr__(self, "corners", corners)
        object.__setattr__(self, "center", 0.5 * (lo + hi))
        object.__setattr__(self, "box", (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])))
        object.__setattr__(self, "_center", (float(0.5 * (lo[0] + hi[0])), float(0.5 * (lo[1] + hi[1]))))

    def world_corners(self, x: float, y: float, yaw: float) -> np.ndarray:
        """The corners on the ground for the foot frame at (x, y) with heading ``yaw`` (flat foot)."""
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        out: np.ndarray = np.array([x, y]) + self.corners.dot(R.T)
        return out

    def world_center(self, x: float, y: float, yaw: float) -> np.ndarray:
        c, s = math.cos(yaw), math.sin(yaw)
        u, v = self._center
        return np.array((x + c * u - s * v, y + s * u + c * v))

    def inradius(self) -> float:
        """The largest margin a point can keep inside the sole."""
        return polygon_inradius(self.corners)


def shrunk(sole: Sole, by: float) -> Sole:
    """``sole`` with every edge moved inward by ``by`` (m), same frame and depth; ValueError when
    nothing of it would be left (``by`` negative, or not below the sole's inradius)."""
    if by == 0.0:
        return sole
    if not (math.isfinite(by) and 0.0 < by < sole.inradius()):
        raise ValueError(f"a sole margin must be in [0, {sole.inradius():.4f}) m for the sole of {sole.frame!r}, "
                         f"got {by!r}")
    return Sole(sole.frame, shrink(sole.corners, by), sole.depth)


def rectangle(x_min: float, x_max: float, y_min: float, y_max: float) -> np.ndarray:
    return np.array([[x_min, y_min], [x_max, y_min], [x_max, y_max], [x_min, y_max]], dtype=float)


# Named robots whose URDF gives no primitive sole: (x_min, x_max, y_min, y_max, depth) per foot frame.
# Talos: the rectangle of its whole-body controllers' contact models, ±0.10 m by ±0.065 m about the
# sole frame, which lies on the sole (0.107 m below the ankle).
SOLES: dict[str, tuple[float, float, float, float, float]] = {
    "talos": (-0.10, 0.10, -0.065, 0.065, 0.0),
}


def convex_hull(points: ArrayLike) -> np.ndarray:
    """The convex hull of 2-D points (Andrew's monotone chain), counter-clockwise, without repeated
    or collinear vertices."""
    # rounded to 1e-9 m first: points that differ by rounding noise only would otherwise break the
    # lexicographic order the monotone chain relies on (a corner of a sole turned by 1e-10 rad was lost)
    pts = sorted({(round(float(p[0]), 9), round(float(p[1]), 9)) for p in np.asarray(points, dtype=float)})
    if len(pts) <= 2:
        return np.array(pts, dtype=float)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 1e-12:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def _edges(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals n_i and offsets b_i of a counter-clockwise polygon: inside ⇔ n_i·p ≤ b_i."""
    n, b = _edge_list(poly.tolist())
    return np.array(n), np.array(b)


def _edge_list(pts: list[list[float]]) -> tuple[list[tuple[float, float]], list[float]]:
    """:func:`_edges` on plain floats (a support polygon has a handful of vertices: numpy's calls cost more)."""
    k = len(pts)
    normals, offsets = [], []
    for i in range(k):
        (ax, ay), (bx, by) = pts[i], pts[(i + 1) % k]
        nx, ny = by - ay, -(bx - ax)
        norm = math.hypot(nx, ny)
        nx, ny = nx / norm, ny / norm
        normals.append((nx, ny))
        offsets.append(nx * ax + ny * ay)
    return normals, offsets


def margin(point: ArrayLike, poly: np.ndarray) -> float:
    """Signed distance from ``point`` to the boundary of the convex polygon ``poly`` (> 0 inside).

    Inside it is min_i (b_i − n_i·p), exactly the distance to the nearest edge; outside the value
    returned is the distance to the polygon (negated)."""
    p = np.asarray(point, dtype=float)
    px, py = float(p[0]), float(p[1])
    pts = poly.tolist()
    normals, offsets = _edge_list(pts)
    inside = min(b - (nx * px + ny * py) for (nx, ny), b in zip(normals, offsets))
    if inside >= 0.0:
        return inside
    k = len(pts)
    return -min(math.dist((px, py), _closest(px, py, pts[i], pts[(i + 1) % k])) for i in range(k))


def _closest(px: float, py: float, a: list[float], b: list[float]) -> tuple[float, float]:
    """The point of segment ab nearest to (px, py)."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    dd = dx * dx + dy * dy
    t = 0.0 if dd <= 0.0 else min(max(((px - a[0]) * dx + (py - a[1]) * dy) / dd, 0.0), 1.0)
    return a[0] + t * dx, a[1] + t * dy


def shrink(poly: np.ndarray, by: float) -> np.ndarray:
    """The convex polygon {p : n_i·p ≤ b_i − by}: every edge moved inward by ``by`` (the original
    clipped by each moved edge in turn; a short edge may vanish). A polygon thinner than 2·by
    collapses to its innermost point."""
    if by <= 0.0:
        return poly
    pts = [tuple(p) for p in poly.tolist()]
    normals, offsets = _edge_list(poly.tolist())
    for (nx, ny), b in zip(normals, offsets):
        c = b - by
        out: list[tuple[float, float]] = []
        k = len(pts)
        for i in range(k):
            a, e = pts[i], pts[(i + 1) % k]
            da, de = nx * a[0] + ny * a[1] - c, nx * e[0] + ny * e[1] - c
            if da <= 0.0:
                out.append(a)
            if (da < 0.0 < de) or (de < 0.0 < da):
                t = da / (da - de)
                out.append((a[0] + t * (e[0] - a[0]), a[1] + t * (e[1] - a[1])))
        pts = out
        if len(pts) < 3:
            return np.array([chebyshev_center(poly)])
    return np.array(pts)


def chebyshev_center(poly: np.ndarray) -> np.ndarray:
    """The point of the polygon farthest from its boundary (found with :func:`polygon_inradius`)."""
    r = polygon_inradius(poly)
    n, b = _edges(poly)
    p = poly.mean(axis=0)
    for _ in range(200):
        viol = n.dot(p) - (b - r)
        i = int(np.argmax(viol))
        if viol[i] <= 1e-9:
            break
        p = p - viol[i] * n[i]
    out: np.ndarray = p
    return out


def polygon_inradius(poly: np.ndarray) -> float:
    """The largest margin any point keeps inside the polygon (its Chebyshev radius), by a small LP
    done as bisection over the shrunk polygons' feasibility (exact to 1e-6 m)."""
    n, b = _edges(poly)
    lo, hi = 0.0, float(max(np.ptp(poly[:, 0]), np.ptp(poly[:, 1])))
    centroid = poly.mean(axis=0)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _feasible(n, b - mid, centroid):
            lo = mid
        else:
            hi = mid
    return lo


def _feasible(n: np.ndarray, b: np.ndarray, start: np.ndarray) -> bool:
    """Is {p : n p ≤ b} non-empty? (Cyclic projections onto the half-planes from ``start``.)"""
    p = start.copy()
    for _ in range(200):
        viol = n.dot(p) - b
        i = int(np.argmax(viol))
        if viol[i] <= 1e-9:
            return True
        p = p - viol[i] * n[i]
    return bool((n.dot(p) - b).max() <= 1e-7)


def clamp_into(point: ArrayLike, poly: np.ndarray) -> np.ndarray:
    """``point`` if it lies in the convex polygon, else the polygon's nearest boundary point."""
    p = np.asarray(point, dtype=float)
    px, py = float(p[0]), float(p[1])
    if len(poly) == 1:
        only: np.ndarray = poly[0].copy()
        return only
    pts = poly.tolist()
    normals, offsets = _edge_list(pts)
    if all(nx * px + ny * py <= b + 1e-12 for (nx, ny), b in zip(normals, offsets)):
        return np.array((px, py))
    k = len(pts)
    best = min((_closest(px, py, pts[i], pts[(i + 1) % k]) for i in range(k)),
               key=lambda c: (c[0] - px) ** 2 + (c[1] - py) ** 2)
    return np.array(best)


def support_polygon(soles: list[Sole], poses: list[tuple[float, float, float]]) -> np.ndarray:
    """The convex hull of the given soles at their (x, y, yaw) poses (one sole: that sole)."""
    pts = np.vstack([s.world_corners(*p) for s, p in zip(soles, poses)])
    return convex_hull(pts)


# -- where soles come from ------------------------------------------------------------------------
def _urdf_text(robot: Robot) -> str | None:
    if robot.urdf_xml is not None:
        return robot.urdf_xml
    if robot.urdf_path is not None and Path(robot.urdf_path).is_file():
        return Path(robot.urdf_path).read_text()
    return None


def _link_primitives(urdf: str, link_name: str, frame_in_link: pin.SE3) -> tuple[np.ndarray, float] | None:
    """(corners, depth) of a sole made by a link's collision spheres (≥ 3 on one plane) or a box,
    expressed in the foot frame (``frame_in_link``: the foot frame's pose in the link)."""
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError:
        return None
    link = next((lk for lk in root.iter("link") if lk.get("name") == link_name), None)
    if link is None:
        return None
    to_frame = frame_in_link.inverse()
    spheres, boxes = [], []
    for col in link.iter("collision"):
        origin = col.find("origin")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        pose = to_frame * pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))
        sphere, box = col.find("geometry/sphere"), col.find("geometry/box")
        if sphere is not None:
            r = float(sphere.get("radius", "0"))
            spheres.append((pose.translation, r))
        elif box is not None:
            boxes.append((pose, [float(v) / 2 for v in box.get("size", "0 0 0").split()]))
    if len(spheres) >= 3:
        z = [p[2] - r for p, r in spheres]
        if max(z) - min(z) < 1e-4:
            hull = convex_hull([p[:2] for p, _ in spheres])
            if len(hull) >= 3:
                return hull, -float(np.mean(z))
    for pose, (hx, hy, hz) in boxes:
        if np.allclose(pose.rotation, np.eye(3), atol=1e-6):
            c = pose.translation
            return rectangle(c[0] - hx, c[0] + hx, c[1] - hy, c[1] + hy), -float(c[2] - hz)
    return None


def robot_soles(robot: Robot) -> list[Sole] | None:
    """The sole of each of ``robot``'s feet, or None when its feet are not flat soles (see the module docstring)."""
    if robot.name in SOLES:
        x0, x1, y0, y1, depth = SOLES[robot.name]
        return [Sole(f, rectangle(x0, x1, y0, y1), depth) for f in robot.feet]
    urdf = _urdf_text(robot)
    if urdf is None:
        return None
    m = robot.model
    out = []
    for foot in robot.feet:
        frame = m.frames[robot.frame_id(foot)]
        # the URDF link the frame belongs to: the frame itself when it is a body, else the body on its joint
        link, in_link = foot, pin.SE3.Identity()
        if frame.type != pin.FrameType.BODY:
            return None
        found = _link_primitives(urdf, link, in_link)
        if found is None:
            return None
        corners, depth = found
        out.append(Sole(foot, corners, depth))
    return out
