"""A worker process of ``wbik serve``: the solve server or the walking stream, watched by its supervisor.

``python -m wbik.server.worker ROLE CONTROL_FD [LOG_FD]`` is started by
:class:`~wbik.server.supervisor.Supervisor`, never by hand. ``CONTROL_FD`` is one end of a Unix
socket pair: the supervisor sends one :class:`WorkerConfig` (pickled, length-prefixed), and
closing its end tells the worker to stop. The worker answers with JSON lines:

* ``{"event": "ready", ...}`` once it serves (its liveliness token is declared; the solve worker
  adds how many routers its session reached);
* ``{"event": "heartbeat", ...counters}`` every ``HEARTBEAT_S``, while its loop is healthy;
* ``{"event": "failed", "error": ..., "kind": ..., "reason": ..., "traceback": ...}`` when it could
  not start (then it exits with code 2; ``kind`` is the exception's type, e.g. ``ZError``);
* ``{"event": "fault", "error": ..., "traceback": ...}`` when its loop died or stalled (exit 3);
* ``{"event": "displaced", "by": instance, ...}`` when another service took its namespace over
  (``wbik serve --take-over``, :mod:`.ownership`): its loop stopped at once (exit 4);
* ``{"event": "stats", ...}`` after a clean stop (exit 0).

``LOG_FD`` is a pipe into the log's writer process (``LogSender``); the worker's warnings and
errors go there too, as ``foxglove.Log`` on ``/wbik/<ns>/log``.

Roles:

* ``solve``: opens the session as the user configured it — by default the embedded Zenoh router,
  plus the private Unix-socket link for the other processes — and runs an :class:`IKService`;
* ``stream``: joins that router over the private link (or opens the user's session when the
  service joins an external router) and runs a :class:`StreamService`.

Signals: SIGINT is ignored (Ctrl-C reaches the whole process group; the supervisor stops the
workers in order), SIGTERM stops the worker cleanly, and the worker gets SIGTERM when the
supervisor dies (Linux ``PR_SET_PDEATHSIG``; the control socket's end of file does the same).
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import signal
import socket
import struct
import sys
import threading
import traceback
from dataclasses import dataclass, field
from typing import Any

from . import ownership
from .cpu_latency import CpuLatency
from .placement import Placement, pin_process, raise_priority
from .private_link import PrivateLink
from .service import DEFAULT_BUSY_POLL_S
from .stream import StreamOptions
from .zenoh_config import ZenohOptions

log = logging.getLogger("wbik.worker")

HEARTBEAT_S = 1.0
STALL_S = 2.0  # the stream: no tick for this long beyond its period is a stalled loop
_LEN = struct.Struct("<I")


@dataclass
class WorkerConfig:
    role: str                                  # "solve" or "stream"
    robot: str
    namespace: str
    instance: str                              # the service instance: its liveliness tokens are
                                               # wbik/<ns>/alive/<instance>[/stream]
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    link: PrivateLink | None = None            # the router's private link (None: the service joins an external router)
    link_auth: bool = False                    # the router authenticates: clients of the link present the internal user
    log_path: str | None = None                # for messages only: the log's first file
    log_queue_size: int = 65536
    busy_poll_s: float = DEFAULT_BUSY_POLL_S
    workspace: Any = None                      # a WorkspaceBox, or None
    stream: StreamOptions | None = None
    log_level: int = logging.WARNING
    zenoh_log: bool = False                    # start Zenoh's own logger (``--acl-audit``: fd 1 is the audit file)
    placement: Placement = field(default_factory=Placement)  # CPUs of the process, real-time priority of its loop
    cpu_latency_us: int | None = None          # the CPU wake-up latency asked while busy (cpu_latency.py); None: none
    take_over: bool = False                    # the solve worker: take the namespace over from a live service


# -- the control socket ------------------------------------------------------------------------
def send_config(sock: socket.socket, config: WorkerConfig) -> None:
    data = pickle.dumps(config)
    sock.sendall(_LEN.pack(len(data)) + data)


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        part = sock.recv(n - len(buf))
        if not part:
            raise EOFError("the supervisor closed the control socket")
        buf += part
    return buf


def recv_config(sock: socket.socket) -> WorkerConfig:
    (n,) = _LEN.unpack(_recv_exact(sock, _LEN.size))
    return pickle.loads(_recv_exact(sock, n))


def _die_with_parent() -> None:
    """SIGTERM when the supervisor dies (Linux); elsewhere the control socket's EOF does it."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


class Worker:
    def __init__(self, config: WorkerConfig, control: socket.socket, log_fd: int | None):
        self.config = config
        self.control = control
        self.log_fd = log_fd
        self.stop = threading.Event()      # a clean stop (the supervisor, SIGTERM) or a fault: the main thread wakes
        self.fault: tuple[str, str] | None = None
        self._send_lock = threading.Lock()
        self.mcap = None
        self.session = None
        self.part = None                   # the IKService or StreamService
        self.cpu_latency: CpuLatency | None = None
        self.displaced_by: str | None = None  # the instance that took the namespace over
        self._ownership: list = []         # the take-over token (if any) and the watch on others' take-overs
        self._closer: threading.Thread | None = None  # stops the stream's loop at once when displaced
        self.owner_checked = True          # False: no router was reached to ask for another live service

    # -- messages to the supervisor ------------------------------------------------------------
    def send(self, event: str, **info) -> None:
        line = (json.dumps({"event": event, **info}, default=str) + "\n").encode()
        with self._send_lock:
            try:
                self.control.sendall(line)
            except OSError:  # the supervisor is gone: we are stopping anyway
                self.stop.set()

    def _read_control(self) -> None:
        try:
            while self.control.recv(4096):
                pass
        except OSError:
            pass
        self.stop.set()  # EOF: the supervisor asks us to stop (or died)

    def on_displaced(self, other: str) -> None:
        """Another service took the namespace over (called on Zenoh's thread): the loop stops at once."""
        if self.displaced_by is None:
            self.displaced_by = other
            if self.part is not None and self.config.role == "stream":
                # off Zenoh's thread (close undeclares): the loop sees its stop flag within a tick
                self._closer = threading.Thread(target=self.part.close, name="wbik-worker-displaced", daemon=True)
                self._closer.start()
            self.stop.set()

    def on_fault(self, text: str) -> None:
        """The loop died (called on its thread): the main thread reports it and exits."""
        reason, _, tb = text.partition("\n")
        self.fault = (reason, tb)
        self.stop.set()

    # -- life ------------------------------------------------------------------------------------
    def start(self) -> dict:
        import zenoh

        from wbik.core import load_robot

        from wbik_client import protocol

        from .mcaplog.process import LogSender
        from .mcaplog.records import LogRecordChannel, log_topic

        c = self.config
        pin_process(c.placement.cpus)  # before any thread starts: they all inherit it
        if c.zenoh_log:
            zenoh.init_log_from_env_or("error")
        if self.log_fd is not None:
            self.mcap = LogSender(self.log_fd, c.log_path or "", queue_size=c.log_queue_size)
            logging.getLogger("wbik").addHandler(LogRecordChannel(self.mcap,
                                                                  log_topic("/" + protocol.namespace(c.namespace))))
        robot = load_robot(c.robot)
        if c.cpu_latency_us is not None:
            self.cpu_latency = CpuLatency(c.cpu_latency_us, name=f"the {c.role} worker")
        if c.role == "solve":
            from .service import IKService

            conf = c.link.router_config(c.zenoh, c.namespace)[0] if c.link is not None else c.zenoh.to_config()
            self.session = zenoh.open(conf)
            self._own_namespace()
            self.part = IKService(self.session, robot, self.mcap, instance=c.instance,
                                  namespace=c.namespace, workspace=c.workspace,
                                  busy_poll_s=c.busy_poll_s, on_fault=self.on_fault, cpu_latency=self.cpu_latency)
            raise_priority(self.part.loop_thread.native_id, c.placement.priority, "the solve worker's thread")
            return {"key": self.part.key_solve, "routers": len(list(self.session.info.routers_zid())),
                    "owner_checked": self.owner_checked}
        if c.role == "stream":
            from .stream import StreamService

            if c.link is not None:
                conf = c.link.client_config(c.link_auth)
            else:  # the service joins an external router: as the user configured it, but listening nowhere (the solve
                   # worker listens, if asked)
                conf = c.zenoh.to_config()
                conf.insert_json5("listen/endpoints", "[]")
            self.session = zenoh.open(conf)
            self._ownership.append(ownership.watch(self.session, c.namespace, c.instance, self.on_displaced))
            self.part = StreamService(self.session, robot, self.mcap, namespace=c.namespace,
                                      options=c.stream, instance=c.instance, on_fault=self.on_fault,
                                      cpu_latency=self.cpu_latency)
            self.part.workspace = c.workspace
            raise_priority(self.part.loop_thread.native_id, c.placement.priority, "the walking loop")
            return {"key": self.part.key_joints}
        raise ValueError(f"unknown worker role {c.role!r}")

    def _own_namespace(self) -> None:
        """The solve worker, before its token: no other live service on the namespace, or it gave way
        (``take_over``); then the watch for a later take-over by another one. OwnerConflict otherwise."""
        import zenoh

        c = self.config
        joins = bool(c.zenoh.connect) or c.zenoh.mode != "router"  # else: its own router, which the others join
        asker = self.session
        if c.zenoh.mode == "peer":
            # A peer joined to a router neither sees the liveliness tokens of the other peers on it nor
            # shows them its own; a client session on the same routers does both.
            conf = c.zenoh.to_config()
            conf.insert_json5("mode", '"client"')
            conf.insert_json5("listen/endpoints", "[]")
            try:
                asker = zenoh.open(conf)
            except zenoh.ZError:  # no router to join yet: the peer goes on retrying, unchecked
                self.owner_checked = False
                self._ownership.append(ownership.watch(self.session, c.namespace, c.instance, self.on_displaced))
                return
        token = None
        try:
            token = ownership.claim(asker, c.namespace, c.instance, c.take_over, joins=joins)
        except ownership.Unchecked:
            self.owner_checked = False
        except BaseException:
            if asker is not self.session:
                asker.close()
            raise
        if token is not None:
            self._ownership.append(token)
            if asker is not self.session:
                self._ownership.append(asker)  # holds the token: closed with the worker
        elif asker is not self.session:
            asker.close()
        self._ownership.append(ownership.watch(self.session, c.namespace, c.instance, self.on_displaced))

    def counters(self) -> dict:
        p = self.part
        if p is None:
            return {}
        if self.config.role == "solve":
            s = p.stats
            out = {"requests": s.requests, "replies": s.replies, "errors": s.errors, "reply_failures": s.reply_failures}
        else:
            out = p.counters()
            out["idle"] = p.idle
        out["log_dropped"] = self.mcap.stats.dropped if self.mcap is not None else 0
        return out

    def stalled(self) -> str | None:
        p = self.part
        return p.stalled(STALL_S) if self.config.role == "stream" and p is not None else None

    def close(self, timeout: float = 10.0) -> None:
        if self._closer is not None:
            self._closer.join(timeout)
        if self.part is not None:
            try:
                self.part.close()
            except Exception:
                log.exception("stopping the %s worker", self.config.role)
        if self.cpu_latency is not None:
            self.cpu_latency.close()
        for handle in self._ownership:  # tokens, subscribers, and the session that holds a take-over token
            try:
                handle.close() if isinstance(handle, type(self.session)) else handle.undeclare()
            except Exception:
                pass
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass
        if self.mcap is not None:
            self.mcap.close(timeout)

    def run(self) -> int:
        try:
            info = self.start()
        except Exception as exc:
            # no line of its own: the supervisor logs it (with this traceback) and `wbik serve` says it in one line
            self.send("failed",
                      error=f"{type(exc).__name__}: {exc}" if not str(exc).startswith(type(exc).__name__) else str(exc),
                      kind=type(exc).__name__, reason=str(exc), traceback=traceback.format_exc())
            self.close(2.0)
            return 2
        threading.Thread(target=self._read_control, name="wbik-worker-control", daemon=True).start()
        self.send("ready", pid=os.getpid(), **info)
        while not self.stop.wait(HEARTBEAT_S):
            why = self.stalled()
            if why:
                stack = _stack_of(self.part.loop_thread)
                log.error("the %s loop stalled (%s); where it is:\n%s", self.config.role, why, stack)
                self.fault = (f"stalled: {why}", stack)
                break
            self.send("heartbeat", **self.counters())
        if self.displaced_by is not None:
            self.close(2.0)
            self.send("displaced", by=self.displaced_by, **self.counters())
            return 4
        if self.fault is not None:
            reason, tb = self.fault
            self.send("fault", error=reason, traceback=tb, **self.counters())
            self.close(2.0)
            return 3
        self.close()
        self.send("stats", **self.counters())
        return 0


def _stack_of(thread: threading.Thread) -> str:
    frame = sys._current_frames().get(thread.ident)
    return "".join(traceback.format_stack(frame)) if frame is not None else "(the thread is gone)"


def _import_for(role: str) -> None:
    """Import what ``role`` runs on before the configuration arrives: the supervisor starts every
    process at once and configures them one after the other, so these imports (a second or two)
    overlap with the start of the process before. A module that fails to import is left alone here:
    :meth:`Worker.start` imports it again and reports why it failed."""
    import importlib

    # the solve worker also takes the QP solvers that the core imports on first use: a first request
    # asking for osqp or a qpsolvers backend should not wait half a second for their import
    serving = ("wbik.server.service", "wbik.core.backends.qpsolvers_backend", "scipy.sparse", "scipy.optimize")
    for name in ("zenoh", "wbik.core.robot", "wbik.server.mcaplog.process",
                 *(serving if role == "solve" else ("wbik.server.stream",))):
        try:
            importlib.import_module(name)
        except Exception:  # reported by start(), with its traceback
            continue


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    role, control_fd = argv[0], int(argv[1])
    log_fd = int(argv[2]) if len(argv) > 2 else None
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    _import_for(role)
    control = socket.socket(fileno=control_fd)
    try:
        config = recv_config(control)
    except (EOFError, OSError):
        return 2
    logging.basicConfig(level=config.log_level, format=f"%(asctime)s wbik {role} worker: %(levelname)s %(message)s")
    worker = Worker(config, control, log_fd)
    signal.signal(signal.SIGTERM, lambda *_: worker.stop.set())
    code = worker.run()
    control.close()
    return code


if __name__ == "__main__":
    sys.exit(main())
