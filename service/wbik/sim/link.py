"""A robot's measurement link as networks and drivers make it: late, jittered, repeated, dropped, slower.

:class:`LinkOptions` describes what happens to each measurement between the robot's sensors and the
controller; :class:`MeasurementLink` applies it, seeded, so a run is the same run after run:

* ``rate``: the robot measures this many times a second (≤ the simulator's tick rate; None: every
  tick). A tick between two measurements sends nothing;
* ``drop``: this share of the measurements never arrives;
* ``repeat``: this share is replaced by the previous measurement sent again (same stamp, same
  sequence: a driver that republishes its last state when the new one is not ready);
* ``latency`` ± ``jitter``: each one arrives ``latency + jitter·u`` seconds after it was taken, u
  uniform in [−1, 1] (never before it was taken), so with a jitter above the period measurements
  overtake one another.

``wbik sim`` applies it in real time (a thread delivers each measurement at its due time);
:class:`~wbik.sim.lockstep.Lockstep` applies it in simulated time, deterministically.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


@dataclass(frozen=True)
class LinkOptions:
    latency: float = 0.0        # s
    jitter: float = 0.0         # s: the latency varies uniformly by ± this
    repeat: float = 0.0         # share of the measurements sent as the previous one again
    drop: float = 0.0           # share lost
    rate: float | None = None   # measurements per second (None: one per simulator tick)
    seed: int = 0

    def validate(self) -> None:
        for name in ("latency", "jitter"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"link {name} must be in [0, 1] s, got {v!r}")
        for name in ("repeat", "drop"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise ValueError(f"link {name} share must be in [0, 1), got {v!r}")
        if self.rate is not None and not (math.isfinite(self.rate) and 1.0 <= self.rate <= 5000.0):
            raise ValueError(f"measurement rate must be in [1, 5000] Hz, got {self.rate!r}")

    @property
    def degraded(self) -> bool:
        return bool(self.latency or self.jitter or self.repeat or self.drop or self.rate)

    def describe(self) -> str:
        parts = []
        if self.rate:
            parts.append(f"{self.rate:g} Hz")
        if self.latency or self.jitter:
            parts.append(f"latency {1e3 * self.latency:g} ± {1e3 * self.jitter:g} ms")
        if self.repeat:
            parts.append(f"{100 * self.repeat:g} % repeated")
        if self.drop:
            parts.append(f"{100 * self.drop:g} % dropped")
        return ", ".join(parts) or "ideal"


@dataclass
class LinkCounts:
    measured: int = 0     # measurements taken
    sent: int = 0         # scheduled for delivery (new or repeated)
    repeated: int = 0
    dropped: int = 0


class MeasurementLink(Generic[T]):
    """Schedules items (measurements, or their encoded bytes) for delivery; see the module docstring."""

    def __init__(self, options: LinkOptions | None = None):
        self.options = o = options or LinkOptions()
        o.validate()
        self.counts = LinkCounts()
        self._rng = np.random.default_rng(o.seed)
        self._due: list[tuple[float, int, T]] = []   # (arrival time, order, item): a heap
        self._order = 0
        self._last: T | None = None
        self._next_measure = -math.inf

    def wants(self, t: float) -> bool:
        """Whether the robot measures at time ``t`` (its rate; True every call without one)."""
        rate = self.options.rate
        if rate is None:
            return True
        if t + 1e-9 < self._next_measure:
            return False
        self._next_measure = (self._next_measure + 1.0 / rate) if math.isfinite(self._next_measure) else t + 1.0 / rate
        if self._next_measure < t:  # fell behind (a stall): measure from now on
            self._next_measure = t + 1.0 / rate
        return True

    def send(self, item: T, t: float) -> None:
        """The robot took ``item`` at time ``t``: it is dropped, replaced by the previous one, or scheduled."""
        o, c, rng = self.options, self.counts, self._rng
        c.measured += 1
        u_drop, u_repeat, u_delay = rng.random(3)
        previous, self._last = self._last, item
        if u_drop < o.drop:
            c.dropped += 1
            return
        if previous is not None and u_repeat < o.repeat:
            item = previous
            self._last = previous  # a driver that sends its last state again keeps sending that one
            c.repeated += 1
        delay = max(0.0, o.latency + o.jitter * (2.0 * u_delay - 1.0))
        c.sent += 1
        self._order += 1
        heapq.heappush(self._due, (t + delay, self._order, item))

    def due(self, t: float) -> list[T]:
        """The items that have arrived by time ``t``, in order of arrival."""
        out = []
        while self._due and self._due[0][0] <= t + 1e-12:
            out.append(heapq.heappop(self._due)[2])
        return out

    def next_due(self) -> float:
        """When the next item arrives (inf: none in flight)."""
        return self._due[0][0] if self._due else math.inf
