"""Where a worker process runs: the CPUs it may use and the real-time priority of its loop.

A 1 kHz control loop on a shared machine misses ticks when the solve worker, the router, the log
writer and the clients take its CPU at the wrong moment. Linux offers two remedies, both opt-in
(``wbik serve --stream-cpus 1 --solve-cpus 0 --stream-priority 80``):

* CPU affinity (``sched_setaffinity``): the process, every thread it has and every thread it
  starts run only on the given CPUs, set before the worker opens its Zenoh session;
* a real-time policy for the loop's thread alone (``SCHED_FIFO`` at priority 1–99): it runs as
  soon as it wakes, ahead of every normal thread on its CPU. The loop sleeps between ticks, so
  it takes no more CPU than before. It needs CAP_SYS_NICE (root, or ``ulimit -r`` ≥ the
  priority); without it the worker does not start and says why.

Linux only; elsewhere asking for either is an error.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

MAX_PRIORITY = 99


@dataclass(frozen=True)
class Placement:
    cpus: tuple[int, ...] | None = None  # None: wherever the OS schedules it
    priority: int = 0                    # SCHED_FIFO priority of the loop's thread; 0: the normal policy

    def __post_init__(self) -> None:
        if not 0 <= self.priority <= MAX_PRIORITY:
            raise ValueError(f"real-time priority must be 1-{MAX_PRIORITY} (0: off), got {self.priority}")
        if self.cpus is not None and not self.cpus:
            raise ValueError("an empty CPU list")


def available_cpus() -> set[int]:
    """The CPUs this process may run on."""
    if not hasattr(os, "sched_getaffinity"):
        raise ValueError("CPU placement needs Linux (sched_setaffinity)")
    return set(os.sched_getaffinity(0))


def parse_cpus(text: str) -> tuple[int, ...]:
    """``"1"``, ``"0,2"`` or ``"2-3"`` → sorted CPU numbers, each one this process may use."""
    cpus: set[int] = set()
    for item in text.split(","):
        lo, sep, hi = item.strip().partition("-")
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ValueError(f"{text!r} is not a CPU list (e.g. 1, 0,2 or 2-3)") from None
        if first < 0 or last < first:
            raise ValueError(f"{text!r} is not a CPU list (e.g. 1, 0,2 or 2-3)")
        cpus.update(range(first, last + 1))
    have = available_cpus()
    if not cpus <= have:
        raise ValueError(f"CPU {_list(cpus - have)} is not available here (this process may use {_list(have)})")
    return tuple(sorted(cpus))


def pin_process(cpus: tuple[int, ...] | None) -> None:
    """Run this process on ``cpus``: every thread it has (numpy's BLAS threads start at import) and,
    by inheritance, every thread started after."""
    if cpus is None:
        return
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # no /proc: the calling thread, and what it starts
        tids = [0]
    try:
        for tid in tids:
            try:
                os.sched_setaffinity(tid, cpus)
            except ProcessLookupError:  # the thread ended meanwhile
                pass
    except OSError as exc:
        raise RuntimeError(f"cannot run on CPUs {_list(cpus)}: {exc.strerror or exc}") from None


def raise_priority(native_id: int | None, priority: int, what: str) -> None:
    """Give one thread (by its native id) the SCHED_FIFO policy at ``priority`` (0: leave it alone)."""
    if not priority:
        return
    if native_id is None or not hasattr(os, "sched_setscheduler"):
        raise RuntimeError(f"cannot give {what} a real-time priority here (Linux only)")
    try:
        os.sched_setscheduler(native_id, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise RuntimeError(f"cannot give {what} real-time priority {priority}: not permitted "
                           "(it needs root or CAP_SYS_NICE, or `ulimit -r` of at least that priority)") from None
    except OSError as exc:
        raise RuntimeError(f"cannot give {what} real-time priority {priority}: {exc.strerror or exc}") from None


def describe(p: Placement) -> str:
    """``"CPUs 1, SCHED_FIFO 80"`` — what a start line says about a placement ("" for the default)."""
    parts = []
    if p.cpus is not None:
        parts.append(f"CPU{'s' if len(p.cpus) > 1 else ''} {_list(p.cpus)}")
    if p.priority:
        parts.append(f"SCHED_FIFO {p.priority}")
    return ", ".join(parts)


def _list(cpus) -> str:
    return ",".join(str(c) for c in sorted(cpus))
