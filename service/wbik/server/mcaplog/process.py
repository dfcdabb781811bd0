"""The MCAP log in a process of its own: the service hands over bytes, a writer process owns the file.

In the service's process a :class:`LogProcess` stands where a :class:`~.writer.McapLog` would:
``log()`` appends to a bounded queue (full: dropped and counted, never waited for) and one small
sender thread writes the messages, already serialised, down a pipe. The writer process runs the
ordinary :class:`~.writer.McapLog` and the Foxglove :class:`~.visuals.VisualChannels` on them.

Why: a logged message costs Python work (MCAP records, zstd chunks, and a ~1 ms visual update ten
times a second), and Python work in the service's process holds its GIL: a request that arrived
meanwhile waited for it. In another process that work only competes for a CPU, which the kernel
shares out preemptively.

Crash behaviour: if the service dies (even by SIGKILL) the pipe closes, and the writer finishes
the file and exits (only what was still in the service's queue is lost: the sender takes it in
batches every ``writer.POLL_S`` = 20 ms, so usually the last 20 ms, more if it had fallen behind). If the writer dies, the
service goes on: from then on every message is counted as dropped, with a warning. If both die at
once, the file is unfinished, and the next start recovers it (see ``recovery.py``).

Frame on the pipe: ``<u32 total length><u16 topic length><u16 class length><i64 log ns><i64
publish ns>`` then the topic, the class (``module:Name``) and the message bytes. ``latch`` frames
carry publish ns = -1.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import queue
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from .writer import LogStats, PolledQueue, QueuedTap

log = logging.getLogger("wbik.log")

_HEAD = struct.Struct("<IHHqq")
_LATCH_NS = -1
_STOP = object()
_PIPE_BYTES = 1 << 20  # the pipe's capacity (Linux F_SETPIPE_SZ), so a burst does not block the sender
_F_SETPIPE_SZ = 1031


def _class_name(cls: Any) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _frame(topic: str, cls_name: str, data: bytes, log_ns: int, publish_ns: int) -> bytes:
    t, c = topic.encode(), cls_name.encode()
    return _HEAD.pack(_HEAD.size + len(t) + len(c) + len(data), len(t), len(c), log_ns, publish_ns) + t + c + data


class LogProcess(QueuedTap):
    """A :class:`~.writer.McapLog` in a child process, fed through a pipe; ``log`` / ``latch`` /
    ``close`` as the in-process writer. Until ``close()`` returns, ``stats`` counts only the
    drops seen here and ``path`` is the first file; ``close()`` adds the child's counts (written,
    dropped, rotations, every file). The child warns about its own drops on stderr.

    ``writer`` holds McapLog's keyword arguments; ``visuals``, when given, the child's
    VisualChannels: ``{"robot": name or URDF path, "prefix": ..., "max_rate": ...}``; ``nice``
    lowers the child's CPU priority (``os.nice``), so it gives way to the service when they compete.
    """

    def __init__(self, path: str | Path, *, queue_size: int = 65536, writer: dict | None = None, visuals: dict | None = None, start_timeout: float = 60.0, nice: int = 0):
        self.first_path = Path(path)
        self.stats = LogStats(self.first_path)
        self._queue = PolledQueue(queue_size)
        self._drop_lock = threading.Lock()
        self._closed = False
        self._dead = False
        self._classes: dict[Any, str] = {}
        self.first_path.parent.mkdir(parents=True, exist_ok=True)  # as McapLog: fail here, not in the child
        if not os.access(self.first_path.parent, os.W_OK):
            raise PermissionError(f"cannot start a log in {self.first_path.parent}: the folder is not writable")
        if self.first_path.is_dir():
            raise IsADirectoryError(f"cannot start a log at {self.first_path}: it is a directory")
        if visuals is not None:  # the robot description is stamped with the log's start, before any message
            visuals = {**visuals, "description_ns": time.time_ns()}
        config = {"path": str(self.first_path), "writer": writer or {}, "visuals": visuals, "nice": int(nice)}
        self._proc = subprocess.Popen([sys.executable, "-m", "wbik.server.mcaplog.process", json.dumps(config)],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=_child_env())
        try:
            import fcntl

            fcntl.fcntl(self._proc.stdin.fileno(), _F_SETPIPE_SZ, _PIPE_BYTES)
        except OSError:  # not Linux, or above /proc/sys/fs/pipe-max-size: the default pipe still works
            pass
        self._fd = self._proc.stdin.fileno()
        self._start_timeout = start_timeout
        self._ready = threading.Event()  # set once the child answered READY (or failed to)
        self._warned = False
        # The child takes up to a second or two to import. Messages logged meanwhile queue up (the
        # sender waits for its READY); wait_ready() is for callers that must not go on before the
        # file is open (ServiceApp does, so a crash right after "serving" still has its log).
        self._thread = threading.Thread(target=self._send, name="wbik-mcap-sender", daemon=True)
        self._thread.start()

    def _read_line(self, prefix: str, timeout: float) -> str:
        """The child's first stdout line that starts with ``prefix`` (other lines are skipped), or
        "" at end of file or after ``timeout``."""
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

    @property
    def path(self) -> Path:
        return self.stats.path

    def wait_ready(self, timeout: float | None = None) -> bool:
        """Until the writer process has its file open (messages logged before that wait in the
        queue, and a crash in between would lose them). True when it is writing."""
        self._ready.wait(self._start_timeout if timeout is None else timeout)
        return self._ready.is_set() and not self._dead

    # -- any thread (and log(), from QueuedTap) ----------------------------------------------
    def _accepting(self) -> bool:
        return not self._closed and not self._dead  # a gone writer: every message is a counted drop

    def latch(self, topic: str, message_class: Any, data: bytes, log_time_ns: int | None = None) -> None:
        """Written now and again at the start of every rotated file (the robot description)."""
        self._queue.put((topic, message_class, data, time.time_ns() if log_time_ns is None else log_time_ns, _LATCH_NS))

    # -- sender thread -----------------------------------------------------------------------
    def _send(self) -> None:
        ready = self._read_line("READY", self._start_timeout)
        if not ready.startswith("READY"):
            self._dead = True
            log.error("the MCAP writer process for %s did not start (%s): messages are dropped and counted", self.first_path, ready or "no answer")
        self._ready.set()
        fd, names = self._fd, self._classes
        while True:
            item = self._queue.get()
            try:
                if item is _STOP:
                    return
                if self._dead:
                    with self._drop_lock:
                        self.stats.dropped += 1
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
                with self._drop_lock:
                    self.stats.dropped += 1
                log.warning("MCAP writer process for %s is gone (%s): further messages are dropped and counted", self.first_path, exc)
            except Exception:  # a message that cannot be framed (a name over 64 KiB, ...): dropped, counted
                with self._drop_lock:
                    self.stats.dropped += 1
                if not self._warned:
                    self._warned = True
                    log.exception("MCAP log %s: a message could not be sent to the writer process (dropped and counted)", self.first_path)
            finally:
                self._queue.task_done()

    def close(self, timeout: float = 60.0) -> LogStats:
        """Send what is queued, let the writer finish the file, collect its counts (all within
        ``timeout`` seconds; a writer stuck beyond it is killed). Idempotent."""
        if self._closed:
            return self.stats
        deadline = time.monotonic() + timeout
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(max(0.0, deadline - time.monotonic()))
        if self._thread.is_alive():  # the sender is stuck in a write: the writer no longer reads
            log.warning("MCAP writer process for %s does not read its pipe: killed", self.first_path)
            self._proc.kill()
            self._thread.join(5.0)  # the write fails (EPIPE) and the sender finishes
        with self._drop_lock:  # anything a racing log() queued behind the stop marker
            while self._queue.qsize():
                try:
                    if self._queue.get(timeout=0) is not _STOP:
                        self.stats.dropped += 1
                except queue.Empty:
                    break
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
        else:
            log.warning("MCAP writer process for %s ended without its counts (exit %s)", self.first_path, self._proc.returncode)
        return self.stats

    def __enter__(self) -> "LogProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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


def _read_exact(stream, n: int) -> bytes | None:
    buf = stream.read(n)
    return buf if buf is not None and len(buf) == n else None


def main(argv: list[str] | None = None) -> int:
    from .writer import McapLog

    import signal

    # Finish on EOF only: a Ctrl-C or a SIGTERM sent to the whole group must not cut the file short
    # while the service is still sending (the pipe closes when the service is done, or dead).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    argv = sys.argv[1:] if argv is None else argv
    config = json.loads(argv[0])
    if config.get("nice"):
        os.nice(config["nice"])
    logging.basicConfig(level=logging.WARNING, format="wbik-log: %(levelname)s %(message)s")
    mcap = McapLog(config["path"], **config.get("writer", {}))
    if config.get("visuals"):
        from wbik.core import load_robot

        from .visuals import VisualChannels

        v = config["visuals"]
        VisualChannels(load_robot(v["robot"]), mcap, prefix=v.get("prefix"), max_rate=v.get("max_rate", 10.0), description_ns=v.get("description_ns"))
    out = sys.stdout
    out.write("READY\n")
    out.flush()
    stream = sys.stdin.buffer
    classes: dict[str, Any] = {}
    try:
        while True:
            head = _read_exact(stream, _HEAD.size)
            if head is None:  # EOF: the service closed the log, or died
                break
            total, lt, lc, log_ns, publish_ns = _HEAD.unpack(head)
            body = _read_exact(stream, total - _HEAD.size)
            if body is None:
                break  # a frame cut short by the service's death: nothing to write
            topic, cls = body[:lt].decode(), _resolve(body[lt:lt + lc].decode(), classes)
            data = body[lt + lc:]
            if publish_ns == _LATCH_NS:
                mcap.latch(topic, cls, data, log_ns)
            else:
                mcap.log(topic, cls, data, log_ns, publish_ns)
    finally:
        stats = mcap.close()
        try:
            out.write("RESULT " + json.dumps({"paths": [str(p) for p in stats.paths], "written": stats.written, "dropped": stats.dropped, "rotations": stats.rotations}) + "\n")
            out.flush()
        except OSError:  # the service is gone (it died, or stopped listening): the file is finished all the same
            os.dup2(os.open(os.devnull, os.O_WRONLY), out.fileno())  # so the exit's own flush has somewhere to go
    return 0


if __name__ == "__main__":
    sys.exit(main())
