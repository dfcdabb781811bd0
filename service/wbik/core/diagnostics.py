"""Singularity diagnostics: how well each leg can move its foot.

For a foot f with leg joints L (the joints on its chain from the root) the leg Jacobian is the
foot's position Jacobian restricted to those joints and to the axes the foot can move along
(``robot.foot_axes``: x, y, z; x, y for the planar arms):

    J_leg = J_lin,f[axes, L]                                  (m × n, usually 3 × 3 or 3 × 6)

Its singular values σ_1 ≥ … ≥ σ_k (k = min(m, n)) are the foot speeds (m/s) per unit joint speed
along the principal directions. Reported per leg:

* ``manipulability`` w = Π σ_i, which is √det(J_leg J_legᵀ) when m ≤ n (Yoshikawa's measure;
  for the 2-link arm it is |det J| = l1·l2·|sin q2|);
* ``min_singular_value`` σ_min = σ_k, the speed in the worst direction;
* ``near_singular`` when σ_min < NEAR_SINGULAR_RATIO · σ_max, i.e. the leg's inverse condition
  number is below 5 % — the foot can then move 20× slower in some direction than in another and
  pseudoinverse steps are amplified by that factor. A straight knee drives σ_min to 0; for the
  2-link arm with l1 = l2 the flag is raised within about 14° of q2 = 0 and 3° of q2 = π. Every
  named robot's standing pose has a ratio above 0.3.

The measure is invariant to the base's pose (a rotation of the rows does not change singular
values), so it depends on the leg's own joints only.
"""

from __future__ import annotations

import math
import threading
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .robot import Robot

NEAR_SINGULAR_RATIO = 0.05
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class LegDiagnostics(NamedTuple):
    foot: str
    manipulability: float
    min_singular_value: float
    near_singular: bool


def _leg_index(robot: Robot, foot: str) -> tuple[int, tuple[np.ndarray, ...]]:
    """The foot's frame id and the (rows, columns) of its leg block in a frame Jacobian (memoised on the robot)."""
    memo = robot.__dict__.setdefault("_leg_index_memo", {})
    hit: tuple[int, tuple[np.ndarray, ...]] | None = memo.get(foot)
    if hit is None:
        hit = memo[foot] = (robot.frame_id(foot), np.ix_(np.array(robot.foot_axes), robot.leg_v(foot)))
    return hit


def leg_jacobian(robot: Robot, data: pin.Data, foot: str) -> np.ndarray:
    """J_leg at the kinematics already computed in ``data`` (``computeJointJacobians`` + frames)."""
    fid, block = _leg_index(robot, foot)
    J_leg: np.ndarray = pin.getFrameJacobian(robot.model, data, fid, _LWA)[block]
    return J_leg


_scratch = threading.local()


def _compute(robot: Robot, q: np.ndarray) -> pin.Data:
    """Kinematics at ``q`` in a pinocchio Data reused per thread and robot (a new one per call would cost
    more than the diagnostics)."""
    cache = _scratch.__dict__.setdefault("data", {})
    data = cache.get(id(robot.model))
    if data is None:
        data = cache[id(robot.model)] = robot.model.createData()
    pin.computeJointJacobians(robot.model, data, np.asarray(q, dtype=float))
    pin.updateFramePlacements(robot.model, data)
    return data


def singular_values(J: np.ndarray) -> np.ndarray:
    return np.linalg.svd(J, compute_uv=False)


def manipulability(robot: Robot, q: np.ndarray, foot: str, data: pin.Data | None = None) -> float:
    """w = Π σ_i(J_leg) = √det(J_leg J_legᵀ) for a leg with at least as many joints as foot axes."""
    data = data if data is not None else _compute(robot, q)
    return float(np.prod(singular_values(leg_jacobian(robot, data, foot))))


def total_manipulability(robot: Robot, q: np.ndarray) -> float:
    """Σ over the legs of their manipulability: the secondary objective of the ``nullspace`` method."""
    data = _compute(robot, q)
    return float(sum(manipulability(robot, q, f, data) for f in robot.feet))


class _Stacked:
    """Every leg block of a robot whose legs all have the same shape, gathered from one stacked
    frame Jacobian with one ``take`` (memoised on the robot)."""

    def __init__(self, robot: Robot):
        self.fids = [robot.frame_id(f) for f in robot.feet]
        nv = robot.model.nv
        rows, cols = zip(*(_leg_index(robot, f)[1] for f in robot.feet))
        # (legs, m, n) flat indices
        self.gather = np.stack([(6 * k + r) * nv + c for k, (r, c) in enumerate(zip(rows, cols))])

    @staticmethod
    def of(robot: Robot) -> _Stacked | None:
        memo = robot.__dict__
        if "_leg_stack_memo" not in memo:
            shapes = {(len(robot.foot_axes), len(robot.leg_v(f))) for f in robot.feet}
            memo["_leg_stack_memo"] = _Stacked(robot) if len(shapes) == 1 and robot.feet else None
        stacked: _Stacked | None = memo["_leg_stack_memo"]
        return stacked


def leg_diagnostics(robot: Robot, q: np.ndarray, data: pin.Data | None = None) -> list[LegDiagnostics]:
    """One :class:`LegDiagnostics` per foot of ``robot`` at configuration ``q``.

    ``data``, when given, must hold the kinematics at ``q`` (``computeJointJacobians`` and frame
    placements, as a :class:`~wbik.core.configuration.Configuration` leaves them): they are then
    not computed again.
    """
    data = data if data is not None else _compute(robot, q)
    stacked = _Stacked.of(robot)
    if stacked is not None:
        model = robot.model
        # a fresh array, not a buffer on the robot: several threads may diagnose the same robot at once
        stack = np.concatenate([pin.getFrameJacobian(model, data, f, _LWA) for f in stacked.fids])
        values = np.linalg.svd(stack.take(stacked.gather), compute_uv=False)  # one batched SVD, (legs, k)
        if values.shape[1] == 0:
            return [LegDiagnostics(f, 1.0, 0.0, True) for f in robot.feet]
        # on plain floats: a handful of legs cost less than numpy's per-call overhead (profiled)
        return [LegDiagnostics(foot, math.prod(s), s[-1], s[-1] < NEAR_SINGULAR_RATIO * s[0] or s[0] == 0.0)
                for foot, s in zip(robot.feet, values.tolist())]
    out = []
    for foot in robot.feet:
        s = singular_values(leg_jacobian(robot, data, foot))
        largest = float(s[0]) if s.size else 0.0
        smallest = float(s[-1]) if s.size else 0.0
        out.append(LegDiagnostics(foot, float(np.prod(s)), smallest,
                                  bool(smallest < NEAR_SINGULAR_RATIO * largest) or largest == 0.0))
    return out
