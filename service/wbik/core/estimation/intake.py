"""Measurements as a network delivers them: in order or not, repeated, dropped, late, on the robot's clock.

A robot's measurements reach the controller through a driver and a network. :class:`MeasurementIntake`
keeps the newest one and says what each arrival was:

* **new**: its time (``Measurement.time``, the robot's clock) is later than the newest one's — it
  becomes the newest;
* **repeat**: the same time as the newest (a driver that sent its last state again) — ignored;
* **old**: earlier than the newest (overtaken on the way) — ignored, the estimate never goes back;
* **gaps**: sequence numbers skipped between two new ones (measurements lost on the way) are counted.

Sequence 0 means "not numbered" (no gap counting). A measurement without a time (NaN: the robot
did not stamp it) is taken at its arrival time instead (``stamped`` False): its latency is then not
compensated.

**The robot's clock.** The robot's clock and the controller's (``received``, any monotonic clock in
seconds) have different origins and no synchronisation. The offset is estimated as the smallest
``received − time`` over the last ``window`` seconds: the measurement that came fastest. The age of
a measurement at controller time ``now`` is then ``now − (time + offset) + latency_floor``: its
delay beyond the fastest one's, plus a floor the controller cannot observe (the transport's minimum
latency; 0 by default). A clock that drifts against the controller's by less than window·1e-3 s/s is
followed (the minimum is taken over a sliding window); a robot clock that jumps back is a restart:
the intake starts again. A robot clock that stops or jumps ahead against the controller's (a paused
simulator) makes every measurement look late: when each new one for ``shift_confirm`` seconds is more
than ``shift_threshold`` later than the fastest, the clock is taken to have moved and the offset
starts again from them (``counts.clock_shifts``). A latency that grows by more than the threshold for
good is therefore taken for a clock shift: without synchronised clocks the two cannot be told apart.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

from ..measurement import Measurement


@dataclass
class IntakeCounts:
    received: int = 0      # measurements offered
    new: int = 0           # accepted as the newest
    repeated: int = 0      # the same time as the newest: ignored
    out_of_order: int = 0  # older than the newest: ignored
    gaps: int = 0          # sequence numbers never received (lost on the way)
    restarts: int = 0      # the robot's clock went back by more than RESTART_S: started again
    clock_shifts: int = 0  # the robot's clock stood still or jumped ahead: its offset estimated again


RESTART_S = 1.0  # a measurement this much older than the newest: the robot (or its clock) restarted


class MeasurementIntake:
    """The newest measurement, the arrivals' counts and the robot's clock (see the module docstring)."""

    def __init__(self, window: float = 2.0, latency_floor: float = 0.0, shift_threshold: float = 0.1,
                 shift_confirm: float = 0.05):
        if not (math.isfinite(window) and window > 0):
            raise ValueError(f"clock window must be positive, got {window!r}")
        if not (math.isfinite(latency_floor) and latency_floor >= 0):
            raise ValueError(f"latency floor must be >= 0, got {latency_floor!r}")
        self.window, self.latency_floor = float(window), float(latency_floor)
        self.shift_threshold, self.shift_confirm = float(shift_threshold), float(shift_confirm)
        self._late_since = math.nan  # arrival of the first of the new ones all later than the threshold
        self.counts = IntakeCounts()
        self.latest: Measurement | None = None
        self.latest_sequence = 0
        self.latest_received = math.nan
        self.stamped = True
        self._offsets: deque[tuple[float, float]] = deque()  # (received, received − time), increasing offsets

    def offer(self, m: Measurement, sequence: int, received: float) -> str:
        """Take one arrival (``received`` on the controller's clock); returns "new", "repeat" or "old".
        A new measurement without a time is kept with its arrival time (:attr:`latest`)."""
        c = self.counts
        c.received += 1
        last = self.latest
        if math.isnan(m.time):  # not stamped: its arrival is its time
            self.stamped = False
            m = replace(m, time=received)
        if not math.isfinite(m.time):
            raise ValueError(f"measurement time must be finite, got {m.time!r}")
        if last is not None:
            if m.time < last.time - RESTART_S:
                c.restarts += 1
                self._offsets.clear()
            elif m.time == last.time:
                c.repeated += 1
                return "repeat"
            elif m.time < last.time:
                c.out_of_order += 1
                return "old"
            elif sequence and self.latest_sequence and sequence > self.latest_sequence + 1:
                c.gaps += sequence - self.latest_sequence - 1
        c.new += 1
        self.latest, self.latest_sequence, self.latest_received = m, sequence, received
        offset = received - m.time
        if self._offsets and offset - self._offsets[0][1] > self.shift_threshold:
            if math.isnan(self._late_since):
                self._late_since = received
            elif received - self._late_since >= self.shift_confirm:
                c.clock_shifts += 1
                self._offsets.clear()
                self._late_since = math.nan
        else:
            self._late_since = math.nan
        self._track(received, offset)
        return "new"

    def _track(self, received: float, offset: float) -> None:
        q = self._offsets
        while q and q[-1][1] >= offset:  # a smaller offset makes the larger ones before it useless
            q.pop()
        q.append((received, offset))
        while q[0][0] < received - self.window:
            q.popleft()

    @property
    def offset(self) -> float:
        """Controller clock − robot clock, of the fastest measurement in the window (NaN before any)."""
        return self._offsets[0][1] if self._offsets else math.nan

    def age(self, now: float) -> float:
        """Seconds from the newest measurement's instant to ``now`` (controller clock); inf before any."""
        if self.latest is None:
            return math.inf
        return max(0.0, now - (self.latest.time + self.offset)) + self.latency_floor

    def latency(self) -> float:
        """The newest measurement's delay beyond the fastest one's in the window, plus the floor."""
        if self.latest is None:
            return math.nan
        return max(0.0, self.latest_received - (self.latest.time + self.offset)) + self.latency_floor
