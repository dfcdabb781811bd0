"""The MCAP log in a process of its own: the service's processes hand over bytes, a writer process owns the file.

Every process of a service logs through a :class:`LogSender`, which stands where a
:class:`~.writer.McapLog` would: ``log()`` appends to a bounded queue (full: dropped and counted,
never waited for) and one small sender thread writes the messages, already serialised, down a
pipe of its own to the writer process. The writer process runs the ordinary
:class:`~.writer.McapLog` and the Foxglove :class:`~.visuals.VisualChannels` on what arrives from
all of them.

:class:`LogProcess` starts the writer process and is the first producer (its pipe is the child's
stdin). :meth:`LogProcess.add_producer` opens one more pipe for another process — the solve
worker, the walking stream, a restarted worker — and hands its read end to the writer over a Unix
socket (``SCM_RIGHTS``); the caller passes the write end to its child, which logs through
``LogSender(fd)``. Each pipe carries whole frames in its producer's order; the writer takes them
as they come, so messages of different producers may be out of log-time order by up to one poll
(MCAP readers sort by log time).

Why a process: a logged message costs Python work (MCAP records, zstd chunks, and a ~1 ms visual
update ten times a second), and Python work in a serving process holds its GIL: a request that
arrived meanwhile waited for it. In another process that work only competes for a CPU, which the
kernel shares out preemptively.

Crash behaviour: when a producer dies (even by SIGKILL) its pipe closes and the writer goes on with
the others; only what was still in that producer's queue is lost (the sender takes it in batches
every ``writer.POLL_S`` = 20 ms, so usually the last 20 ms, more if it had fallen behind). When
the owner's pipe (stdin) closes — :meth:`LogProcess.close`, or the owner's death — the writer
reads what the other producers still send until each has closed its pipe (at most
``FINISH_GRACE_S`` more), finishes the file and exits. If the writer dies, the producers go on:
from then on every message is counted as dropped, with a warning. If everything dies at once, the
file is unfinished, and the next start recovers it (see ``recovery.py``).

Frame on a pipe: ``<u32 total length><u16 topic length><u16 class length><i64 log ns><i64
publish ns>`` then the topic, the class (``module:Name``) and the message bytes. ``latch`` frames
carry publish ns = -1.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import queue
import selectors
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .writer import LogStats, PolledQueue, QueuedTap, check_options

log = logging.getLogger("wbik.log")

_HEAD = struct.Struct("<IHHqq")
_LATCH_NS = -1
_STOP = object()
_PIPE_BYTES = 1 << 20  # a pipe's capacity (Linux F_SETPIPE_SZ), so a burst does not block the sender
_F_SETPIPE_SZ = 1031
FINISH_GRACE_S = 10.0  # after the owner closed: how long the writer waits for the other producers to close


def _attr_path(obj: Any, qualname: str) -> Any:
    for part in qualname.split("."):
        obj = getattr(obj, part, None)
    return obj


def _class_name(cls: Any) -> str:
    """``module:QualName`` of a module the writer can import. Generated protobuf classes may name a
    module that does not exist as such (foxglove's say ``foxglove.Log_pb2``, importable as
    ``foxglove_schemas_protobuf.Log_pb2``): then the loaded module that holds the class is named."""
    module = sys.modules.get(cls.__module__)
    if module is None or _attr_path(module, cls.__qualname__) is not cls:
        for name, m in list(sys.modules.items()):
            if m is not None and _attr_path(m, cls.__qualname__) is cls:
                return f"{name}:{cls.__qualname__}"
    return f"{cls.__module__}:{cls.__qualname__}"


def _frame(topic: str, cls_name: str, data: bytes, log_ns: int, publish_ns: int) -> bytes:
    t, c = topic.encode(), cls_name.encode()
    return _HEAD.pack(_HEAD.size + len(t) + len(c) + len(data), len(t), len(c), log_ns, publish_ns) + t + c + data


def _widen(fd: int) -> None:
    try:
        import fcntl

        fcntl.fcntl(fd, _F_SETPIPE_SZ, _PIPE_BYTES)
    except OSError:  # not Linux, or above /proc/sys/fs/pipe-max-size: the default pipe still works
        pass


class LogSender(QueuedTap):
    """The log's front end in one process: ``log`` / ``latch`` / ``close`` as the in-process
    writer, the messages framed down the pipe ``fd`` to the writer process by a sender thread.

    ``stats`` counts the drops seen here (queue full, writer gone); ``path`` is the log's first
    file (for messages). ``close()`` sends what is queued, then closes the pipe.
    """

    def __init__(self, fd: int, path: str | Path = "", *, queue_size: int = 65536,
                 gate: Callable[[], bool] | None = None):
        self.first_path = Path(path)
        self.stats = LogStats(self.first_path)
        self._queue = PolledQueue(queue_size)
        self._drop_lock = threading.Lock()
        self._closed = False
        self._dead = False
        self._classes: dict[Any, str] = {}
        self._fd = fd
        self._gate = gate  # called first on the sender thread: False means the writer never started
        self._warned = False
        self._thread = threading.Thread(target=self._send, name="wbik-mcap-sender", daemon=True)
        self._thread.start()

    @property
    def path(self) -> Path:
        return self.stats.path

    # -- any thread (and log(), from QueuedTap) ----------------------------------------------
    def _accepting(self) -> bool:
        return not self._closed and not self._dead  # a gone writer: every message is a counted drop

    def latch(self, topic: str, message_class: Any, data: bytes, log_time_ns: int | None = None) -> None:
        """Written now and again at the start of every rotated file (the robot description)."""
        self._queue.put((topic, message_class, data, time.time_ns() if log_time_ns is None else log_time_ns, _LATCH_NS))

    def _count_drop(self) -> None:
        with self._drop_lock:
            self.stats.dropped += 1

    # -- sender thread -----------------------------------------------------------------------
    def _send(self) -> None:
        if self._gate is not None and not self._gate():
            self._dead = True
        fd, names = self._fd, self._classes
        while True:
            item = self._queue.get()
            try:
                if item is _STOP:
                    return
                if self._dead:
                    self._count_drop()
                    continue
                topic, cls, data, log_ns, publish_ns = item
                name = names.get(cls)
                if name is None:
                    name = names[cls] = _class_name(cls)
                frame = memoryview(_frame(topic, name, data, log_ns, publish_ns))
                while frame:
                    frame = frame[os.write(fd, frame):]  # blocking, but the GIL is released while it waits
            except OSError as exc:  # the writer process is gone
                self._dead = True
                self._count_drop()
                log.warning("MCAP writer process for %s is gone (%s): further messages are dropped and counted",
                            self.first_path, exc)
            except Exception:  # a message that cannot be framed (a name over 64 KiB, ...): dropped, counted
                self._count_drop()
                if not self._warned:
                    self._warned = True
                    log.exception(
                        "MCAP log %s: a message could not be sent to the writer process (dropped and counted)",
                        self.first_path,
                    )
            finally:
                self._queue.task_done()

    def _stop_sending(self, deadline: float) -> bool:
        """Queue the stop marker and wait for the sender until ``deadline``; True when it ended."""
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(max(0.0, deadline - time.monotonic()))
        return not self._thread.is_alive()

    def _count_leftovers(self) -> None:
        with self._drop_lock:  # anything a racing log() queued behind the stop marker
            while self._queue.qsize():
                try:
                    if self._queue.get(timeout=0) is not _STOP:
                        self.stats.dropped += 1
                except queue.Empty:
                    break

    def close(self, timeout: float = 10.0) -> LogStats:
        """Send what is queued (within ``timeout``), then close the pipe. Idempotent."""
        if self._closed:
            return self.stats
        if not self._stop_sending(time.monotonic() + timeout):
            log.warning("MCAP writer process for %s does not read its pipe: closing it with messages unsent",
                        self.first_path)
            self._dead = True
        self._count_leftovers()
        try:
            os.close(self._fd)  # a sender stuck in write() then fails with EBADF/EPIPE and ends
        except OSError:
            pass
        return self.stats

    def __enter__(self) -> LogSender:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LogProcess(LogSender):
    """A :class:`~.writer.McapLog` in a child process, fed through pipes; ``log`` / ``latch`` /
    ``close`` as the in-process writer, and :meth:`add_producer` for other processes. Until
    ``close()`` returns, ``stats`` counts only the drops seen here and ``path`` is the first file;
    ``close()`` adds the child's counts (written, dropped, rotations, every file). The child warns
    about its own drops on stderr.

    ``writer`` holds McapLog's keyword arguments; ``visuals``, when given, the child's
    VisualChannels: ``{"robot": name or URDF path, "prefix": ..., "max_rate": ...}``; ``nice``
    lowers the child's CPU priority (``os.nice``), so it gives way to the service when they compete.
    """

    def __init__(self, path: str | Path, *, queue_size: int = 65536, writer: dict | None = None,
                 visuals: dict | None = None, start_timeout: float = 60.0, nice: int = 0):
        check_options(**(writer or {}))  # as McapLog would: fail here, not in the child
        first = Path(path)
        first.parent.mkdir(parents=True, exist_ok=True)  # as McapLog: fail here, not in the child
        if not os.access(first.parent, os.W_OK):
            raise PermissionError(f"cannot start a log in {first.parent}: the folder is not writable")
        if first.is_dir():
            raise IsADirectoryError(f"cannot start a log at {first}: it is a directory")
        if visuals is not None:  # the robot description is stamped with the log's start, before any message
            visuals = {**visuals, "description_ns": time.time_ns()}
        self._control, child_control = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        config = {"path": str(first), "writer": writer or {}, "visuals": visuals,
                  "nice": int(nice), "control_fd": child_control.fileno()}
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "wbik.server.mcaplog.process", json.dumps(config)],
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                          env=_child_env(), pass_fds=(child_control.fileno(),))
        finally:
            child_control.close()
        _widen(self._proc.stdin.fileno())
        self._start_timeout = start_timeout
        self._ready = threading.Event()  # set once the child answered READY (or failed to)
        self.start_error: OSError | None = None  # why it did not start (the file it cannot create, ...)
        self._control_lock = threading.Lock()
        # The child takes up to a second or two to import. Messages logged meanwhile queue up (the
        # sender waits for its READY); wait_ready() is for callers that must not go on before the
        # file is open (a service does, so a crash right after "serving" still has its log).
        super().__init__(self._proc.stdin.fileno(), first, queue_size=queue_size, gate=self._await_ready)

    def _read_line(self, prefix: str | tuple[str, ...], timeout: float) -> str:
        """The child's first stdout line that starts with ``prefix`` (or one of them; other lines are
        skipped), or "" at end of file or after ``timeout``."""
        out: list[str] = []

        def read() -> None:
            for raw in self._proc.stdout:
                line = raw.decode(errors="replace").strip()
                if line.startswith(prefix):
                    out.append(line)
                    return

        t = threading.Thread(target=read, daemon=True)
        t.start()
        t.join(timeout)
        return out[0] if out else ""

    def _await_ready(self) -> bool:
        ready = self._read_line(("READY", "FAILED "), self._start_timeout)
        if not ready.startswith("READY"):
            self._dead = True
            if ready.startswith("FAILED "):
                why = json.loads(ready[len("FAILED "):])
                self.start_error = OSError(why["errno"], why["strerror"], why["filename"])
            else:
                self.start_error = OSError(f"the log writer process did not start ({self._exit_text()})")
        self._ready.set()
        return not self._dead

    def _exit_text(self) -> str:
        try:
            rc = self._proc.wait(1.0)
        except subprocess.TimeoutExpired:
            return "no answer"
        return f"exit code {rc}"

    def wait_ready(self, timeout: float | None = None) -> bool:
        """Until the writer process has its file open (messages logged before that wait in the
        queue, and a crash in between would lose them). True when it is writing."""
        self._ready.wait(self._start_timeout if timeout is None else timeout)
        return self._ready.is_set() and not self._dead

    def add_producer(self) -> int:
        """A new pipe into the writer; returns its write end, for a child process to log through
        (``LogSender(fd)``). The caller owns the fd: pass it to the child and close it here. When
        the writer is gone the pipe leads nowhere, and the child counts its messages as dropped."""
        r, w = os.pipe()
        try:
            _widen(w)
            with self._control_lock:
                if not self._dead and not self._closed:
                    try:
                        socket.send_fds(self._control, [b"P"], [r])
                    except OSError:  # the writer process is gone
                        pass
        finally:
            os.close(r)  # the writer holds its own copy now (or nobody does: writes fail, drops counted)
        return w

    def close(self, timeout: float = 60.0) -> LogStats:
        """Send what is queued, let the writer finish the file, collect its counts (all within
        ``timeout`` seconds; a writer stuck beyond it is killed). Other producers should have
        closed their pipes first: the writer waits for them (at most ``FINISH_GRACE_S``).
        Idempotent."""
        if self._closed:
            return self.stats
        deadline = time.monotonic() + timeout
        if not self._stop_sending(deadline):  # the sender is stuck in a write: the writer no longer reads
            log.warning("MCAP writer process for %s does not read its pipe: killed", self.first_path)
            self._proc.kill()
            self._thread.join(5.0)  # the write fails (EPIPE) and the sender finishes
        self._count_leftovers()
        with self._control_lock:
            self._control.close()
        try:
            self._proc.stdin.close()  # EOF: the writer drains, finishes the file and reports
        except OSError:
            pass
        line = self._read_line("RESULT ", max(0.0, deadline - time.monotonic()))
        try:
            self._proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._proc.stdout.close()
        if line:
            got = json.loads(line[len("RESULT "):])
            self.stats.paths = [Path(p) for p in got["paths"]]
            self.stats.path = self.stats.paths[-1] if self.stats.paths else self.first_path
            self.stats.written = got["written"]
            self.stats.rotations = got["rotations"]
            self.stats.dropped += got["dropped"]
        elif self.start_error is None:  # one that never started has no counts to give
            log.warning("MCAP writer process for %s ended without its counts (exit %s)",
                        self.first_path, self._proc.returncode)
        return self.stats

    def __enter__(self) -> LogProcess:
        return self


class LogHub:
    """The writer on a thread of this process, fed by other processes' pipes as the writer process
    is (``--log-in-process`` with a supervisor): :meth:`add_producer` gives a pipe's write end to
    pass to a child; ``log`` / ``latch`` write this process's own messages straight to the
    :class:`~.writer.McapLog`. One process fewer (~120 MiB with the visual channels); the writer's
    Python work then shares this process's interpreter lock, which the supervisor can afford."""

    def __init__(self, path: str | Path, *, queue_size: int = 65536,
                 writer: dict | None = None, visuals: dict | None = None):
        from .writer import McapLog

        self.mcap = McapLog(path, **{"queue_size": queue_size, **(writer or {})})
        if visuals is not None:
            from wbik.core import load_robot

            from .visuals import WALK_RATE, VisualChannels

            VisualChannels(load_robot(visuals["robot"]), self.mcap,
                           prefix=visuals.get("prefix"), max_rate=visuals.get("max_rate", 10.0),
                           walk_rate=visuals.get("walk_rate", WALK_RATE))
        self.stats = self.mcap.stats
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = os.pipe()
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        self._pending: list[int] = []
        self._lock = threading.Lock()
        self._producers = 0
        self._closing = False
        self.unwritable = 0
        self._thread = threading.Thread(target=self._read, name="wbik-mcap-hub", daemon=True)
        self._thread.start()

    @property
    def path(self) -> Path:
        return self.mcap.path

    def wait_ready(self, timeout: float | None = None) -> bool:
        return True

    def log(self, *args, **kwargs) -> bool:
        return self.mcap.log(*args, **kwargs)

    def latch(self, *args, **kwargs) -> None:
        self.mcap.latch(*args, **kwargs)

    def add_producer(self) -> int:
        r, w = os.pipe()
        _widen(w)
        with self._lock:
            self._pending.append(r)
        os.write(self._wake_w, b"p")
        return w

    def _read(self) -> None:
        classes: dict[str, Any] = {}

        def write(frame: bytes) -> None:
            if not _write_frame(self.mcap, frame, classes):
                self.unwritable += 1

        while True:
            if self._closing and self._producers == 0:
                return
            for key, _ in self._sel.select(0.5 if self._closing else None):
                if key.data is None:
                    os.read(self._wake_r, 4096)
                    with self._lock:
                        fds, self._pending = self._pending, []
                    for fd in fds:
                        self._sel.register(fd, selectors.EVENT_READ, _Inbox(fd))
                        self._producers += 1
                    continue
                box: _Inbox = key.data
                if not box.read(write):
                    self._sel.unregister(box.fd)
                    os.close(box.fd)
                    self._producers -= 1

    def close(self, timeout: float = 60.0) -> LogStats:
        """Wait for the producers to close their pipes (at most ``FINISH_GRACE_S``), then finish the file."""
        if not self._closing:
            self._closing = True
            os.write(self._wake_w, b"c")
            self._thread.join(FINISH_GRACE_S)
            if self._thread.is_alive():
                log.warning("%d producer(s) still open %g s after the service closed the log: finishing without them",
                            self._producers, FINISH_GRACE_S)
            stats = self.mcap.close()
            stats.dropped += self.unwritable
        return self.mcap.stats


def _child_env() -> dict[str, str]:
    """The child imports wbik the way this process did (an installed package or a source path)."""
    env = dict(os.environ)
    here = str(Path(__file__).resolve().parents[3])  # the folder holding the wbik package
    env["PYTHONPATH"] = os.pathsep.join([here] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


# -- the writer process ------------------------------------------------------------------------
def _resolve(name: str, cache: dict[str, Any]) -> Any:
    cls = cache.get(name)
    if cls is None:
        module, _, qual = name.partition(":")
        cls = importlib.import_module(module)
        for part in qual.split("."):
            cls = getattr(cls, part)
        cache[name] = cls
    return cls


def _write_frame(mcap, frame: bytes, classes: dict[str, Any]) -> bool:
    """One frame into ``mcap``; False (nothing written) when its class cannot be imported here."""
    try:
        _, lt, lc, log_ns, publish_ns = _HEAD.unpack_from(frame)
        body = memoryview(frame)[_HEAD.size:]
        topic, cls = bytes(body[:lt]).decode(), _resolve(bytes(body[lt:lt + lc]).decode(), classes)
        data = bytes(body[lt + lc:])
    except Exception:
        return False
    if publish_ns == _LATCH_NS:
        mcap.latch(topic, cls, data, log_ns)
    else:
        mcap.log(topic, cls, data, log_ns, publish_ns)
    return True


class _Inbox:
    """One producer's pipe in the writer: bytes in, whole frames out."""

    def __init__(self, fd: int, owner: bool = False):
        self.fd, self.owner, self.buf = fd, owner, bytearray()

    def read(self, emit: Callable[[bytes], None]) -> bool:
        """Read what the pipe holds and emit its whole frames; False at its end (or a read error)."""
        try:
            data = os.read(self.fd, 1 << 16)
        except OSError:
            data = b""
        if data:
            self.feed(data, emit)
        return bool(data)

    def feed(self, data: bytes, emit: Callable[[bytes], None]) -> None:
        buf = self.buf
        buf += data
        start = 0
        while len(buf) - start >= _HEAD.size:
            total = _HEAD.unpack_from(buf, start)[0]
            if len(buf) - start < total:
                break
            emit(bytes(buf[start:start + total]))
            start += total
        if start:
            del buf[:start]


def main(argv: list[str] | None = None) -> int:
    import signal

    from .writer import McapLog

    # Finish on EOF only: a Ctrl-C or a SIGTERM sent to the whole group must not cut the file short
    # while the service is still sending (the pipe closes when the service is done, or dead).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    argv = sys.argv[1:] if argv is None else argv
    config = json.loads(argv[0])
    if config.get("nice"):
        os.nice(config["nice"])
    logging.basicConfig(level=logging.WARNING, format="wbik-log: %(levelname)s %(message)s")
    try:
        mcap = McapLog(config["path"], **config.get("writer", {}))
    except OSError as exc:  # the file cannot be created: said on one line, the service does not start without it
        sys.stdout.write("FAILED " + json.dumps({"errno": exc.errno, "strerror": exc.strerror or str(exc),
                                                 "filename": str(exc.filename or config["path"])}) + "\n")
        sys.stdout.flush()
        return 2
    if config.get("visuals"):
        from wbik.core import load_robot

        from .visuals import WALK_RATE, VisualChannels

        v = config["visuals"]
        VisualChannels(load_robot(v["robot"]), mcap, prefix=v.get("prefix"),
                       max_rate=v.get("max_rate", 10.0), description_ns=v.get("description_ns"),
                       walk_rate=v.get("walk_rate", WALK_RATE))
    out = sys.stdout
    out.write("READY\n")
    out.flush()
    classes: dict[str, Any] = {}
    unwritable = [0]

    def write(frame: bytes) -> None:
        if not _write_frame(mcap, frame, classes):
            # a class this process cannot import, a bad frame: dropped and counted
            unwritable[0] += 1
            if unwritable[0] == 1:
                log.warning("a message could not be written (its class does not import here): dropped and counted")

    sel = selectors.DefaultSelector()
    stdin = sys.stdin.buffer.fileno()
    sel.register(stdin, selectors.EVENT_READ, _Inbox(stdin, owner=True))
    control = None
    if config.get("control_fd") is not None:
        control = socket.socket(fileno=config["control_fd"])
        sel.register(control, selectors.EVENT_READ, "control")
    producers = 1
    owner_done_at = None
    torn = 0
    try:
        while producers or control is not None:
            timeout = None if owner_done_at is None else max(0.0, owner_done_at + FINISH_GRACE_S - time.monotonic())
            events = sel.select(timeout)
            if not events and owner_done_at is not None and time.monotonic() >= owner_done_at + FINISH_GRACE_S:
                log.warning("%d producer(s) still open %g s after the service closed the log: finishing without them",
                            producers, FINISH_GRACE_S)
                break
            for key, _ in events:
                if key.data == "control":
                    try:
                        msg, fds, _, _ = socket.recv_fds(control, 64, 16)
                    except OSError:
                        msg, fds = b"", []
                    for fd in fds:
                        sel.register(fd, selectors.EVENT_READ, _Inbox(fd))
                        producers += 1
                    if not msg and not fds:  # the owner closed the control socket
                        sel.unregister(control)
                        control.close()
                        control = None
                    continue
                box: _Inbox = key.data
                if box.read(write):
                    continue
                if box.buf:  # a frame cut short by its producer's death: nothing to write
                    torn += 1
                sel.unregister(box.fd)
                if not box.owner:
                    os.close(box.fd)
                producers -= 1
                if box.owner:  # EOF: the service closed the log, or died
                    owner_done_at = time.monotonic()
    finally:
        stats = mcap.close()
        try:
            out.write("RESULT " + json.dumps({"paths": [str(p) for p in stats.paths], "written": stats.written,
                                              "dropped": stats.dropped + unwritable[0],
                                              "rotations": stats.rotations, "torn": torn}) + "\n")
            out.flush()
        except OSError:  # the service is gone (it died, or stopped listening): the file is finished all the same
            os.dup2(os.open(os.devnull, os.O_WRONLY), out.fileno())  # so the exit's own flush has somewhere to go
    return 0


if __name__ == "__main__":
    sys.exit(main())
