"""Keeping the CPUs awake while a loop is busy: a CPU wake-up latency request (Linux PM QoS).

Between two ticks of the walking loop, or two solve requests, a CPU has nothing to do and the
kernel puts it into an idle state. Leaving a deep one costs time (on a VM: the hypervisor halts the
virtual CPU and must schedule it again), and the caches come back cold. Measured on this project's
2-core VM: a walking tick that takes 160–250 µs back to back takes 350–460 µs after a sleep of
1.5 ms, and a 1.6 ms ``time.sleep`` overshoots by more than 1 ms in 0.1–2 % of the periods.

Linux lets a process ask that no CPU take longer than N µs to wake up: it writes N (a 32-bit int)
to ``/dev/cpu_dma_latency`` and the request holds for as long as the file stays open (the kernel
takes the smallest request of all holders; the idle governor then picks only the states that wake
faster). With N = 0 the CPUs poll instead of halting: the same tick takes its back-to-back time
and the sleep's overshoot stays under ~0.5 ms. The price is power: a polling CPU is busy for its
package, although the OS counts it idle.

So the service holds the request only while it is busy. :class:`CpuLatency` is touched on every
tick or request and lets the request go ``linger_s`` after the last touch: an idle ``wbik serve``
lets its CPUs sleep. Writing the file needs root (the device is 0600); without that right the
request is not made, the loops run as before, and :func:`unavailable` says why.
"""

from __future__ import annotations

import logging
import os
import struct
import threading
import time

log = logging.getLogger("wbik.server")

PATH = "/dev/cpu_dma_latency"
LINGER_S = 2.0        # the request goes this long after the last touch
MAX_US = 2_000_000    # the kernel's own default: no constraint


def check_limit(limit_us: int) -> int:
    """``limit_us`` if it is a latency the kernel takes (0 to 2,000,000 µs), else ValueError."""
    if not 0 <= limit_us <= MAX_US:
        raise ValueError(f"a CPU wake-up latency must be 0-{MAX_US} us, got {limit_us}")
    return int(limit_us)


def unavailable(path: str = PATH) -> str | None:
    """Why no wake-up latency can be requested here (None: it can)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return f"{path}: {exc.strerror or exc}"
    os.close(fd)
    return None


def current_us(path: str = PATH) -> int:
    """The wake-up latency in force now: the smallest request of all holders (MAX_US: none)."""
    with open(path, "rb") as f:
        return int(struct.unpack("=i", f.read(4))[0])


class CpuLatency:
    """A CPU wake-up latency request of ``limit_us`` µs, held from a :meth:`touch` until ``linger_s``
    without one. Thread-safe; :meth:`close` lets it go for good. If the request cannot be made, the
    reason is logged once and kept in ``failed``, and touching costs nothing from then on."""

    def __init__(self, limit_us: int, *, linger_s: float = LINGER_S, path: str = PATH, name: str = "wbik"):
        self.limit_us = check_limit(limit_us)
        self.linger_s = float(linger_s)
        self.path = path
        self.name = name
        self.failed: str | None = None
        self.holds = 0                    # how many times the request was made
        self._fd: int | None = None
        self._last = 0.0
        self._lock = threading.Lock()
        self._held = threading.Event()    # set while the request holds: the watcher counts down
        self._closed = threading.Event()
        self._watcher: threading.Thread | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def touch(self) -> None:
        """Busy now: make the request if it does not hold; it holds until ``linger_s`` from now."""
        self._last = time.monotonic()
        if self._fd is None and self.failed is None and not self._closed.is_set():
            self._hold()

    def _hold(self) -> None:
        with self._lock:
            if self._fd is not None or self.failed is not None or self._closed.is_set():
                return
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CLOEXEC)
                try:
                    os.write(fd, struct.pack("=i", self.limit_us))
                except OSError:
                    os.close(fd)
                    raise
            except OSError as exc:
                self.failed = f"{self.path}: {exc.strerror or exc}"
                log.warning("%s: cannot keep the CPUs awake (%s): its loop may start late after a sleep",
                            self.name, self.failed)
                return
            self._fd = fd
            self.holds += 1
            if self._watcher is None:
                self._watcher = threading.Thread(target=self._watch, name=f"{self.name}-cpu-latency", daemon=True)
                self._watcher.start()
            self._held.set()

    def _watch(self) -> None:
        # Started by the first touch, often from a loop's real-time thread, whose policy a new thread
        # inherits: this one only counts down, at the normal policy.
        if hasattr(os, "sched_setscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        while not self._closed.is_set():
            self._held.wait()
            while self._fd is not None and not self._closed.is_set():
                left = self._last + self.linger_s - time.monotonic()
                if left <= 0:
                    with self._lock:
                        if self._last + self.linger_s <= time.monotonic():  # no touch meanwhile
                            self._release()
                    break
                self._closed.wait(left)

    def _release(self) -> None:
        fd, self._fd = self._fd, None
        self._held.clear()
        if fd is not None:
            os.close(fd)

    def release(self) -> None:
        """Let the request go now (a later touch makes it again)."""
        with self._lock:
            self._release()

    def close(self) -> None:
        """Let the request go for good."""
        self._closed.set()
        self._held.set()  # wake the watcher: it returns
        self.release()
        if self._watcher is not None and self._watcher is not threading.current_thread():
            self._watcher.join(timeout=1.0)
