"""``wbik serve`` as processes: one supervisor starts, watches, restarts and stops them all.

    wbik serve (supervisor) ── log writer process   (mcaplog/process.py: the one MCAP file)
                           ├── solve worker process  (embedded Zenoh router + IKService)
                           └── stream worker process (StreamService, joined over a private Unix socket)

Each real-time loop has an interpreter of its own, so the 500 Hz walking loop and the solve
server never wait for each other's GIL; the Zenoh router lives in the serving process, so a solve
request reaches the solver in one hop (the same topology as a bare queryable). Measurements and
the alternatives that lost are in docs/performance.md.

The supervisor loads nothing heavier than the robot model (to check the options and stamp the log)
and opens no Zenoh session. It

* starts the log writer first, then the solve worker, then the stream worker (which joins the
  solve worker's router), each with a pipe of its own into the writer;
* reads each worker's control socket (:mod:`.worker`): ``ready``, a heartbeat every
  ``worker.HEARTBEAT_S``, ``fault`` with a traceback, ``stats`` at a clean stop;
* when a worker dies — its loop failed, it stalled, it was killed, it exited — logs why (to
  stderr and to ``/wbik/<ns>/log`` in the MCAP log), and restarts it after a back-off of
  ``RESTART_DELAYS_S`` (reset once it has run ``STABLE_S``). A worker that fails more than
  ``max_restarts`` times within ``RESTART_WINDOW_S``, or that cannot start at all the first time,
  brings the service down: :meth:`run` returns 1 with a message saying which and why;
* kills a worker whose heartbeat stops for ``SILENT_S`` (a hang the worker itself cannot see);
* on stop (Ctrl-C, SIGTERM: ``run(stop)`` returns 0) stops the stream, then the solve worker, each
  finishing its log queue, and then finishes the log.

While a worker is down its liveliness token is gone (a dead process's token goes with its
session; a dead loop withdraws it), so clients watching ``wbik/<ns>/alive/**`` see it go and
come back. The stream joins the router in the solve worker: while that one restarts, the stream
keeps ticking and reconnects by itself, its token re-announced when it does.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from wbik import __version__

from wbik_client import protocol as keyexprs

from .app import AppOptions, _workspace
from .mcaplog.process import LogHub, LogProcess, _child_env
from .mcaplog.records import log_record, log_topic
from .private_link import PrivateLink
from .worker import WorkerConfig, send_config

log = logging.getLogger("wbik.supervisor")

RESTART_DELAYS_S = (0.5, 1.0, 2.0, 4.0, 8.0)
STABLE_S = 30.0          # a worker up this long has its back-off reset
RESTART_WINDOW_S = 60.0
SILENT_S = 10.0          # no heartbeat for this long: the worker hangs, it is killed
START_TIMEOUT_S = 120.0  # a worker's start (imports, robot model, Zenoh session)
STOP_TIMEOUT_S = 15.0
DISPLACED = 5            # run()'s code when another service took the namespace over (wbik serve --take-over)


class ServiceFailed(RuntimeError):
    """The service could not start, or a worker kept failing: the message says which and why.
    ``role`` is the worker's, ``kind`` the exception type that stopped its start (e.g. ``ZError``)
    and ``reason`` its message, when a worker said so."""

    def __init__(self, message: str, *, role: str = "", kind: str = "", reason: str = ""):
        super().__init__(message)
        self.role, self.kind, self.reason = role, kind, reason


@dataclass
class _Worker:
    role: str
    config: WorkerConfig
    proc: subprocess.Popen | None = None
    control: socket.socket | None = None
    ready: bool = False
    started_at: float = 0.0
    last_heard: float = 0.0
    failures: list[float] = field(default_factory=list)
    streak: int = 0                  # failures since it last ran STABLE_S
    restart_at: float | None = None  # when a restart is due
    generation: int = 0
    stopping: bool = False
    fault: dict | None = None        # the last fault/failed event of this incarnation
    info: dict = field(default_factory=dict)       # what its last "ready" said (pid, key, routers reached, ...)
    counters: dict = field(default_factory=dict)   # the latest counters of this incarnation
    totals: dict = field(default_factory=dict)     # summed over ended incarnations

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def add_totals(self) -> None:
        for k, v in self.counters.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                self.totals[k] = self.totals.get(k, 0) + v
        self.counters = {}

    def total(self, key: str) -> int:
        return int(self.totals.get(key, 0) + self.counters.get(key, 0))


class Supervisor:
    """The processes of one ``wbik serve``. ``start()`` (raises :class:`ServiceFailed`), then
    ``run(stop_event)`` until the event is set (returns 0) or the service fails (returns 1), then
    ``close()``."""

    def __init__(self, options: AppOptions, *, max_restarts: int | None = None):
        from wbik.core import load_robot

        if options.stream is not None:
            options.stream.validate()
        self.options = options
        self.max_restarts = options.max_restarts if max_restarts is None else max_restarts
        self.robot = load_robot(options.robot)
        self.namespace = keyexprs.check_robot_name(options.namespace or self.robot.name)
        self.workspace = _workspace(options.workspace)
        self.instance = uuid.uuid4().hex[:12]
        self.key_solve = keyexprs.solve(self.namespace)
        self.stream_options = options.stream
        self.mcap: LogProcess | LogHub | None = None
        self.recovered: list = []
        self.link: PrivateLink | None = None
        self.workers: dict[str, _Worker] = {}
        self.failure: str | None = None
        self.displaced: str | None = None  # why this service stopped: another one took its namespace over
        self._events: queue.Queue = queue.Queue()
        self._closed = False
        self._starting = False
        self._topic = log_topic("/" + keyexprs.namespace(self.namespace))

    @property
    def log_path(self) -> Path | None:
        return self.mcap.path if self.mcap else None

    # -- messages: stderr and the MCAP log -------------------------------------------------------
    def say(self, level: int, text: str, *, stderr: bool = True) -> None:
        """``text`` to stderr (unless ``stderr`` is false) and to ``/wbik/<ns>/log`` in the MCAP log."""
        if stderr:
            log.log(level, "%s", text)
        if self.mcap is not None:
            ns = time.time_ns()
            from foxglove_schemas_protobuf.Log_pb2 import Log

            self.mcap.log(self._topic, Log, log_record(level, text, "wbik.supervisor", ns), ns)

    # -- start -----------------------------------------------------------------------------------
    def start(self) -> None:
        try:
            self._start_log()
            self._start_workers()
        except BaseException:
            self.close()
            raise

    def _start_log(self) -> None:
        o = self.options
        if not (o.log_path or o.log_dir):
            return
        from .mcaplog import default_log_path
        from .mcaplog.recovery import recover_directory, rescue

        if o.log_recover and o.log_dir and not o.log_path:
            self.recovered = recover_directory(o.log_dir)
        elif o.log_recover and o.log_path:
            self.recovered = [r for r in [rescue(o.log_path)] if r is not None]
        path = Path(o.log_path) if o.log_path else default_log_path(o.log_dir)
        writer = {"flush_interval": o.flush_interval, "queue_size": o.log_queue_size,
                  "max_bytes": o.log_max_bytes, "max_duration": o.log_max_duration,
                  "metadata": {"version": __version__, "robot": self.robot.name,
                               "urdf": str(self.robot.urdf_path), "instance": self.instance}}
        visuals = {"robot": o.robot, "prefix": "/" + keyexprs.namespace(self.namespace), "max_rate": o.log_visual_rate,
                   "walk_rate": o.log_walk_visual_rate} if o.log_visuals else None
        if o.log_process is False:  # --log-in-process: the writer on a thread of the supervisor
            self.mcap = LogHub(path, queue_size=o.log_queue_size, writer=writer, visuals=visuals)
        else:
            self.mcap = LogProcess(path, queue_size=o.log_queue_size, writer=writer, visuals=visuals, nice=o.log_nice)

    def _await_log(self) -> None:
        """Until the log's file is open; OSError when it cannot be: a service that promised to log
        every request never serves without its log."""
        if self.mcap is not None and not self.mcap.wait_ready():
            raise getattr(self.mcap, "start_error", None) or OSError("the log writer process did not start")

    def _start_workers(self) -> None:
        from . import security

        o = self.options
        base = {"robot": o.robot, "namespace": self.namespace, "instance": self.instance,
                "zenoh": o.zenoh, "log_path": str(self.log_path) if self.mcap else None,
                "log_queue_size": o.log_queue_size,
                "log_level": logging.getLogger().getEffectiveLevel(), "workspace": self.workspace,
                "cpu_latency_us": o.cpu_latency_us}
        take_over = {"take_over": o.take_over}
        link_auth = False
        if o.zenoh.mode == "router":
            self.link = PrivateLink.create()
            # also checks the config before any process starts
            link_auth = self.link.router_config(o.zenoh, self.namespace)[1]
        self.workers["solve"] = _Worker("solve", WorkerConfig(role="solve", link=self.link, busy_poll_s=o.busy_poll_s,
                                                              zenoh_log=bool(security._AUDIT),
                                                              placement=o.solve_placement, **take_over, **base))
        if self.stream_options is not None:
            self.workers["stream"] = _Worker("stream", WorkerConfig(role="stream", link=self.link, link_auth=link_auth,
                                                                    stream=self.stream_options,
                                                                    placement=o.stream_placement, **base))
        self._starting = True
        try:
            # Every process starts at once and imports what it needs (a second or two each) while the
            # ones before it start; each gets its configuration, and so begins, in order: the writer
            # opens the log, the solve worker its router, then the stream joins that router.
            for w in self.workers.values():
                self._spawn(w, configure=False)
            self._await_log()
            for w in self.workers.values():
                try:  # one that ended while the ones before it started has no control socket left
                    if w.control is not None:
                        send_config(w.control, w.config)
                except OSError:  # it ended just now: its reader reports the end, and it is said below
                    pass
                if not self._await_ready(w, START_TIMEOUT_S):
                    fault = w.fault or {}
                    why = fault.get("error") or self._exit_text(w)
                    tb = fault.get("traceback", "")
                    self.say(logging.ERROR, f"the {w.role} worker could not start: {why}" + (f"\n{tb}" if tb else ""),
                             stderr=False)  # the caller says it in one line
                    raise ServiceFailed(f"the {w.role} worker could not start: {why}", role=w.role,
                                        kind=fault.get("kind", ""), reason=fault.get("reason", why))
        finally:
            self._starting = False

    def _spawn(self, w: _Worker, configure: bool = True) -> None:
        """Start ``w``'s process (a new incarnation) and, unless ``configure`` is false, send its configuration."""
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        log_fd = self.mcap.add_producer() if self.mcap is not None else None
        fds = [child.fileno()] + ([log_fd] if log_fd is not None else [])
        argv = [sys.executable, "-m", "wbik.server.worker", w.role,
                str(child.fileno())] + ([str(log_fd)] if log_fd is not None else [])
        try:
            w.proc = subprocess.Popen(argv, env=_child_env(), pass_fds=fds, stdin=subprocess.DEVNULL)
        finally:
            child.close()
            if log_fd is not None:
                os.close(log_fd)
        w.generation += 1
        w.control, w.ready, w.fault, w.stopping = parent, False, None, False
        w.started_at = w.last_heard = time.monotonic()
        w.restart_at = None
        if configure:
            send_config(parent, w.config)
        threading.Thread(target=self._read, args=(w, parent, w.generation),
                         name=f"wbik-supervise-{w.role}", daemon=True).start()

    def _read(self, w: _Worker, sock: socket.socket, generation: int) -> None:
        """The worker's control lines, as events on the supervisor's queue; ("eof",) at the end."""
        buf = b""
        try:
            while True:
                data = sock.recv(65536)
                if not data:
                    break
                buf += data
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    try:
                        self._events.put((w, generation, json.loads(line)))
                    except ValueError:
                        pass
        except OSError:
            pass
        self._events.put((w, generation, {"event": "eof"}))

    def _handle(self, w: _Worker, generation: int, ev: dict) -> None:
        if generation != w.generation:
            return  # a line of an incarnation already dealt with
        kind = ev.get("event")
        w.last_heard = time.monotonic()
        if kind == "ready":
            w.ready = True
            w.info = {k: v for k, v in ev.items() if k != "event"}
            if w.generation > 1:
                self.say(logging.WARNING, f"{w.role} worker restarted (pid {ev.get('pid')})")
        elif kind in ("heartbeat", "stats"):
            w.counters = {k: v for k, v in ev.items() if k != "event"}
        elif kind == "displaced":
            w.fault = ev
            if self.displaced is None:
                self.displaced = (f"{keyexprs.namespace(self.namespace)} was taken over by another wbik service "
                                  f"(instance {ev.get('by')}, started with --take-over): this one stopped streaming "
                                  "setpoints")
                self.say(logging.WARNING, self.displaced, stderr=False)  # `wbik serve` says it in one line
        elif kind in ("fault", "failed"):
            w.fault = ev
            w.counters = {k: v for k, v in ev.items() if k not in ("event", "error", "traceback")} or w.counters
        elif kind == "eof":
            self._ended(w)

    def _await_ready(self, w: _Worker, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not w.ready and time.monotonic() < deadline:
            try:
                self._handle(*self._events.get(timeout=0.2))
            except queue.Empty:
                if w.proc.poll() is not None and w.control is None:
                    break
            if w.control is None:  # it ended before becoming ready
                return False
        return w.ready

    def _exit_text(self, w: _Worker) -> str:
        rc = w.proc.returncode if w.proc is not None else None
        if rc is None:
            return "it is not answering"
        if rc < 0:
            try:
                return f"killed by {signal.Signals(-rc).name}"
            except ValueError:
                return f"killed by signal {-rc}"
        return f"exit code {rc}"

    def _ended(self, w: _Worker) -> None:
        """The worker's control socket closed: it exited (or is about to)."""
        try:
            w.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            w.proc.kill()
            w.proc.wait()
        w.control.close()
        w.control = None
        w.add_totals()
        if w.stopping or self._starting or self.displaced is not None:
            return  # asked for, start() reports it, or another service owns the robot now: no restart
        now = time.monotonic()
        why = self._exit_text(w)
        if w.fault:
            detail = w.fault.get("error", "")
            tb = w.fault.get("traceback", "")
            self.say(logging.ERROR, f"{w.role} worker died ({why}): {detail}" + (f"\n{tb}" if tb else ""))
        else:
            self.say(logging.ERROR, f"{w.role} worker died ({why})")
        if now - w.started_at >= STABLE_S:
            w.streak = 0
        w.failures = [t for t in w.failures if now - t < RESTART_WINDOW_S] + [now]
        if len(w.failures) > self.max_restarts:
            error = f": {w.fault['error']}" if w.fault and w.fault.get("error") else ""
            self.failure = (f"the {w.role} worker failed {len(w.failures)} times in {RESTART_WINDOW_S:.0f} s "
                            f"(last: {why}{error})")
            return
        delay = RESTART_DELAYS_S[min(w.streak, len(RESTART_DELAYS_S) - 1)]
        w.streak += 1
        w.restart_at = now + delay
        w.ready = False
        self.say(logging.WARNING, f"restarting the {w.role} worker in {delay:g} s")

    # -- run -------------------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> int:
        """Watch the workers until ``stop`` is set (0), the service fails (1, ``failure`` says why) or
        another one takes its namespace over (DISPLACED, ``displaced`` says so)."""
        while not stop.is_set() and self.failure is None and self.displaced is None:
            due = [w.restart_at for w in self.workers.values() if w.restart_at is not None]
            wait = 1.0 if not due else min(1.0, max(0.05, min(due) - time.monotonic()))
            try:
                self._handle(*self._events.get(timeout=wait))
            except queue.Empty:
                pass
            now = time.monotonic()
            for w in self.workers.values():
                if w.control is not None and now - w.last_heard > SILENT_S:
                    self.say(logging.ERROR,
                             f"{w.role} worker silent for {now - w.last_heard:.0f} s (pid {w.pid}): killed")
                    w.fault = {"error": f"no heartbeat for {now - w.last_heard:.0f} s"}
                    w.proc.kill()
                    w.last_heard = now  # its EOF follows
                if w.restart_at is not None and now >= w.restart_at and not stop.is_set():
                    if w.role == "stream" and not self.workers["solve"].ready:
                        continue  # it joins the solve worker's router: wait for that one
                    self._spawn(w)
        if self.failure is not None:
            self.say(logging.CRITICAL, f"{self.failure}; stopping the service")
            return 1
        return DISPLACED if self.displaced is not None else 0

    # -- stop ------------------------------------------------------------------------------------
    def _stop_worker(self, w: _Worker) -> None:
        if w.control is None:
            return
        w.stopping = True
        try:
            w.control.shutdown(socket.SHUT_WR)  # EOF: stop
        except OSError:
            pass
        deadline = time.monotonic() + STOP_TIMEOUT_S
        while w.control is not None and time.monotonic() < deadline:
            try:
                self._handle(*self._events.get(timeout=0.2))
            except queue.Empty:
                pass
        if w.control is not None:
            log.warning("the %s worker did not stop within %g s: killed", w.role, STOP_TIMEOUT_S)
            w.proc.kill()
            self._ended(w)

    def requests(self) -> int:
        w = self.workers.get("solve")
        return w.total("requests") if w else 0

    def close(self) -> None:
        """Stop the workers (the stream first), finish the log. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for role in ("stream", "solve"):
            if role in self.workers:
                self._stop_worker(self.workers[role])
        dropped = sum(w.total("log_dropped") for w in self.workers.values())
        if self.mcap is not None:
            n = self.requests()
            self.say(logging.INFO, f"stopped after {n} request{'' if n == 1 else 's'}")
            stats = self.mcap.close()
            stats.dropped += dropped
            log.info("log %s: %d messages written, %d dropped", stats.path, stats.written, stats.dropped)
        if self.link is not None:
            self.link.remove()
