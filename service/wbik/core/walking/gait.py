"""Gaits and the gait scheduler: which feet swing when.

A gait is a stride duration T, a duty factor β (the fraction of the stride a foot is on the
ground) and a phase offset oᵢ per leg. With the stride phase θ (θ̇ = 1/T, not wrapped), leg i is in
its n-th cycle at n = ⌊θ − oᵢ⌋ with local phase φᵢ = θ − oᵢ − n ∈ [0, 1): stance for φᵢ < β, swing
for φᵢ ≥ β. A swing therefore lasts (1 − β)·T and a stance β·T.

The scheduler keeps a per-leg state so that transitions are smooth: a swing, once started, runs
its own clock to touch-down whatever happens to the gait; a change of gait (or a stop) is pending
until every foot is on the ground — swinging feet finish their step, standing feet do not lift —
and then the new gait starts at θ = 0. A change of stride duration within the same pattern applies
at once (θ is kept, running swings keep their clocks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Gait:
    """A periodic foot pattern; ``offsets`` follow the robot's feet order (FL, FR, RL, RR for the Go1).

    ``envelope`` is what the gait can follow: the largest ground speed of a hip (forward, sideways;
    base velocity plus the yaw rate's share at that hip) at the gait's own stride, measured in
    physics on two Go1 models (:func:`command_scale`); None: not measured, only the base limits apply.
    """

    name: str
    period: float                 # stride duration T (s)
    duty: float                   # duty factor β: stance fraction of the stride
    offsets: tuple[float, ...]    # phase offset oᵢ of each leg, in [0, 1)
    envelope: tuple[float, float] | None = None  # max hip ground speed (forward, sideways), m/s

    def __post_init__(self) -> None:
        if not (self.period > 0 and math.isfinite(self.period)):
            raise ValueError(f"gait period must be positive, got {self.period!r}")
        if not 0.0 < self.duty <= 1.0:
            raise ValueError(f"duty factor must be in (0, 1], got {self.duty!r}")

    @property
    def swing_duration(self) -> float:
        return (1.0 - self.duty) * self.period

    @property
    def stance_duration(self) -> float:
        return self.duty * self.period

    @property
    def is_stand(self) -> bool:
        return self.duty >= 1.0

    def leg_phase(self, theta: float, leg: int) -> tuple[int, float]:
        """(cycle n, local phase φ) of ``leg`` at stride phase θ."""
        x = theta - self.offsets[leg]
        n = math.floor(x)
        return n, x - n


# Four-legged patterns, legs in the order FL, FR, RL, RR. ``stand`` (every foot down) serves any
# number of legs: a biped stands and balances, it does not walk with these patterns.
GAITS: dict[str, Gait] = {
    "stand": Gait("stand", 1.0, 1.0, (0.0, 0.0, 0.0, 0.0)),
    "trot": Gait("trot", 0.5, 0.5, (0.0, 0.5, 0.5, 0.0), (1.0, 0.35)),  # diagonal pairs
    "pace": Gait("pace", 0.5, 0.5, (0.0, 0.5, 0.0, 0.5)),      # lateral pairs
    "bound": Gait("bound", 0.4, 0.5, (0.0, 0.0, 0.5, 0.5)),    # front pair, rear pair
    "walk": Gait("walk", 0.8, 0.75, (0.0, 0.5, 0.75, 0.25), (0.4, 0.3)),  # one foot at a time: FL, RR, FR, RL
}


def command_scale(gait: Gait, vx: float, vy: float, wz: float, hips: Sequence[tuple[float, float]]) -> float:
    """The factor s ∈ (0, 1] that brings the command (vx, vy, ωz) (heading frame) inside the gait's
    envelope: every hip at (x, y) from the base moves over the ground at u = (vx − ωz·y, vy + ωz·x),
    and (uₓ/Vₓ)² + (u_y/V_y)² ≤ 1 must hold for the envelope (Vₓ, V_y), scaled by the gait's own stance
    over this one's (a longer stance steps further at the same speed). The whole command is scaled,
    so its direction and its turning share stay. 1 for a gait without an envelope."""
    if gait.envelope is None or gait.is_stand:
        return 1.0
    own = GAITS.get(gait.name)
    stretch = own.stance_duration / gait.stance_duration if own is not None else 1.0
    vmax_x, vmax_y = gait.envelope[0] * stretch, gait.envelope[1] * stretch
    worst = 0.0
    for x, y in hips:
        ux, uy = (vx - wz * y) / vmax_x, (vy + wz * x) / vmax_y
        worst = max(worst, ux * ux + uy * uy)
    return 1.0 if worst <= 1.0 else 1.0 / math.sqrt(worst)


def gait_named(name: str, period: float | None = None, duty: float | None = None) -> Gait:
    try:
        g = GAITS[name]
    except KeyError:
        raise ValueError(f"unknown gait {name!r}: use one of {sorted(GAITS)}") from None
    if period is not None or duty is not None:
        g = replace(g, period=period if period is not None else g.period, duty=duty if duty is not None else g.duty)
    return g


@dataclass
class LegState:
    contact: bool = True
    swing_start: float = 0.0      # scheduler time at lift-off
    swing_duration: float = 0.0
    last_cycle: float = -math.inf  # cycle index of the last swing started (no double swing per cycle)

    def swing_progress(self, t: float) -> float:
        """s ∈ [0, 1] through the current swing (1.0 when in stance)."""
        if self.contact or self.swing_duration <= 0:
            return 1.0
        return min(max((t - self.swing_start) / self.swing_duration, 0.0), 1.0)


@dataclass
class GaitEvents:
    lift_off: list[int]
    touch_down: list[int]
    switched: bool = False


class GaitScheduler:
    """Advances the stride phase and each leg's contact state; see the module docstring."""

    # A swing shorter than this share of the gait's nominal swing is skipped (no flick of a foot).
    MIN_SWING_SHARE = 0.5

    def __init__(self, n_legs: int = 4, gait: Gait | str = "stand"):
        self.n_legs = n_legs
        self.gait = self._check(gait_named(gait) if isinstance(gait, str) else gait)
        self.theta = 0.0
        self.time = 0.0
        self.pending: Gait | None = None
        self.legs = [LegState() for _ in range(n_legs)]

    def _check(self, g: Gait) -> Gait:
        """``g`` for this many legs: ``stand`` fits any number; a walking pattern must match."""
        if g.is_stand and len(g.offsets) != self.n_legs:
            return replace(g, offsets=(0.0,) * self.n_legs)
        if len(g.offsets) != self.n_legs:
            raise ValueError(f"gait {g.name!r} is a pattern for {len(g.offsets)} legs; this robot "
                             f"has {self.n_legs} feet")
        return g

    @property
    def contacts(self) -> list[bool]:
        return [leg.contact for leg in self.legs]

    @property
    def all_down(self) -> bool:
        return all(leg.contact for leg in self.legs)

    @property
    def target_gait(self) -> Gait:
        """The gait that is running or about to run once every foot is down."""
        return self.pending or self.gait

    def request(self, gait: Gait | str) -> None:
        """Switch to ``gait``: now if only the stride duration changes, else once all feet are down."""
        g = self._check(gait_named(gait) if isinstance(gait, str) else gait)
        if g == self.gait:
            self.pending = None
        elif g.name == self.gait.name and g.offsets == self.gait.offsets and g.duty == self.gait.duty:
            self.gait, self.pending = g, None
        else:
            self.pending = g

    def put_down(self) -> None:
        """Every foot down and standing, now (the robot's state is not the plan's: the loop closes on it)."""
        self.gait, self.pending, self.theta = self._check(gait_named("stand")), None, 0.0
        for leg in self.legs:
            leg.contact, leg.last_cycle = True, -math.inf

    def swing_progress(self, leg: int) -> float:
        return self.legs[leg].swing_progress(self.time)

    def leg_phases(self) -> list[float]:
        """Local phase φᵢ of each leg in the running gait (0 for standing)."""
        if self.gait.is_stand:
            return [0.0] * self.n_legs
        return [self.gait.leg_phase(self.theta, i)[1] for i in range(self.n_legs)]

    def step(self, dt: float) -> GaitEvents:
        self.time += dt
        events = GaitEvents([], [])
        for i, leg in enumerate(self.legs):
            if not leg.contact and self.time - leg.swing_start >= leg.swing_duration - 1e-12:
                leg.contact = True
                events.touch_down.append(i)
        if self.pending is not None:
            if not self.all_down:
                return events  # draining: no new swing until every foot is down
            self.gait, self.pending = self.pending, None
            self.theta = 0.0
            for leg in self.legs:
                leg.last_cycle = -math.inf
            events.switched = True
        else:
            self.theta += dt / self.gait.period
        g = self.gait
        if g.is_stand:
            return events
        for i, leg in enumerate(self.legs):
            if not leg.contact:
                continue
            n, phi = g.leg_phase(self.theta, i)
            if phi >= g.duty and n > leg.last_cycle:
                leg.last_cycle = n
                remaining = (1.0 - phi) * g.period
                if remaining < self.MIN_SWING_SHARE * g.swing_duration:
                    continue
                leg.contact = False
                leg.swing_start = self.time
                leg.swing_duration = remaining
                events.lift_off.append(i)
        return events
