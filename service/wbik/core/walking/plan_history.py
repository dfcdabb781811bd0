"""What the gait schedule was at each recent tick: the plan at a measurement's own instant.

A measurement is fused at its own instant, ``age`` seconds before the tick that receives it (its
latency: the network, the robot's driver, the loop's period). The estimator weighs each foot's
kinematics by whether the plan has it down and how far into its stance it is; taken from the plan
at the tick, a foot that touched down or lifted off in the last ``age`` seconds is judged by the
wrong phase — the filter anchors on a foot the measurement still shows in the air, or lets go of
one it still shows loaded (measured: tests/test_late_measurements.py). :class:`PlanHistory` keeps
the schedule of the last ``span`` seconds, tick by tick, so the estimator gets the plan of the
measurement's instant.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from .gait import Gait


@dataclass(frozen=True)
class PlannedContacts:
    """The gait schedule at controller time ``time``: the gait, each leg's phase, the planned contacts."""

    time: float
    gait: Gait
    leg_phases: tuple[float, ...]
    contacts: tuple[bool, ...]


class PlanHistory:
    """The schedule of the last ``span`` seconds (at most ``max_entries`` ticks), newest last."""

    def __init__(self, span: float = 0.25, max_entries: int = 1024):
        if not span > 0:
            raise ValueError(f"a plan history spans a positive time, got {span!r}")
        self.span = float(span)
        self._entries: deque[PlannedContacts] = deque(maxlen=max_entries)

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        self._entries.clear()

    def record(self, time: float, gait: Gait, leg_phases: Sequence[float], contacts: Sequence[bool]) -> None:
        """The schedule at ``time`` (non-decreasing from one call to the next); older than ``span`` is let go."""
        e = self._entries
        if e and time < e[-1].time:
            raise ValueError(f"plan history goes forward: {time!r} after {e[-1].time!r}")
        e.append(PlannedContacts(float(time), gait, tuple(float(p) for p in leg_phases),
                                 tuple(bool(c) for c in contacts)))
        while e[0].time < time - self.span:
            e.popleft()

    def at(self, time: float) -> PlannedContacts | None:
        """The recorded schedule nearest to ``time`` (the oldest kept when it is older; None: nothing recorded)."""
        best = None
        for entry in reversed(self._entries):
            if best is not None and abs(entry.time - time) > abs(best.time - time):
                break  # the entries are in time order: from here on they only get further
            best = entry
        return best
