"""A biped's step timing: which foot stands, which swings, and when.

Phases, each with its own clock:

- ``stand``: both feet down, the weight between them, until a walk is requested;
- ``start``: double support of ``start`` seconds, the weight moving onto the first stance foot;
- ``single``: single support of ``single_support`` seconds on the stance foot, the other swinging
  (a lift-off at its start, a touch-down at its end);
- ``double``: double support of ``double_support`` seconds, the weight moving onto the foot that
  just landed, which stands in the next ``single`` while the other swings;
- ``stop``: double support of ``stop`` seconds, the weight moving back between the feet, then ``stand``.

A stop requested while walking takes effect at the next touch-down (the step in progress is
finished, then the robot stops in double support); a walk requested while stopping waits for
``stand``. For the estimator the walk is a two-legged periodic gait of period 2T (T = T_ss + T_ds)
in which each foot stands T_ss + 2·T_ds from its touch-down (duty (T_ss + 2T_ds) / 2T): a foot's
local phase is the time since its last touch-down over 2T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .footsteps import LEFT, RIGHT
from .gait import Gait


@dataclass
class BipedTiming:
    single_support: float = 0.4   # s
    double_support: float = 0.1   # s
    start: float = 0.6            # s, the opening double support
    stop: float = 0.6             # s, the closing double support

    def validate(self) -> None:
        for name in ("single_support", "double_support", "start", "stop"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"step timing {name} must be positive, got {v!r}")

    @property
    def step(self) -> float:
        """T: from one touch-down to the next."""
        return self.single_support + self.double_support


@dataclass
class BipedEvents:
    lift_off: int | None = None     # side that lifted off this tick
    touch_down: int | None = None   # side that landed this tick
    entered: str = ""               # the phase entered this tick ("" when none)


class _Pending:
    """What the stream shows as the pending gait: a stop (``stand``) or a walk waiting its turn."""

    def __init__(self, name: str):
        self.name = name


class BipedScheduler:
    """The phase machine of the module docstring; sides are LEFT / RIGHT."""

    def __init__(self, timing: BipedTiming | None = None):
        self.timing = t = timing or BipedTiming()
        t.validate()
        self.phase = "stand"
        self.previous = "stand"        # the phase before this one
        self.t = 0.0                   # time in the phase
        self.time = 0.0                # scheduler time
        self.support = LEFT            # single: the stance foot; start/double: the foot taking the weight
        self.first = LEFT              # the side that opens the walk (start phase)
        self._stop = False
        self._walk: int | None = None  # a walk requested (its first swing side) while stopping
        self.touchdown_time = [0.0, 0.0]
        self.walk_gait = Gait("walk", 2.0 * t.step, (t.single_support + 2.0 * t.double_support) / (2.0 * t.step),
                              (0.0, 0.5))
        self.stand_gait = Gait("stand", 1.0, 1.0, (0.0, 0.0))

    # -- requests --------------------------------------------------------------------------------
    def request_walk(self, first_side: int) -> None:
        """Walk: from ``stand`` the start phase opens with ``first_side`` swinging first; cancels a pending stop."""
        self._stop = False
        if self.phase == "stand":
            self._enter("start")
            self.first = first_side
            self.support = RIGHT if first_side == LEFT else LEFT
        elif self.phase == "stop":
            self._walk = first_side

    def request_stop(self) -> None:
        self._walk = None
        if self.phase == "start":
            self._enter("stop")       # nothing lifted yet: the weight goes back between the feet
        elif self.phase in ("single", "double"):
            self._stop = True

    @property
    def stopping(self) -> bool:
        """A stop is pending (it takes effect at the next touch-down)."""
        return self._stop

    @property
    def walking(self) -> bool:
        return self.phase in ("start", "single", "double")

    @property
    def pending(self) -> _Pending | None:
        if self._stop:
            return _Pending("stand")
        if self._walk is not None:
            return _Pending("walk")
        return None

    @property
    def swing(self) -> int | None:
        """The side in the air (single support only)."""
        return (1 - self.support) if self.phase == "single" else None

    def duration(self, phase: str | None = None) -> float:
        t = self.timing
        return {"stand": math.inf, "start": t.start, "single": t.single_support,
                "double": t.double_support, "stop": t.stop}[phase or self.phase]

    @property
    def remaining(self) -> float:
        return max(self.duration() - self.t, 0.0)

    # -- the clock -------------------------------------------------------------------------------
    def _enter(self, phase: str) -> None:
        self.previous, self.phase, self.t = self.phase, phase, 0.0

    def step(self, dt: float) -> BipedEvents:
        """Advance by ``dt``; at most one phase change per tick (a tick is far shorter than a phase)."""
        ev = BipedEvents()
        self.time += dt
        self.t += dt
        if self.t < self.duration() - 1e-9:
            return ev
        over = self.t - self.duration()
        if self.phase == "start":
            self._enter("single")
            ev.lift_off = self.swing
            # as if walking already: the swing foot at the start of its swing, the stance foot T_ds after its touch-down
            now = self.time - over
            self.touchdown_time[1 - self.support] = now - self.walk_gait.duty * self.walk_gait.period
            self.touchdown_time[self.support] = now - self.timing.double_support
        elif self.phase == "single":
            landed = 1 - self.support
            ev.touch_down = landed
            self.touchdown_time[landed] = self.time - over
            self.support = landed
            self._enter("stop" if self._stop else "double")
            self._stop = False
        elif self.phase == "double":
            self._enter("single")
            ev.lift_off = self.swing
        elif self.phase == "stop":
            self._enter("stand")
            if self._walk is not None:
                side, self._walk = self._walk, None
                self.request_walk(side)
        self.t = over if self.phase != "stand" else 0.0
        ev.entered = self.phase
        return ev

    # -- what the estimator and the state report -------------------------------------------------
    @property
    def gait(self) -> Gait:
        return self.walk_gait if self.phase in ("single", "double") else self.stand_gait

    @property
    def contacts(self) -> list[bool]:
        """Per side (LEFT, RIGHT): planned contact."""
        sw = self.swing
        return [sw != LEFT, sw != RIGHT]

    def leg_phases(self) -> list[float]:
        """Per side: time since its last touch-down over the walk's period 2T (0 when not walking)."""
        if self.gait is self.stand_gait:
            return [0.0, 0.0]
        period = self.walk_gait.period
        return [((self.time - td) / period) % 1.0 for td in self.touchdown_time]

    def swing_progress(self, side: int) -> float:
        if self.swing != side:
            return 1.0
        return min(self.t / self.timing.single_support, 1.0)
