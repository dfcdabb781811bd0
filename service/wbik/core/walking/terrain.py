"""Terrain: a height function z = h(x, y) over the world plane, with its normal.

Every terrain answers :meth:`Terrain.height` and :meth:`Terrain.normal` at a point (x, y). The unit
normal of the surface z = h(x, y) is n = (−∂h/∂x, −∂h/∂y, 1) / ‖(−∂h/∂x, −∂h/∂y, 1)‖. Kinds:

- :class:`FlatTerrain` — h = z0;
- :class:`SlopeTerrain` — a plane through the origin height z0 with gradient (gx, gy): h = z0 + gx·x + gy·y;
- :class:`StairsTerrain` — steps of ``rise`` every ``run`` metres along a heading, starting at ``start``;
- :class:`HeightField` — a grid of heights (a numpy array, or a grayscale image scaled to a height
  range), bilinearly interpolated; outside the grid the border value holds.

``terrain_from_spec("slope:0.1")`` and friends build them from the short strings the CLI takes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike


class Terrain:
    """The interface: heights and normals of the ground under a world point (x, y)."""

    name = "terrain"

    def height(self, x: float, y: float) -> float:
        raise NotImplementedError

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        """(∂h/∂x, ∂h/∂y); by central differences unless a subclass knows it exactly."""
        e = 1e-4
        return ((self.height(x + e, y) - self.height(x - e, y)) / (2 * e),
                (self.height(x, y + e) - self.height(x, y - e)) / (2 * e))

    def normal(self, x: float, y: float) -> np.ndarray:
        gx, gy = self.gradient(x, y)
        n = np.array([-gx, -gy, 1.0])
        unit: np.ndarray = n / np.linalg.norm(n)
        return unit

    def max_height_along(self, a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                         samples: int = 9) -> float:
        """The highest ground on the straight segment from (a₀, a₁) to (b₀, b₁), sampled."""
        return max(self.height(a[0] + s * (b[0] - a[0]),
                               a[1] + s * (b[1] - a[1])) for s in np.linspace(0.0, 1.0, samples))


class FlatTerrain(Terrain):
    name = "flat"

    def __init__(self, z0: float = 0.0):
        self.z0 = float(z0)

    def height(self, x: float, y: float) -> float:
        return self.z0

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        return 0.0, 0.0

    def max_height_along(self, a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                         samples: int = 9) -> float:
        return self.z0


class SlopeTerrain(Terrain):
    """h = z0 + gx·x + gy·y (a plane; ``gx = tan(pitch)`` climbs along +x)."""

    name = "slope"

    def __init__(self, gx: float, gy: float = 0.0, z0: float = 0.0):
        self.gx, self.gy, self.z0 = float(gx), float(gy), float(z0)

    def height(self, x: float, y: float) -> float:
        return self.z0 + self.gx * x + self.gy * y

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        return self.gx, self.gy


class StairsTerrain(Terrain):
    """Steps along the heading ``yaw``: h = rise · clamp(⌊(s − start)/run⌋ + 1, 0, n_steps), s the distance along it.

    The ground is flat (normal +z) everywhere except on the vertical risers, where it is undefined;
    :meth:`gradient` reports zero.
    """

    name = "stairs"

    def __init__(self, rise: float = 0.05, run: float = 0.3, start: float = 0.5, *, n_steps: int = 10,
                 yaw: float = 0.0):
        if run <= 0:
            raise ValueError(f"stair run must be positive, got {run!r}")
        self.rise, self.run, self.start = float(rise), float(run), float(start)
        self.n_steps, self.yaw = int(n_steps), float(yaw)
        self._dir = (math.cos(yaw), math.sin(yaw))

    def height(self, x: float, y: float) -> float:
        s = x * self._dir[0] + y * self._dir[1] - self.start
        if s < 0:
            return 0.0
        return self.rise * min(math.floor(s / self.run) + 1, self.n_steps)

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        return 0.0, 0.0


class HeightField(Terrain):
    """Heights on a regular grid, bilinearly interpolated.

    ``heights[i, j]`` is the height at x = origin_x + j·resolution, y = origin_y + i·resolution (rows
    along y, like an image seen from above with +y up the rows). Outside the grid the nearest border
    value holds. The gradient is the exact derivative of the bilinear patch.
    """

    name = "heightfield"

    def __init__(self, heights: ArrayLike, resolution: float = 0.05, origin: tuple[float, float] | None = None):
        h = np.asarray(heights, dtype=float)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise ValueError(f"a height field needs a 2-D array of at least 2 x 2, got shape {h.shape}")
        if not np.all(np.isfinite(h)):
            raise ValueError("height field contains non-finite values")
        if not resolution > 0:
            raise ValueError(f"resolution must be positive, got {resolution!r}")
        self.heights = h
        self.resolution = float(resolution)
        ny, nx = h.shape
        # Default: centred on the world origin.
        self.origin = origin if origin is not None else (-(nx - 1) * resolution / 2, -(ny - 1) * resolution / 2)

    @classmethod
    def from_image(cls, path: str | Path, resolution: float = 0.05,
                   height_range: tuple[float, float] = (0.0, 0.1),
                   origin: tuple[float, float] | None = None) -> HeightField:
        """A grayscale image (any format Pillow reads): black → height_range[0], white → height_range[1].

        The top row of the image is the largest y, so the picture reads like a map.
        """
        from PIL import Image

        with Image.open(path) as img:
            g = np.asarray(img.convert("F"), dtype=float)  # 0 … 255
        g = g[::-1] / 255.0
        lo, hi = height_range
        return cls(lo + (hi - lo) * g, resolution, origin)

    def _cell(self, x: float, y: float) -> tuple[int, int, float, float]:
        """The cell under (x, y): its row i and column j, and the offsets in it along x and y (in [0, 1])."""
        ny, nx = self.heights.shape
        u = (x - self.origin[0]) / self.resolution
        v = (y - self.origin[1]) / self.resolution
        u = min(max(u, 0.0), nx - 1.0)
        v = min(max(v, 0.0), ny - 1.0)
        j = min(int(u), nx - 2)
        i = min(int(v), ny - 2)
        return i, j, u - j, v - i

    def height(self, x: float, y: float) -> float:
        i, j, a, b = self._cell(x, y)
        h = self.heights
        return float(
            (1 - a) * (1 - b) * h[i, j]
            + a * (1 - b) * h[i, j + 1]
            + (1 - a) * b * h[i + 1, j]
            + a * b * h[i + 1, j + 1]
        )

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        ny, nx = self.heights.shape
        u = (x - self.origin[0]) / self.resolution
        v = (y - self.origin[1]) / self.resolution
        i, j, a, b = self._cell(x, y)
        h = self.heights
        dx = ((1 - b) * (h[i, j + 1] - h[i, j]) + b * (h[i + 1, j + 1] - h[i + 1, j])) / self.resolution
        dy = ((1 - a) * (h[i + 1, j] - h[i, j]) + a * (h[i + 1, j + 1] - h[i, j + 1])) / self.resolution
        if not 0.0 <= u <= nx - 1.0:
            dx = 0.0  # clamped outside the grid: flat in x
        if not 0.0 <= v <= ny - 1.0:
            dy = 0.0
        return float(dx), float(dy)


def bumps(size: float = 6.0, resolution: float = 0.05, amplitude: float = 0.03,
          wavelength: float = 1.2, seed: int = 0) -> HeightField:
    """A smooth bumpy height field: a sum of a few sinusoids with random phases, zero at the origin."""
    rng = np.random.default_rng(seed)
    n = int(round(size / resolution)) + 1
    xs = (np.arange(n) - (n - 1) / 2) * resolution
    X, Y = np.meshgrid(xs, xs)
    h = np.zeros_like(X)
    k = 2 * math.pi / wavelength
    for _ in range(3):
        th, ph = rng.uniform(0, 2 * math.pi, 2)
        h += np.sin(k * (math.cos(th) * X + math.sin(th) * Y) + ph)
    h *= amplitude / 3
    hf = HeightField(h, resolution)
    hf.heights = hf.heights - hf.height(0.0, 0.0)
    return hf


class RaisedTerrain(Terrain):
    """``terrain`` raised by ``dz``: where the centre of a foot sphere of radius dz is when it touches it
    (flat or gently sloped ground; the walking controller plans foot frames on it)."""

    def __init__(self, terrain: Terrain, dz: float):
        self.base, self.dz = terrain, float(dz)
        self.name = terrain.name

    def height(self, x: float, y: float) -> float:
        return self.base.height(x, y) + self.dz

    def max_height_along(self, a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                         samples: int = 9) -> float:
        return self.base.max_height_along(a, b, samples) + self.dz

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        return self.base.gradient(x, y)


def terrain_from_spec(spec: str | None) -> Terrain:
    """Parse ``flat``, ``flat:Z``, ``slope:GX[,GY]``, ``stairs:RISE,RUN[,START]``, ``bumps[:AMPLITUDE]``,
    or ``heightfield:IMAGE[,RESOLUTION,MAX_HEIGHT]`` (a grayscale image file)."""
    if not spec or spec == "flat":
        return FlatTerrain()
    kind, _, rest = spec.partition(":")
    args = [a for a in rest.split(",") if a] if rest else []
    try:
        if kind == "flat":
            return FlatTerrain(float(args[0]) if args else 0.0)
        if kind == "slope":
            return SlopeTerrain(*(float(a) for a in args[:2]))
        if kind == "stairs":
            return StairsTerrain(*(float(a) for a in args[:3]))
        if kind == "bumps":
            return bumps(amplitude=float(args[0]) if args else 0.03)
        if kind == "heightfield":
            if not args:
                raise ValueError("heightfield needs an image path")
            res = float(args[1]) if len(args) > 1 else 0.05
            top = float(args[2]) if len(args) > 2 else 0.1
            return HeightField.from_image(args[0], res, (0.0, top))
    except (TypeError, IndexError, ValueError) as exc:
        raise ValueError(f"bad terrain spec {spec!r}: {exc}") from exc
    raise ValueError(f"unknown terrain {kind!r}: use flat, slope, stairs, bumps or heightfield")
