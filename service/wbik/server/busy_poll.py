"""Spin, then sleep: take the next item of a Zenoh handler with a bounded busy-poll first.

On a virtual machine a CPU that has nothing to run for more than ~200 µs is halted by the
hypervisor; waking it (an inter-processor interrupt through the host) and refilling its caches
afterwards cost more than a whole solve. Measured here on the Go1 stance problem: 254 µs back to
back, 650 µs after a 300 µs sleep, and round trips ~100 µs slower once the other end's CPU has
slept. A thread that expects its next item soon (the solve worker between requests; a client
waiting for its reply) therefore polls the channel for a short window before it blocks, and
stays on a CPU that is awake and warm.

The poll yields the CPU and the GIL at every turn (``os.sched_yield``), so other threads of the
process (the log writer, the stream loop) run as soon as they are ready; what it costs is the
window's CPU time when nothing comes. At most one thread per process polls at a time: with many
services in one process (a fleet) or many client threads, the others wait at once, so the
process never spends more than one CPU polling and its threads do not fight over the GIL.
"""

from __future__ import annotations

import os
import threading
import time

_POLLER = threading.Lock()  # held by the one thread of this process that is polling


def receive(handler, window_s: float):
    """The next item of ``handler``: polled with ``try_recv`` for ``window_s`` seconds (if no
    other thread of the process is polling), then waited for with ``recv``. Raises what they
    raise once the channel is closed and empty (``zenoh.ZError``)."""
    if window_s > 0 and _POLLER.acquire(blocking=False):
        try:
            clock, try_recv, give_way = time.perf_counter, handler.try_recv, os.sched_yield
            t_end = clock() + window_s
            while True:
                item = try_recv()
                if item is not None:
                    return item
                if clock() >= t_end:
                    break
                give_way()
        finally:
            _POLLER.release()
    return handler.recv()
