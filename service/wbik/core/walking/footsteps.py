"""Footsteps of a biped from a base velocity command: where each foot lands, step after step.

A step lasts T = T_ss + T_ds (single support, then double support). The planner keeps a *walk
frame* F, the frame of the two feet standing side by side (each foot sits at its nominal offset
oₛ from it, the standing pose's). Seen from the support foot's pose P, F₀ = P ∘ oₛ⁻¹. Each next
step k, of side sₖ (left and right alternate), moves the frame by

    Fₖ = Fₖ₋₁ ∘ (vx·T, dyₖ, dψₖ),   dyₖ = 2·vy·T when the step goes toward vy (0 otherwise),
                                     dψₖ = 2·ωz·T when the step turns toward ωz (0 otherwise)

and the foot lands at Fₖ ∘ oₛₖ: the foot on the side of the motion opens the step, the other
closes it, so the feet never cross and over two steps the frame moves by (vx, vy, ωz)·2T.
A landing closer to the support sole than ``clearance`` (soles as rectangles, in the support's
frame) is moved outward. Poses are (x, y, ψ) of the foot frame on the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LEFT, RIGHT = 0, 1


def side_sign(side: int) -> float:
    """+1 for the left foot (toward +y), −1 for the right."""
    return 1.0 if side == LEFT else -1.0


def compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """a ∘ b for planar poses (x, y, ψ)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def inverse(a: tuple[float, float, float]) -> tuple[float, float, float]:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-(c * a[0] + s * a[1]), -(-s * a[0] + c * a[1]), -a[2])


def relative(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """a⁻¹ ∘ b: pose b seen from pose a (the angle wrapped into (−π, π])."""
    x, y, yaw = compose(inverse(a), b)
    return (x, y, math.remainder(yaw, math.tau))


@dataclass(frozen=True)
class Footstep:
    side: int                  # LEFT or RIGHT (index into the biped's two feet)
    x: float                   # the foot frame's ground position and heading
    y: float
    yaw: float

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


@dataclass
class FootstepOptions:
    clearance: float = 0.03        # m, least lateral gap between the two soles' rectangles


class FootstepPlanner:
    """Plans footsteps from the current support foot and a command; see the module docstring.

    ``offsets``: each foot's nominal (x, y, ψ) in the walk frame (LEFT, RIGHT); ``sole_boxes``: each
    sole's (x_min, x_max, y_min, y_max) in its foot frame.
    """

    def __init__(self, offsets: list[tuple[float, float, float]],
                 sole_boxes: list[tuple[float, float, float, float]], options: FootstepOptions | None = None):
        if len(offsets) != 2 or len(sole_boxes) != 2:
            raise ValueError("a biped has two feet")
        self.offsets = [tuple(float(v) for v in o) for o in offsets]
        self.boxes = [tuple(float(v) for v in b) for b in sole_boxes]
        self.options = options or FootstepOptions()

    def walk_frame(self, support: Footstep) -> tuple[float, float, float]:
        """F₀: the walk frame as the support foot places it."""
        return compose(support.pose, inverse(self.offsets[support.side]))  # type: ignore[arg-type]

    def frame_of(self, feet: list[tuple[float, float, float]]) -> tuple[float, float, float]:
        """The walk frame of two feet (the mean of what each foot says, headings averaged on the circle)."""
        a = compose(feet[0], inverse(self.offsets[0]))  # type: ignore[arg-type]
        b = compose(feet[1], inverse(self.offsets[1]))  # type: ignore[arg-type]
        yaw = a[2] + 0.5 * math.remainder(b[2] - a[2], math.tau)
        return (0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), yaw)

    @staticmethod
    def displacement(side: int, vx: float, vy: float, wz: float, period: float) -> tuple[float, float, float]:
        """How far the walk frame moves with a step of ``side`` (see the module docstring)."""
        sg = side_sign(side)
        dy = 2.0 * vy * period if vy * sg > 0 else 0.0
        dyaw = 2.0 * wz * period if wz * sg > 0 else 0.0
        return (vx * period, dy, dyaw)

    def landing(self, support: Footstep, frame: tuple[float, float, float], side: int,
                frame_given: bool = True) -> Footstep:
        """The foot of ``side`` placed at ``frame`` ∘ o_side (``frame_given=False``: ``frame`` is the
        foot's pose itself), moved outward if too close to ``support``."""
        x, y, yaw = compose(frame, self.offsets[side]) if frame_given else frame  # type: ignore[arg-type]
        rel = relative(support.pose, (x, y, yaw))
        push = self._outward(support.side, side, rel)
        if push > 0.0:
            c, s = math.cos(support.yaw), math.sin(support.yaw)
            sg = side_sign(side)
            x, y = x - s * sg * push, y + c * sg * push
        return Footstep(side, x, y, yaw)

    def _outward(self, support_side: int, side: int, rel: tuple[float, float, float]) -> float:
        """How far (m) the swing foot at ``rel`` (in the support foot's frame) must move outward to
        keep ``clearance`` from the support sole (corners of its rectangle against the support's)."""
        sx0, sx1, sy0, sy1 = self.boxes[support_side]
        x0, x1, y0, y1 = self.boxes[side]
        c, s = math.cos(rel[2]), math.sin(rel[2])
        ys = [rel[1] + s * u + c * v for u in (x0, x1) for v in (y0, y1)]
        sg = side_sign(side)
        if sg > 0:   # the swing foot is the left one: its lowest corner must clear the support's top edge
            return max(0.0, sy1 + self.options.clearance - min(ys))
        return max(0.0, max(ys) - (sy0 - self.options.clearance))

    def plan(self, support: Footstep, first_side: int, command: tuple[float, float, float], period: float,
             count: int) -> list[Footstep]:
        """``count`` footsteps after ``support`` (which stays), the first of side ``first_side``,
        each landing a ``period`` after the last at the command (vx, vy, ωz)."""
        vx, vy, wz = command
        frame = self.walk_frame(support)
        steps: list[Footstep] = []
        prev = support
        side = first_side
        for _ in range(count):
            frame = compose(frame, self.displacement(side, vx, vy, wz, period))
            step = self.landing(prev, frame, side)
            steps.append(step)
            prev = step
            side = 1 - side
        return steps

    def is_nominal(self, a: Footstep, b: Footstep, tol: float = 2e-3, yaw_tol: float = 0.01) -> bool:
        """The two feet stand as in the standing pose relative to each other."""
        want = relative(self.offsets[a.side], self.offsets[b.side])  # type: ignore[arg-type]
        got = relative(a.pose, b.pose)
        return (abs(got[0] - want[0]) <= tol and abs(got[1] - want[1]) <= tol
                and abs(math.remainder(got[2] - want[2], math.tau)) <= yaw_tol)


def first_side(vy: float, wz: float) -> int:
    """Which foot opens a walk: the one toward the sideways motion, else the turn, else the left."""
    if abs(vy) > 1e-6:
        return LEFT if vy > 0 else RIGHT
    if abs(wz) > 1e-6:
        return LEFT if wz > 0 else RIGHT
    return LEFT


def offsets_from_stance(feet_xy: np.ndarray, feet_yaw: list[float], base_xy: np.ndarray,
                        base_yaw: float, spacing: float | None = None) -> list[tuple[float, float, float]]:
    """Each foot's (x, y, ψ) in a walk frame at the base's ground point and heading; ``spacing``
    (m, centre to centre) replaces the standing pose's lateral distance when given."""
    frame = (float(base_xy[0]), float(base_xy[1]), float(base_yaw))
    out = [relative(frame, (float(p[0]), float(p[1]), float(yaw))) for p, yaw in zip(feet_xy, feet_yaw)]
    mid_x = 0.5 * (out[0][0] + out[1][0])
    half = 0.5 * (spacing if spacing is not None else abs(out[0][1] - out[1][1]))
    return [(mid_x, half, 0.0), (mid_x, -half, 0.0)]
