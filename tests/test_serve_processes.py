"""`wbik serve` as the processes it is: real workers killed with SIGKILL, stopped with SIGSTOP,
unable to start; liveliness watched from a client, the one MCAP log read back.

* A killed stream worker: its token ``wbik/go1/alive/<instance>/stream`` goes, the supervisor
  restarts it, the token comes back and setpoints flow again; the solve token never moves.
* A killed solve worker (it holds the embedded router): both tokens go, both come back, and the
  client session that was connected solves again without being reopened.
* A hung stream worker (SIGSTOP): its heartbeat stops, the supervisor kills and restarts it.
* ``--max-restarts 0``: the first death brings the service down with exit code 1 and one line.
* A worker that cannot start because the port is taken: exit code 2 and one line (a mistake in the
  command, as the README's table says), no traceback, the log finished.
Every stop leaves a finished log holding every process's messages, the deaths on /wbik/go1/log.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import zenoh
from foxglove_schemas_protobuf.Log_pb2 import Log

from conftest import free_port
from helpers import Collector, CommandSender, solve_soon, wait_until
from wbik.server.mcaplog.reading import read_log
from wbik.server.mcaplog.recovery import is_finished
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import stream_pb2

from wbik_client.client import WbikClient

WBIK = os.path.join(os.path.dirname(sys.executable), "wbik")
RESTART = 60.0  # s: a restart takes a few seconds (imports, robot model, session); deadlines are far beyond


class Serve:
    """``wbik serve`` in a process group of its own, its output collected."""

    def __init__(self, endpoint: str, log: Path, *extra: str):
        self.proc = subprocess.Popen([WBIK, "serve", "--listen", endpoint, "--log", str(log), *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, start_new_session=True)
        self.lines: list[str] = []
        started = threading.Event()

        def read() -> None:
            for line in self.proc.stdout:
                self.lines.append(line)
                if line.startswith("wbik: serving"):
                    started.set()
            started.set()

        threading.Thread(target=read, daemon=True).start()
        assert started.wait(120) and self.proc.poll() is None, "wbik serve did not start:\n" + self.output

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def worker(self, role: str) -> psutil.Process:
        """The live worker process of ``role`` (solve, stream)."""
        for p in psutil.Process(self.proc.pid).children():
            try:
                cmd = p.cmdline()
            except psutil.Error:
                continue
            if (
                "wbik.server.worker" in cmd
                and cmd[cmd.index("wbik.server.worker") + 1] == role
                and p.status() != psutil.STATUS_ZOMBIE
            ):
                return p
        raise LookupError(role)

    def stop(self, sig=signal.SIGTERM) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(60)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)


class Liveliness:
    """Every liveliness sample under wbik/go1/alive/** seen by a client session, in order."""

    def __init__(self, session):
        self.events: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        self.sub = session.liveliness().declare_subscriber("wbik/go1/alive/**", self._on, history=True)

    def _on(self, sample) -> None:
        with self.lock:
            self.events.append(("put" if sample.kind == zenoh.SampleKind.PUT else "delete", str(sample.key_expr)))

    def mark(self) -> int:
        with self.lock:
            return len(self.events)

    def seen(self, kind: str, suffix: str, since: int = 0) -> bool:
        with self.lock:
            return any(k == kind and key.endswith(suffix) for k, key in self.events[since:])

    def index(self, kind: str, suffix: str, since: int = 0) -> int:
        with self.lock:
            return next(
                i for i, (k, key) in enumerate(self.events) if i >= since and k == kind and key.endswith(suffix))

    def back(self, suffix: str, since: int) -> bool:
        """Gone (a delete) and then back (a put) after event ``since``."""
        return self.seen("delete", suffix, since) and self.seen("put", suffix, self.index("delete", suffix, since))


def _session(endpoint):
    return zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())


def _count(path: Path, topic: str) -> int:
    """Messages on ``topic`` in the log as it is on disk now (a live file reads up to its last flush)."""
    return sum(1 for m in read_log(path).messages if m.topic == topic)


def _service_log(path: Path) -> list[str]:
    return [Log.FromString(m.data).message for m in read_log(path).messages if m.schema == "foxglove.Log"]


@pytest.mark.slow
def test_a_killed_stream_worker_is_restarted_and_its_token_comes_back(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "serve.mcap"
    serve = Serve(endpoint, log)
    session = _session(endpoint)
    try:
        alive = Liveliness(session)
        assert wait_until(lambda: alive.seen("put", "/stream") and alive.seen("put", ""), 30.0), alive.events
        solve_token = next(key for k, key in alive.events if k == "put" and not key.endswith("/stream"))
        states = Collector(session, "wbik/go1/state", stream_pb2.RobotState)
        assert states.wait(lambda m: m.timing.ticks_total > 10, 30.0), "no setpoints from the stream"
        first = serve.worker("stream")
        mark = alive.mark()
        os.kill(first.pid, signal.SIGKILL)
        assert wait_until(lambda: alive.seen("delete", "/stream", mark), 30.0), (
            f"the dead loop's token stayed: {alive.events[mark:]}"
        )
        back = alive.index("delete", "/stream", mark)
        assert wait_until(lambda: alive.seen("put", "/stream", back), RESTART), (
            f"the stream never came back:\n{serve.output}"
        )
        assert serve.worker("stream").pid != first.pid
        n = states.count()
        assert wait_until(lambda: states.count() > n + 100, 30.0), "setpoints did not resume"
        assert not alive.seen("delete", solve_token, 0), "the solve worker's token moved although it never died"
    finally:
        session.close()
        code = serve.stop()
    assert code == 0, serve.output
    assert "stream worker died (killed by SIGKILL)" in serve.output and "stream worker restarted" in serve.output
    assert is_finished(log)
    lines = _service_log(log)
    assert any("stream worker died (killed by SIGKILL)" in t for t in lines) and any(
        "stopped after" in t for t in lines
    ), lines
    topics = {m.topic for m in read_log(log).messages}
    assert {"/wbik/go1/state", "/wbik/go1/joints", "/robot_description", "/wbik/go1/log"} <= topics


@pytest.mark.slow
def test_a_killed_solve_worker_takes_its_router_down_and_both_come_back(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "serve.mcap"
    serve = Serve(endpoint, log)
    session = _session(endpoint)
    try:
        client = WbikClient("go1", session=session, timeout=3.0)
        alive = Liveliness(session)
        assert wait_until(lambda: alive.seen("put", "/stream") and alive.seen("put", ""), 30.0)
        solve_token = next(key for k, key in alive.events if k == "put" and not key.endswith("/stream"))
        assert solve_soon(client, RESTART).joint_positions
        # on disk before the kill (a SIGKILL loses what still waits in the worker's log queue)
        assert wait_until(lambda: _count(log, "/wbik/go1/solve/reply") == 1, 30.0)
        mark = alive.mark()
        os.kill(serve.worker("solve").pid, signal.SIGKILL)
        assert wait_until(
            lambda: alive.seen("delete", solve_token, mark) and alive.seen("delete", "/stream", mark), 30.0
        ), alive.events[mark:]
        gone = alive.mark()
        assert wait_until(
            lambda: alive.seen("put", solve_token, gone) and alive.seen("put", "/stream", gone), RESTART
        ), f"not back:\n{serve.output}"
        assert solve_soon(client, RESTART).joint_positions  # the same session, reconnected by itself
    finally:
        session.close()
        code = serve.stop(signal.SIGINT)
    assert code == 0, serve.output
    assert "solve worker died (killed by SIGKILL)" in serve.output
    assert is_finished(log)
    assert _count(log, "/wbik/go1/solve/reply") >= 2  # one before the kill, the others from the restarted worker


@pytest.mark.slow
def test_a_hung_stream_worker_is_killed_and_restarted(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    serve = Serve(endpoint, tmp_path / "serve.mcap")
    session = _session(endpoint)
    try:
        alive = Liveliness(session)
        assert wait_until(lambda: alive.seen("put", "/stream"), 30.0)
        hung = serve.worker("stream")
        mark = alive.mark()
        os.kill(hung.pid, signal.SIGSTOP)  # alive, holding its connection, doing nothing
        assert wait_until(lambda: alive.back("/stream", mark), 2 * RESTART), (
            f"the hung worker was not replaced:\n{serve.output}"
        )
        assert not hung.is_running() or hung.status() == psutil.STATUS_ZOMBIE
    finally:
        session.close()
        code = serve.stop()
    assert code == 0 and "stream worker silent" in serve.output, serve.output


@pytest.mark.slow
def test_with_no_restarts_allowed_a_death_stops_the_service_with_exit_1(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "serve.mcap"
    serve = Serve(endpoint, log, "--max-restarts", "0")
    os.kill(serve.worker("stream").pid, signal.SIGKILL)
    assert serve.proc.wait(60) == 1, serve.output
    assert "the stream worker failed 1 times" in serve.output and "Traceback" not in serve.output, serve.output
    assert is_finished(log)
    assert not [
        p for p in psutil.process_iter(["cmdline"]) if p.info["cmdline"] and str(log) in " ".join(p.info["cmdline"])]


def test_a_worker_that_cannot_start_stops_the_service_with_one_line(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run([WBIK, "serve", "--listen", f"tcp/127.0.0.1:{port}", "--log", str(tmp_path / "x.mcap")],
                             capture_output=True, text=True, timeout=180)
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.count("\n") == 1, out.stderr
    assert f"wbik serve: error: cannot listen on tcp/127.0.0.1:{port}: the port is in use" in out.stderr, out.stderr
    assert "Traceback" not in out.stdout + out.stderr and out.stdout == "", out.stdout + out.stderr
    assert is_finished(tmp_path / "x.mcap")
    lines = _service_log(tmp_path / "x.mcap")  # the why, with the worker's traceback, is in the log
    assert any(t.startswith("the solve worker could not start: ZError") and "Traceback" in t for t in lines), lines


@pytest.mark.parametrize("role", ["solve", "stream"])
def test_a_worker_that_dies_before_its_configuration_stops_the_start_and_says_so(tmp_path, role):
    """The processes start at once and wait for their configuration: one that dies meanwhile (here
    killed) is told apart from one that fails to start, and nothing is left running."""
    from wbik.server.app import AppOptions
    from wbik.server.stream import StreamOptions
    from wbik.server.supervisor import ServiceFailed, Supervisor

    class Killing(Supervisor):
        def _spawn(self, w, configure=True):
            super()._spawn(w, configure)
            if w.role == role:
                w.proc.kill()
                w.proc.wait(10)

    opts = AppOptions(zenoh=ZenohOptions(listen=[f"tcp/127.0.0.1:{free_port()}"]), log_path=str(tmp_path / "k.mcap"),
                      stream=StreamOptions())
    sup = Killing(opts)
    with pytest.raises(ServiceFailed, match=f"the {role} worker could not start: killed by SIGKILL"):
        sup.start()
    assert all(w.proc.poll() is not None for w in sup.workers.values())
    assert is_finished(tmp_path / "k.mcap")


def test_with_the_writer_on_a_thread_of_the_supervisor_every_process_still_logs(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "serve.mcap"
    serve = Serve(endpoint, log, "--log-in-process")
    try:
        assert not any("mcaplog.process" in " ".join(p.cmdline()) for p in psutil.Process(serve.proc.pid).children())
        session = _session(endpoint)
        try:
            states = Collector(session, "wbik/go1/state", stream_pb2.RobotState)
            assert solve_soon(WbikClient("go1", session=session, timeout=3.0), RESTART).joint_positions
            assert states.wait(lambda m: m.timing.ticks_total > 10, 30.0)
        finally:
            session.close()
    finally:
        code = serve.stop()
    assert code == 0, serve.output
    topics = {m.topic for m in read_log(log).messages}
    assert {"/wbik/go1/solve/reply", "/wbik/go1/state", "/robot_description", "/tf", "/wbik/go1/log"} <= topics, topics


@pytest.mark.slow
def test_a_restarted_stream_worker_anchors_its_plan_on_the_robot_where_it_stands(tmp_path):
    """A simulated Go1 walked 1 m closed loop and stands; the stream worker is killed and restarted
    with a fresh plan at the origin. Its first measurement anchors the plan on the robot: the robot
    is not pulled back to where the new plan began, and it walks on when told."""
    from wbik.sim import Simulation
    from wbik.sim.node import SimNode

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    serve = Serve(endpoint, tmp_path / "serve.mcap")
    session = _session(endpoint)
    sim = Simulation.for_robot("go1")
    try:
        states = Collector(session, "wbik/go1/state", stream_pb2.RobotState)
        with SimNode(sim, session, "go1", rate=500.0) as node, CommandSender(session, period=0.05) as cmd:
            assert states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED, 30.0)
            cmd.set(vx=0.3, gait="trot")
            time.sleep(3.5)
            cmd.set(vx=0.0, gait="trot")
            time.sleep(1.5)
            x_before = node.truth().base_position[0]
            assert x_before > 0.5
            first = serve.worker("stream")
            os.kill(first.pid, signal.SIGKILL)
            n = states.count()
            assert wait_until(lambda: states.count() > n and states.latest().tick < 500, RESTART), "no restart"
            assert states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED, 30.0), "the new loop never closed"
            time.sleep(1.0)
            truth = node.truth()
            assert abs(truth.base_position[0] - x_before) < 0.05, "pulled toward the new plan's origin"
            assert truth.base_position[2] > 0.2 and np.abs(truth.rpy[:2]).max() < 0.1
            cmd.set(vx=0.3, gait="trot")
            time.sleep(2.5)
            assert node.truth().base_position[0] - x_before > 0.3, "did not walk on"
    finally:
        session.close()
        serve.stop()
