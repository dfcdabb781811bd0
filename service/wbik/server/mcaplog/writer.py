"""The MCAP writer: a tap beside the request path that never blocks it.

:meth:`McapLog.log` only enqueues ``(topic, class, bytes, times)`` — the bytes already serialised
for the wire — into a bounded queue; when the queue is full the message is *dropped and counted*
(``stats.dropped``), never waited for. One writer thread owns the file:

* it registers each channel with the protobuf schema of its class (a FileDescriptorSet, so every log
  is self-describing) and writes messages into zstd chunks;
* every ``flush_interval`` seconds it closes the open chunk and hands it to the OS, so a process
  killed with SIGKILL loses the last ``flush_interval`` of messages, plus what still waited in the
  queue (up to ``POLL_S``, more if the writer had fallen behind; the page cache outlives the
  process; a power cut is another matter, see ``fsync``);
* it rotates to a new file when the current one reaches ``max_bytes`` or has been open for
  ``max_duration`` seconds: ``NAME.mcap``, ``NAME.001.mcap``, ``NAME.002.mcap``, …; *latched*
  messages (the robot description) are repeated at the start of every file;
* it warns at most once per ``warn_interval`` when messages were dropped, and writes the counts into
  every file's metadata record ``wbik.log`` (``written``, ``dropped``, …) when it finishes it;
* it holds an exclusive ``flock`` on the file it writes, so recovery in another process can tell a
  live log from one left behind by a crash (the kernel releases the lock when the process dies).

Observers (e.g. the Foxglove visual channels) see every written message on the writer thread and
must return at once (hand the work to their own thread).
"""

from __future__ import annotations

import collections
import datetime as _dt
import fcntl
import logging
import math
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from .ros2 import RosSchema

log = logging.getLogger("wbik.log")

_STOP = object()
_LATCH = object()
YIELD_S = 0.0005  # longest stretch the writer thread holds the GIL while draining a burst

# How often an idle consumer (a writer thread, the writer process's sender, the visual channels)
# looks for new messages: no wake-up per message. Each look takes the GIL, and a look that falls in
# the middle of a solve holds the solve up; fewer looks take bigger batches. One-off A/B,
# interleaved, back-to-back Go1 solves, round-trip p50 with the writer process: 937 µs at 2 ms,
# 903 µs at 10 ms, 879 µs at 20 ms, 875 µs at 50 ms, 833 µs with the log off. Waking the consumer
# after each reply instead was tried and gave the gain back (920 against 876 µs). The price: a
# service killed by SIGKILL also loses what waited in its queue (this long of messages, more if the
# consumer had fallen behind), and close() takes up to this long more.
POLL_S = 0.02
# A consumer that has found nothing for this long stops polling and sleeps until the next put wakes
# it (one Event.set, paid by that put only): an idle service costs no polling at all, and a busy
# one polls as above.
IDLE_AFTER_S = 0.2


class PolledQueue:
    """A bounded FIFO whose producer does not wake the consumer on every put.

    ``queue.Queue`` signals a condition variable on every put: one futex wake-up and a thread
    switch per logged message, which on a 2-core machine is paid by the request path. Here a put is
    a deque append under an uncontended lock, and the consumer looks again every ``POLL_S`` while
    messages come (it drains bursts without sleeping). After ``IDLE_AFTER_S`` without any it stops
    looking and sleeps until a put wakes it (that one put pays a wake-up), so an idle consumer
    costs nothing. Same interface as the parts of ``queue.Queue`` the writer uses: put_nowait /
    put / get(timeout) / task_done / join.
    """

    def __init__(self, maxsize: int):
        self.maxsize = maxsize
        self._items: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self._unfinished = 0
        self._wake = threading.Event()
        self._sleeping = False  # the consumer waits on _wake: the next put sets it

    def put_nowait(self, item) -> None:
        with self._lock:
            if len(self._items) >= self.maxsize:
                raise queue.Full
            self._items.append(item)
            self._unfinished += 1
        if self._sleeping:
            self._wake.set()

    def put(self, item) -> None:  # never blocks: control items (latch, stop) are always accepted
        with self._lock:
            self._items.append(item)
            self._unfinished += 1
        if self._sleeping:
            self._wake.set()

    def get(self, timeout: float | None = None):
        deadline = None if timeout is None else time.monotonic() + timeout
        empty_since = None
        while True:
            try:
                return self._items.popleft()
            except IndexError:
                now = time.monotonic()
                left = POLL_S if deadline is None else deadline - now
                if left <= 0:
                    raise queue.Empty from None
                if empty_since is None:
                    empty_since = now
                if now - empty_since < IDLE_AFTER_S:
                    time.sleep(min(POLL_S, left))
                    continue
                self._wake.clear()
                self._sleeping = True
                try:
                    if not self._items:  # a put between the last look and the flag is not missed
                        self._wake.wait(None if deadline is None else left)
                finally:
                    self._sleeping = False

    def task_done(self) -> None:
        with self._lock:
            self._unfinished -= 1

    def join(self) -> None:
        while self._unfinished > 0:
            time.sleep(0.001)  # close() waits here: no need to wait a whole poll

    def qsize(self) -> int:
        return len(self._items)


def default_log_path(directory: str | Path = "logs", now: _dt.datetime | None = None) -> Path:
    """``logs/<UTC start time>.mcap``, e.g. ``logs/20261214T150102.123Z.mcap``."""
    now = now or _dt.datetime.now(_dt.UTC)
    return Path(directory) / (now.strftime("%Y%m%dT%H%M%S.") + f"{now.microsecond // 1000:03d}Z.mcap")


def rotated_path(first: Path, index: int) -> Path:
    """File ``index`` of a rotating log: ``NAME.mcap`` for 0, then ``NAME.001.mcap``, ``NAME.002.mcap``…"""
    first = Path(first)
    if index == 0:
        return first
    stem = first.name[:-5] if first.name.endswith(".mcap") else first.name
    return first.with_name(f"{stem}.{index:03d}.mcap")


class Observer(Protocol):
    def __call__(self, topic: str, message_class: Any, data: bytes, log_time_ns: int) -> None: ...


@dataclass
class LogStats:
    path: Path                                   # the file being written (the last one after close)
    paths: list[Path] = field(default_factory=list)  # every file of this log, in order
    written: int = 0                             # messages written, over all files
    dropped: int = 0                             # messages refused because the queue was full (or the log closed)
    rotations: int = 0


def check_options(*, flush_interval: float = 0.1, max_bytes: int | None = None, max_duration: float | None = None,
                  **_: Any) -> None:
    """ValueError for writer options :class:`McapLog` refuses; the writer process's parent calls it
    before the process starts, so that a bad option fails there, in one line, not in the child."""
    if not (flush_interval > 0 and math.isfinite(flush_interval)):
        raise ValueError(f"flush_interval must be positive, got {flush_interval}")
    if max_bytes is not None and max_bytes <= 0:
        raise ValueError(f"max_bytes must be positive, got {max_bytes}")
    if max_duration is not None and not (max_duration > 0 and math.isfinite(max_duration)):
        raise ValueError(f"max_duration must be positive, got {max_duration}")


class QueuedTap:
    """What every log front end shares: ``log()`` appends to a bounded :class:`PolledQueue` and
    counts a drop instead of waiting when it is full or the log no longer accepts messages."""

    _queue: PolledQueue
    _drop_lock: threading.Lock
    stats: LogStats

    def _accepting(self) -> bool:
        return not self._closed

    def log(self, topic: str, message_class: Any, data: bytes,
            log_time_ns: int, publish_time_ns: int | None = None) -> bool:
        """Enqueue one message; never blocks. Returns False (and counts a drop) if the queue is full or
        the log is not accepting."""
        if self._accepting():
            try:
                self._queue.put_nowait((topic, message_class, data, log_time_ns, publish_time_ns or log_time_ns))
                return True
            except queue.Full:
                pass
        with self._drop_lock:
            self.stats.dropped += 1
        return False


class McapLog(QueuedTap):
    """A self-describing, crash-tolerant, rotating MCAP log fed from any thread without blocking.

    ``flush_interval`` (plus what waits in the queue) bounds the data a SIGKILL can lose (seconds); ``queue_size``
    bounds memory and
    decides when messages are dropped; ``max_bytes`` / ``max_duration`` (seconds) rotate files;
    ``fsync`` also forces each flushed chunk to the disk (survives power loss; costs a disk sync per
    flush).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        flush_interval: float = 0.1,
        queue_size: int = 65536,
        metadata: dict[str, str] | None = None,
        max_bytes: int | None = None,
        max_duration: float | None = None,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        fsync: bool = False,
        warn_interval: float = 1.0,
    ):
        check_options(flush_interval=flush_interval, max_bytes=max_bytes, max_duration=max_duration)
        self.first_path = Path(path)
        self.first_path.parent.mkdir(parents=True, exist_ok=True)
        self.flush_interval = float(flush_interval)
        self.max_bytes = max_bytes
        self.max_duration = max_duration
        self.metadata = dict(metadata or {})
        self.fsync = fsync
        self.warn_interval = warn_interval
        self._chunk_size = chunk_size
        self._compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                             "none": CompressionType.NONE, "": CompressionType.NONE}[compression]
        self.stats = LogStats(self.first_path)
        self._queue = PolledQueue(queue_size)
        self._drop_lock = threading.Lock()
        self._observers: list[Observer] = []
        self._latched: list[tuple[str, Any, bytes]] = []
        self._closing = False
        self._closed = False
        self._index = 0
        self._open(self.first_path)  # in the caller's thread, so a bad path fails here
        self._thread = threading.Thread(target=self._run, name="wbik-mcap-writer", daemon=True)
        self._thread.start()

    @property
    def path(self) -> Path:
        return self.stats.path

    # -- any thread (and log(), from QueuedTap) ----------------------------------------------
    def latch(self, topic: str, message_class: Any, data: bytes, log_time_ns: int | None = None) -> None:
        """Write ``data`` now and again at the start of every rotated file (for the robot description);
        stamped ``log_time_ns`` (default: now), written when the writer gets to it."""
        self._queue.put((_LATCH, topic, message_class, data, time.time_ns() if log_time_ns is None else log_time_ns))

    def add_observer(self, observer: Observer) -> None:
        """``observer(topic, class, bytes, log_time_ns)`` is called on the writer thread after each write.

        If it has a ``close()`` method, :meth:`close` calls it after draining the queue and before
        finishing the file, so the observer may still log what it derived.
        """
        self._observers.append(observer)

    # -- writer thread -----------------------------------------------------------------------
    def _open(self, path: Path) -> None:
        self._file = open(path, "wb")  # noqa: SIM115 (the writer thread holds it until _finish)
        try:
            fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            self._file.close()
            raise RuntimeError(f"{path} is being written by another process") from exc
        self._writer = Writer(self._file, chunk_size=self._chunk_size, compression=self._compression)
        self._writer.start(profile="", library="wbik")
        if self.metadata:
            self._writer.add_metadata("wbik", self.metadata)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._file_started = time.monotonic()
        self._file_written = 0
        self._file_dropped_at_start = self.stats.dropped
        self.stats.path = path
        self.stats.paths.append(path)

    def _finish_file(self) -> None:
        info = {
            "written": str(self._file_written),
            "dropped": str(self.stats.dropped - self._file_dropped_at_start),
            "dropped_total": str(self.stats.dropped),
            "file_index": str(self._index),
            "flush_interval_s": repr(self.flush_interval),
        }
        for obs in self._observers:
            for k, v in getattr(obs, "counters", dict)().items():
                info[k] = str(v)
        self._writer.add_metadata("wbik.log", info)
        self._writer.finish()
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._file.close()  # releases the flock

    def _rotate(self) -> None:
        self._finish_file()
        self._index += 1
        self.stats.rotations += 1
        self._open(rotated_path(self.first_path, self._index))
        log.info("log rotated to %s", self.stats.path)
        now = time.time_ns()
        for topic, cls, data in self._latched:
            self._write(topic, cls, data, now, now)

    def _channel(self, topic: str, message_class: Any) -> int:
        cid = self._channels.get(topic)
        if cid is None and isinstance(message_class, RosSchema):  # a ROS 2 channel (ros2.py): cdr, not protobuf
            sid = self._schemas.get(message_class.name)
            if sid is None:
                sid = self._writer.register_schema(name=message_class.name, encoding=message_class.encoding,
                                                   data=message_class.definition.encode())
                self._schemas[message_class.name] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding=message_class.message_encoding,
                                                schema_id=sid)
            self._channels[topic] = cid
        if cid is None:
            name = message_class.DESCRIPTOR.full_name
            sid = self._schemas.get(name)
            if sid is None:
                fds = build_file_descriptor_set(message_class)
                sid = self._writer.register_schema(name=name, encoding="protobuf", data=fds.SerializeToString())
                self._schemas[name] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=sid)
            self._channels[topic] = cid
        return cid

    def _write(self, topic: str, cls: Any, data: bytes, log_time: int, publish_time: int) -> None:
        self._writer.add_message(self._channel(topic, cls), log_time=log_time, data=data,
                                 publish_time=publish_time, sequence=self.stats.written & 0xFFFFFFFF)
        self.stats.written += 1
        self._file_written += 1

    def _flush(self) -> None:
        self._writer.flush()  # closes the open chunk and flushes the file object to the OS
        if self.fsync:
            os.fsync(self._file.fileno())

    def _due_rotation(self) -> bool:
        if self.max_bytes is not None and self._file.tell() >= self.max_bytes:
            return True
        return self.max_duration is not None and time.monotonic() - self._file_started >= self.max_duration

    def _warn_drops(self, state: list, force: bool = False) -> None:
        dropped = self.stats.dropped
        now = time.monotonic()
        if dropped != state[0] and (force or now - state[1] >= self.warn_interval):
            log.warning("MCAP log %s: queue full, dropped %d messages in the last %.1f s (%d "
                        "dropped in all, %d written)", self.stats.path,
                        dropped - state[0], now - state[1], dropped, self.stats.written)
            state[0], state[1] = dropped, now

    def _timeout(self, next_flush: float, dirty: bool) -> float | None:
        """How long the writer may wait for a message: until the next flush when something waits
        to be flushed, until a duration rotation is due, or (idle, nothing to flush) for ever."""
        due = [next_flush] if dirty else []
        if self.max_duration is not None:
            due.append(self._file_started + self.max_duration)
        return max(0.0, min(due) - time.monotonic()) if due else None

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_interval
        drop_state = [0, time.monotonic()]
        last_yield = time.perf_counter()
        flushed_at = 0  # messages written (over all files) at the last flush
        while True:
            dirty = self.stats.written != flushed_at or self.stats.dropped != drop_state[0]
            try:
                item = self._queue.get(timeout=self._timeout(next_flush, dirty))
            except queue.Empty:
                item = None
            try:
                if item is _STOP:
                    break
                if item is not None:
                    if item[0] is _LATCH:
                        _, topic, cls, data, stamp = item
                        self._latched.append((topic, cls, data))
                        self._write(topic, cls, data, stamp, stamp)
                    else:
                        topic, cls, data, log_time, publish_time = item
                        self._write(topic, cls, data, log_time, publish_time)
                        for obs in self._observers:
                            obs(topic, cls, data, log_time)
                now = time.monotonic()
                if now >= next_flush:
                    self._flush()
                    flushed_at = self.stats.written
                    self._warn_drops(drop_state)
                    next_flush = now + self.flush_interval
                    if self._due_rotation():
                        self._rotate()
                        next_flush = time.monotonic() + self.flush_interval
                elif self.max_bytes is not None and self._file.tell() >= self.max_bytes:
                    self._rotate()
            except Exception:  # never let one bad message kill the writer
                log.exception("MCAP writer failed on a message to %s", item[0] if isinstance(item, tuple) else item)
            finally:
                if item is not None:
                    self._queue.task_done()
                    # While draining a burst, hand the GIL back every YIELD_S: a request thread waiting
                    # for it must not wait for the interpreter's switch interval (5 ms). (A yield is a
                    # syscall of tens of µs on a busy machine, so not after every message.)
                    now = time.perf_counter()
                    if now - last_yield > YIELD_S:
                        time.sleep(0)
                        last_yield = time.perf_counter()
        self._warn_drops(drop_state, force=True)

    def close(self) -> LogStats:
        """Drain the queue, let observers finish, write the summary and footer, close the file. Idempotent."""
        if self._closing:
            self._thread.join()
            return self.stats
        self._closing = True
        self._queue.join()
        for obs in self._observers:
            closer: Callable[[], None] | None = getattr(obs, "close", None)
            if closer is not None:
                closer()
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        self._finish_file()
        return self.stats

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
