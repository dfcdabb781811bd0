"""The solve service: decode → validate → core → encode → reply, with the MCAP log as a tap.

:class:`SolveHandler` is the request path alone (bytes in, bytes out, no transport), so tests and
benchmarks drive it directly. One :class:`IKService` puts a handler on an open Zenoh session:
queries arrive on a channel and are answered in order by a worker thread, so a slow solve never
stalls Zenoh's own threads. A bad request gets a typed ``reply_err`` (an ErrorReply) and the
service goes on.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
import uuid
from dataclasses import dataclass

import zenoh

from wbik.core import Robot, solve
from wbik.v1 import solve_pb2

from wbik_client import protocol as keyexprs
from wbik_client.protocol import receive

from . import codec
from .cpu_latency import CpuLatency
from .errors import Code, RequestError
from .info import InfoHandler
from .mcaplog import McapLog
from .undeclare import undeclare

log = logging.getLogger("wbik.service")


@dataclass
class ServiceStats:
    requests: int = 0
    replies: int = 0          # solved requests (counted before the answer is sent)
    errors: int = 0           # refused requests (counted before the error is sent)
    reply_failures: int = 0   # answers of either kind that could not be sent (query.reply raised)
    polled: int = 0           # waits for a request that began with a busy poll


def _stamp_ns(req: solve_pb2.SolveRequest | None) -> int | None:
    return codec.stamp_ns(req) if req is not None else None


class SolveHandler:
    """The request path of one robot: payload bytes → SolveReply or ErrorReply bytes, MCAP taps beside it."""

    def __init__(self, robot: Robot, mcap: McapLog | None = None, *, topic: str | None = None, workspace=None):
        self.robot = robot
        self.mcap = mcap
        self.workspace = workspace  # a server.workspace.WorkspaceBox, or None: no fence
        self._topic = topic or f"/{keyexprs.solve(robot.name)}"
        self.options_memo = codec.OptionsMemo()
        self.encoder = codec.ReplyEncoder(robot)

    # -- the request path ---------------------------------------------------------------------
    def handle(self, payload: bytes, recv_ns: int, taps: list | None = None) -> tuple[bool, bytes]:
        """Answer one request payload: ``(True, SolveReply bytes)`` or ``(False, ErrorReply bytes)``.

        With ``taps`` (a list), the MCAP entries are appended to it instead of logged, so the caller
        can log them after the reply has left: the tap then costs the client nothing.
        """
        req = None
        try:
            req = codec.decode_request(payload)
            stamp = _stamp_ns(req) if self.mcap is not None else None
            self._tap("request", solve_pb2.SolveRequest, payload, recv_ns, stamp, taps)
            problem, note = codec.request_to_problem(self.robot, req, self.options_memo)
            if self.workspace is not None:
                self._check_workspace(problem, req.request_id)
            result = solve(self.robot, problem)  # on this thread's solver for the problem's layout
            out = self.encoder.encode(req, result, note)
            if self.mcap is not None:
                self._tap("reply", solve_pb2.SolveReply, out, time.time_ns(), stamp, taps)
            return True, out
        except RequestError as err:
            if req is not None and not err.request_id:
                err.request_id = req.request_id
            return False, self._error(err, req, taps)
        except Exception as exc:  # a bug: report it as INTERNAL and keep serving
            log.error("internal error on request %s: %s", getattr(req, "request_id", "?"), traceback.format_exc())
            err = RequestError(Code.ERROR_CODE_INTERNAL, f"{type(exc).__name__}: {exc}",
                               request_id=getattr(req, "request_id", ""))
            return False, self._error(err, req, taps)

    def _check_workspace(self, problem, rid: str) -> None:
        from .workspace import OutsideWorkspace

        try:
            self.workspace.check(self.robot, problem)
        except OutsideWorkspace as exc:
            raise RequestError(Code.ERROR_CODE_OUTSIDE_WORKSPACE, str(exc),
                               f"feet[{exc.index}].position", rid) from None

    def _error(self, err: RequestError, req, taps: list | None = None) -> bytes:
        out = err.to_proto().SerializeToString()
        self._tap("error", solve_pb2.ErrorReply, out, time.time_ns(), _stamp_ns(req), taps)
        return out

    def _tap(self, kind: str, cls, data: bytes, log_ns: int, publish_ns: int | None, taps: list | None = None) -> None:
        if self.mcap is not None:
            entry = (f"{self._topic}/{kind}", cls, data, log_ns, publish_ns)
            if taps is None:
                self.mcap.log(*entry)
            else:
                taps.append(entry)


DEFAULT_BUSY_POLL_S = 0.001


class IKService:
    """One robot's solve queryable and liveliness token on a Zenoh session, served by a worker thread.

    Between requests the worker busy-polls the query channel for ``busy_poll_s`` (default 1 ms)
    before it blocks on it. A client that asks again within that window (a control loop at
    ≥ 1 kHz, or back-to-back requests) finds a worker that is running and a CPU that is awake:
    on a VM a CPU left idle for a few hundred microseconds is halted, and waking it and refilling
    its caches cost more than the solve itself. The poll gives up the GIL at every turn, so the
    log writer and the stream loop are not held up; 0 turns it off (see ``wbik_client.protocol.receive``).
    An idle worker polls only once, for that window after its last request: then it sleeps in ``recv``.
    A client that asks at a steady rate slower than that (200 Hz: every 5 ms) would only have the
    poll burn a CPU the loop and the client need, so the worker polls only when the last request
    came within the window of the reply before it.

    Faults: a reply that cannot be sent (``query.reply`` raising) is logged with its traceback and
    counted in ``stats.reply_failures``; the worker goes on. A failure to receive while serving
    ends the worker: it is logged with its traceback, the liveliness token is withdrawn (clients
    stop seeing the service) and ``on_fault(traceback)`` is called (in ``wbik serve`` the solve
    worker process then exits and its supervisor restarts it); ``failed`` holds the traceback.
    """

    def __init__(self, session: zenoh.Session, robot: Robot, mcap: McapLog | None = None, *,
                 instance: str | None = None, namespace: str | None = None, workspace=None,
                 busy_poll_s: float = DEFAULT_BUSY_POLL_S, on_fault=None, cpu_latency: CpuLatency | None = None):
        self.session = session
        self.cpu_latency = cpu_latency  # touched on every request: the CPUs stay awake while it serves
        self.busy_poll_s = max(0.0, float(busy_poll_s))
        self.robot = robot
        self.mcap = mcap
        self.instance = instance or uuid.uuid4().hex[:12]
        self.stats = ServiceStats()
        self.failed: str | None = None
        self._on_fault = on_fault
        # The key-expression chunk wbik/<namespace>/...: the robot's name unless several robots of the
        # same model share one Zenoh network (a fleet), each then under its own namespace.
        name = keyexprs.check_robot_name(namespace or robot.name)
        self.namespace = name
        self.key_solve = keyexprs.solve(name)
        self.handler = SolveHandler(robot, mcap, topic=f"/{self.key_solve}", workspace=workspace)
        self.handle = self.handler.handle
        self._queryable = session.declare_queryable(self.key_solve)
        # a fixed reply, on Zenoh's thread
        self._info = session.declare_queryable(keyexprs.info(name), InfoHandler(robot, name).on_query)
        self._token = session.liveliness().declare_token(keyexprs.alive(name, self.instance))
        self._stopping = threading.Event()
        self._last_warning = -1e9
        self._worker = threading.Thread(target=self._serve, name=f"wbik-solve-{name}", daemon=True)
        self._worker.start()
        log.info("serving %s (instance %s)", self.key_solve, self.instance)

    def _serve(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # the worker is dead: say why, withdraw the token, tell the owner
            tb = traceback.format_exc()
            self.failed = f"{type(exc).__name__}: {exc}\n{tb}"
            log.error("solve worker of %s died: %s", self.key_solve, tb)
            self._withdraw()
            if self._on_fault is not None:
                self._on_fault(self.failed)

    def _loop(self) -> None:
        # Block on the channel itself, not on the Queryable: a recv() on the Queryable holds a borrow
        # of it, so close() could not undeclare it ("Already borrowed") and this thread never woke.
        channel = self._queryable.handler
        window = self.busy_poll_s
        gap = 0.0  # from the last reply to the next request; 0 at first: poll after the first request
        replied = time.perf_counter()
        while not self._stopping.is_set():
            poll = window if gap <= window else 0.0
            self.stats.polled += poll > 0
            try:
                query = receive(channel, poll)
            except zenoh.ZError:
                if self._stopping.is_set():  # the queryable was undeclared (channel closed): we are shutting down
                    return
                raise
            gap = time.perf_counter() - replied
            if self.cpu_latency is not None:
                self.cpu_latency.touch()
            taps: list = []
            with query:
                recv_ns = time.time_ns()
                payload = query.payload.to_bytes() if query.payload is not None else b""
                self.stats.requests += 1
                ok, out = self.handle(payload, recv_ns, taps)
                # Counted before the answer leaves, so a client holding its answer finds it counted.
                if ok:
                    self.stats.replies += 1
                else:
                    self.stats.errors += 1
                try:
                    if ok:
                        query.reply(self.key_solve, out)
                    else:
                        query.reply_err(out)
                except Exception:  # this request's answer is lost; the next one may go through
                    self.stats.reply_failures += 1
                    self._warn(f"could not send the answer to a request on {self.key_solve} "
                               f"({self.stats.reply_failures} so far)")
            # The reply is on its way: only now wake the log writer (it competes for the GIL).
            for entry in taps:
                self.mcap.log(*entry)
            replied = time.perf_counter()

    def _warn(self, text: str) -> None:
        """Log ``text`` with the current traceback, at most once a second."""
        now = time.monotonic()
        if now - self._last_warning >= 1.0:
            self._last_warning = now
            log.error("%s\n%s", text, traceback.format_exc())

    @property
    def loop_thread(self) -> threading.Thread:
        """The thread that serves the queries."""
        return self._worker

    def _withdraw(self) -> None:
        token, self._token = self._token, None
        undeclare(token)

    def close(self) -> None:
        if self._stopping.is_set():
            return
        self._stopping.set()
        self._withdraw()
        undeclare(self._info, self._queryable)
        self._worker.join(timeout=5)
