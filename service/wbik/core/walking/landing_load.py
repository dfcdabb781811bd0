"""How much of its stance force a landing foot's leg is asked to push: once the robot has touched down, not the plan.

The gait puts a foot down at its planned touch-down, but a leg that lags its swing is often still in
the air then: measured in lockstep, Menagerie's Go1 (damped joints, soft feet) trotting sideways at
0.2 m/s lands its leading feet 38–40 ms late, 35 mm above the ground at the planned instant; the Go1
from its URDF lands its front feet 26 ms late trotting forward at 0.5 m/s. Driven by the torque of a
stance force (−Jᵀf for some 70 N), such a leg throws its foot at the ground: it struck at 0.47 m/s
along x and slid about 10 mm, the diagonal foot then carried the trunk alone with a tangential force of
15–18 N and crept under it, and leg odometry (which cannot see a slip) let the trunk creep backward by
about 4 mm/s — the sideways trot's drift, 9.6 cm per 5 m.

So the stance-force distribution still balances the base over every planned stance foot
(:class:`~wbik.core.dynamics.Feedforward`), but each foot's torques apply a share λ ∈ [0, 1] of its
force:

    λ = 0                                  the plan's stance began, the robot's contact sensor has not
                                           yet seen the foot touch
    λ = min(1, t_touched / ramp)           after its first touch (t_touched: time since), ramping in

A contact lost again within the stance (a bounce) keeps λ: the first touch counts. Feet that stand from
the start, and every foot when the measurements carry no contacts, have λ = 1 (the torques as planned).
A foot whose contact has not come ``max_wait`` after its planned touch-down (0.06 s: late feet land
26–40 ms late) is taken as touched then: a contact sensor stuck at "no contact" costs each stance
that much of its load, never the whole stance.
Bounding the late foot's force inside the distribution instead (the QP then puts the whole weight on
the feet already down) was measured too: the drift went as well, but the forward trot rolled twice as
much (0.077 rad rms at 0.5 m/s on the URDF's model) and the 10° slope lost 17 % of its speed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


class LandingLoad:
    """λ per foot (:attr:`share`, ``robot.feet`` order), updated once per closed-loop tick."""

    def __init__(self, n_feet: int, ramp: float = 0.02, max_wait: float = 0.06):
        if not (math.isfinite(ramp) and ramp >= 0):
            raise ValueError(f"the landing ramp must be finite and ≥ 0, got {ramp!r}")
        if not (math.isfinite(max_wait) and max_wait >= 0):
            raise ValueError(f"the landing wait must be finite and ≥ 0, got {max_wait!r}")
        self.n_feet = n_feet
        self.ramp = float(ramp)
        self.max_wait = float(max_wait)
        self.touched = np.full(n_feet, math.inf)  # s since each foot first touched; −1: not yet; ∞: from the start
        self.waited = np.zeros(n_feet)             # s since the planned touch-down of a foot not yet touched
        self.share = np.ones(n_feet)
        self.partial = False                       # some foot has λ < 1 (a swinging one too: it may land this tick)

    def reset(self) -> None:
        """Every foot down and loaded (the loop closes on a robot standing on its feet)."""
        self.touched[:] = math.inf
        self.share[:] = 1.0
        self.partial = False

    def update(self, dt: float, planned: Sequence[bool],
               measured: Sequence[bool] | np.ndarray | None) -> np.ndarray:
        """λ per foot this tick, from the plan's contacts and the robot's (None: not measured)."""
        t, share = self.touched, self.share
        partial = False
        for i in range(self.n_feet):  # plain floats: four feet cost less than numpy's per-call overhead
            if not planned[i]:
                t[i], share[i], self.waited[i] = -1.0, 0.0, 0.0
                partial = True
                continue
            if measured is None:
                share[i] = 1.0
                continue
            if t[i] < 0.0:
                if not measured[i] and self.waited[i] < self.max_wait:
                    self.waited[i] += dt
                    share[i] = 0.0
                    partial = True
                    continue
                t[i] = 0.0
            else:
                t[i] += dt
            lam = min(1.0, t[i] / self.ramp) if self.ramp > 0 else 1.0
            share[i] = lam
            partial = partial or lam < 1.0
        self.partial = partial
        return share
