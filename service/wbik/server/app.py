"""Assemble a running service: Zenoh session (embedded router by default), MCAP log, IKService."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from wbik import __version__
from wbik.core import load_robot

from wbik_client import protocol as keyexprs

from .cpu_latency import CpuLatency
from .mcaplog import McapLog, default_log_path
from .mcaplog.process import LogProcess
from .mcaplog.recovery import RecoveryReport, recover_directory, rescue
from .mcaplog.visuals import VisualChannels
from .placement import Placement
from .service import DEFAULT_BUSY_POLL_S, IKService
from .stream import StreamOptions, StreamService
from .zenoh_config import ZenohOptions

log = logging.getLogger("wbik.app")


@dataclass
class AppOptions:
    robot: str = "go1"
    namespace: str | None = None          # key-expression namespace wbik/<namespace>/...; default the robot's name
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    log_dir: str | None = "logs"          # None disables the MCAP log
    log_path: str | None = None           # explicit file instead of logs/<start time>.mcap
    flush_interval: float = 0.1          # seconds between chunk flushes: the most a SIGKILL can lose
    log_max_bytes: int | None = None      # rotate to NAME.001.mcap, ... when a file reaches this size
    # ... or after this many seconds (None: never). A file's summary index (MCAP's chunk index, ~1.2 kB
    # per chunk, ten chunks a second while busy) is held in memory until the file is finished: a
    # new file every hour bounds it (~40 MiB) where one endless file grew without end.
    log_max_duration: float | None = 3600.0
    log_queue_size: int = 65536           # messages waiting for the writer; beyond that they are dropped and counted
    log_visuals: bool = True              # Foxglove channels (/tf, /joint_states, targets, scene, /robot_description)
    log_visual_rate: float = 10.0         # at most this many visual updates per second of log time (0: every reply)
    log_walk_visual_rate: float = 50.0    # the walking stream's /tf, /joint_states: updates per s of log time (0: all)
    log_recover: bool = True              # on start, recover unfinished logs left in log_dir by an earlier run
    # Write the log (and its visual channels) in a writer process of its own, off this process's GIL
    # (mcaplog/process.py). None: yes for a service that owns its session (``wbik serve``), no for
    # one of several services sharing a session in one process (a fleet: one writer thread each,
    # rather than a ~120 MiB writer process per robot).
    log_process: bool | None = None
    # The writer process's nice value. A positive one makes it yield the CPUs to the service and its
    # clients when they compete: in A/B runs here the round-trip p99 fell by ~250 µs but the p50 rose
    # by 6–15 %, so the default is 0. If the writer falls behind, messages are dropped and counted.
    log_nice: int = 0
    stream: StreamOptions | None = None   # the walking control loop (cmd/base → joints, state); None: off
    workspace: str | None = None          # JSON file of per-foot workspace boxes (server/workspace.py); None: no fence
    # the solve worker polls this long for the next query before it sleeps (0: off)
    busy_poll_s: float = DEFAULT_BUSY_POLL_S
    # wbik serve: failures of one worker process within a minute before the service goes down
    max_restarts: int = 5
    # wbik serve: the CPUs of each worker process and the real-time priority of its loop (placement.py)
    solve_placement: Placement = field(default_factory=Placement)
    stream_placement: Placement = field(default_factory=Placement)
    # the CPU wake-up latency (µs) each worker asks of Linux while it is busy (cpu_latency.py); None: none asked
    cpu_latency_us: int | None = None
    # wbik serve: take the namespace over from a live service on it (ownership.py); without: refuse to start
    take_over: bool = False


def _workspace(spec):
    """AppOptions.workspace: a path to a JSON file, a WorkspaceBox, or None."""
    if spec is None:
        return None
    from .workspace import WorkspaceBox

    return spec if isinstance(spec, WorkspaceBox) else WorkspaceBox.load(spec)


class ServiceApp:
    """Owns a session, a log and one service; ``close()`` finishes the log cleanly."""

    def __init__(self, options: AppOptions, session: zenoh.Session | None = None):
        self.options = options
        self.robot = load_robot(options.robot)
        self._own_session = session is None
        self.session = session if session is not None else zenoh.open(options.zenoh.to_config())
        self.mcap: McapLog | LogProcess | None = None
        self.service: IKService | None = None
        self.stream: StreamService | None = None
        self.cpu_latency: CpuLatency | None = None
        self.recovered: list[RecoveryReport] = []
        self._closed = False
        try:
            self._start(options)
        except BaseException:
            # a bad log path, workspace file or stream option: leave no writer process or session behind
            self.close()
            raise

    def _start(self, options: AppOptions) -> None:
        if options.log_path or options.log_dir:
            if options.log_recover and options.log_dir and not options.log_path:
                self.recovered = recover_directory(options.log_dir)
            elif options.log_recover and options.log_path:
                self.recovered = [r for r in [rescue(options.log_path)] if r is not None]
            path = Path(options.log_path) if options.log_path else default_log_path(options.log_dir)
            writer = {"flush_interval": options.flush_interval, "queue_size": options.log_queue_size,
                      "max_bytes": options.log_max_bytes, "max_duration": options.log_max_duration,
                      "metadata": {"version": __version__, "robot": self.robot.name, "urdf": str(self.robot.urdf_path)}}
            prefix = "/" + keyexprs.namespace(keyexprs.check_robot_name(options.namespace or self.robot.name))
            if options.log_process if options.log_process is not None else self._own_session:
                visuals = {"robot": options.robot, "prefix": prefix, "max_rate": options.log_visual_rate,
                           "walk_rate": options.log_walk_visual_rate} if options.log_visuals else None
                self.mcap = LogProcess(path, queue_size=options.log_queue_size,
                                       writer=writer, visuals=visuals, nice=options.log_nice)
                if not self.mcap.wait_ready():  # a service that promised a log never serves without it
                    raise self.mcap.start_error or OSError("the log writer process did not start")
            else:
                self.mcap = McapLog(path, **writer)
                if options.log_visuals:
                    VisualChannels(self.robot, self.mcap, prefix=prefix, max_rate=options.log_visual_rate,
                                   walk_rate=options.log_walk_visual_rate)
        # one request for the process: the solve worker and the loop both touch it
        self.cpu_latency = CpuLatency(options.cpu_latency_us) if options.cpu_latency_us is not None else None
        self.service = IKService(self.session, self.robot, self.mcap, namespace=options.namespace,
                                 workspace=_workspace(options.workspace), busy_poll_s=options.busy_poll_s,
                                 cpu_latency=self.cpu_latency)
        if options.stream is not None:
            self.stream = StreamService(self.session, self.robot, self.mcap, namespace=self.service.namespace,
                                        options=options.stream, instance=self.service.instance,
                                        cpu_latency=self.cpu_latency)
            self.stream.workspace = self.service.handler.workspace

    @property
    def log_path(self) -> Path | None:
        return self.mcap.path if self.mcap else None

    def close(self) -> None:
        """Stop serving, finish the log, close the session. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.stream is not None:
            self.stream.close()
        if self.service is not None:
            self.service.close()
        if self.cpu_latency is not None:
            self.cpu_latency.close()
        if self.mcap is not None:
            stats = self.mcap.close()
            log.info("log %s: %d messages written, %d dropped", stats.path, stats.written, stats.dropped)
        if self._own_session:
            self.session.close()

    def __enter__(self) -> ServiceApp:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
