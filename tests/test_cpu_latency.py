"""The CPU wake-up latency request (Linux PM QoS, ``/dev/cpu_dma_latency``) of a busy service.

A request holds while its file is open: the tests look for that open file in ``/proc/<pid>/fd`` of
the process that should hold it, and read the latency in force back from the device. Where this
process may not write the device (not root), the same tests check the other side instead: no
request, the reason kept and logged once, and ``wbik serve`` saying so in one line (or refusing an
explicit ``--cpu-latency-us`` with exit code 1).
"""

from __future__ import annotations

import logging
import os
import subprocess
import threading
import time

import pytest

from conftest import free_port
from helpers import solve_soon, wait_until
from test_serve_processes import WBIK, Serve, _session
from wbik.server import cpu_latency
from wbik.server.cpu_latency import CpuLatency

from wbik_client.client import WbikClient

WHY_NOT = cpu_latency.unavailable()


def _holds(pid: int) -> bool:
    """``pid`` has the device open: its request is in force."""
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            if os.readlink(f"/proc/{pid}/fd/{fd}") == cpu_latency.PATH:
                return True
        except OSError:  # closed meanwhile
            pass
    return False


def test_limits_outside_what_the_kernel_takes_are_refused():
    assert cpu_latency.check_limit(0) == 0 and cpu_latency.check_limit(cpu_latency.MAX_US) == cpu_latency.MAX_US
    for bad in (-1, cpu_latency.MAX_US + 1):
        with pytest.raises(ValueError, match="must be 0-2000000 us"):
            cpu_latency.check_limit(bad)
        with pytest.raises(ValueError):
            CpuLatency(bad)


def test_a_device_that_cannot_be_opened_is_said_once_and_never_retried(tmp_path, caplog):
    missing = str(tmp_path / "no-such-device")
    assert cpu_latency.unavailable(missing) == f"{missing}: No such file or directory"
    c = CpuLatency(0, path=missing, name="the test")
    with caplog.at_level(logging.WARNING, logger="wbik.server"):
        for _ in range(3):
            c.touch()
    assert not c.held and c.holds == 0 and c.failed == f"{missing}: No such file or directory"
    said = [r.getMessage() for r in caplog.records if "cannot keep the CPUs awake" in r.getMessage()]
    assert said == [f"the test: cannot keep the CPUs awake ({missing}: No such file or directory): "
                    "its loop may start late after a sleep"]
    c.close()


def test_the_request_holds_from_a_touch_until_it_lingers_out():
    c = CpuLatency(0, linger_s=0.3)
    try:
        c.touch()
        if WHY_NOT is not None:  # not ours to ask here: nothing held, the reason kept
            assert not c.held and c.failed == WHY_NOT and not _holds(os.getpid())
            return
        assert c.held and c.holds == 1 and _holds(os.getpid())
        assert cpu_latency.current_us() == 0  # the smallest request in force: ours
        for _ in range(6):  # touched every 0.1 s: it holds through 0.6 s, twice its linger
            time.sleep(0.1)
            c.touch()
            assert c.held
        assert c.holds == 1  # made once
        assert wait_until(lambda: not c.held, 5.0), "the request did not go after its linger"
        assert not _holds(os.getpid())
        c.touch()  # busy again: made again
        assert c.held and c.holds == 2
    finally:
        c.close()
    assert not c.held and not _holds(os.getpid())
    c.touch()  # closed for good
    assert not c.held


def test_first_touched_from_a_real_time_thread_its_watcher_runs_at_the_normal_policy():
    """A loop's SCHED_FIFO thread makes the request; the thread that lets it go must not inherit that."""
    c = CpuLatency(0, linger_s=0.2)
    seen: dict[str, int] = {}

    def loop() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            pass  # no right to real-time priority here: the watcher is checked all the same
        seen["loop"] = os.sched_getscheduler(0)
        c.touch()

    t = threading.Thread(target=loop)
    t.start()
    t.join()
    try:
        if WHY_NOT is not None:
            assert c._watcher is None and c.failed == WHY_NOT
            return
        assert wait_until(lambda: c._watcher is not None and c._watcher.native_id is not None, 5.0)
        assert wait_until(lambda: os.sched_getscheduler(c._watcher.native_id) == os.SCHED_OTHER, 5.0)
        if os.geteuid() == 0:
            assert seen["loop"] == os.SCHED_FIFO  # it did start from a real-time thread
    finally:
        c.close()


@pytest.mark.parametrize("flags, line", [
    (["--cpu-latency-us", "-5"], "--cpu-latency-us: a CPU wake-up latency must be 0-2000000 us, got -5"),
    (["--cpu-latency-us", "0", "--no-cpu-latency"], "--cpu-latency-us and --no-cpu-latency: give one of them"),
])
def test_a_bad_latency_flag_is_one_line_and_exit_2(tmp_path, flags, line):
    r = subprocess.run([WBIK, "serve", "--listen", f"tcp/127.0.0.1:{free_port()}", "--log", str(tmp_path / "x.mcap"),
                        *flags], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stdout == "" and r.stderr.count("\n") == 1 and line in r.stderr, r.stderr


@pytest.mark.slow
def test_wbik_serve_keeps_the_cpus_awake_while_busy_and_lets_them_sleep_when_idle(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    if WHY_NOT is not None:
        r = subprocess.run([WBIK, "serve", "--listen", ep, "--log", str(tmp_path / "s.mcap"), "--cpu-latency-us", "0"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
        assert f"--cpu-latency-us 0: cannot be asked here ({WHY_NOT}; needs root)" in r.stderr
    serve = Serve(ep, tmp_path / "s.mcap")
    session = _session(ep)
    try:
        solve, stream = serve.worker("solve"), serve.worker("stream")
        if WHY_NOT is not None:
            note = f"wbik: note: idle CPUs may sleep between ticks and requests ({WHY_NOT})"
            assert wait_until(lambda: note in serve.output, 10.0), serve.output
            assert solve_soon(WbikClient("go1", session=session, timeout=3.0)) is not None
            assert not _holds(solve.pid) and not _holds(stream.pid)
            return
        said = "the CPUs are kept awake (wake-up latency <= 0 us"
        assert wait_until(lambda: said in serve.output, 10.0), serve.output
        assert "idle CPUs may sleep" not in serve.output
        # Started, idle: nobody asks, nobody listens; no request in force.
        assert wait_until(lambda: not _holds(solve.pid) and not _holds(stream.pid), 30.0)
        # A solve: the solve worker asks, and lets go 2 s after.
        assert solve_soon(WbikClient("go1", session=session, timeout=3.0)) is not None
        assert _holds(solve.pid) and not _holds(stream.pid)
        assert wait_until(lambda: not _holds(solve.pid), 10.0), "the solve worker kept its request while idle"
        # A subscriber: the loop runs at full rate and its worker asks until the subscriber leaves.
        sub = session.declare_subscriber("wbik/go1/joints", lambda _s: None)
        assert wait_until(lambda: _holds(stream.pid), 30.0), "the busy stream worker did not ask"
        time.sleep(cpu_latency.LINGER_S + 0.5)
        assert _holds(stream.pid) and not _holds(solve.pid)
        sub.undeclare()
        assert wait_until(lambda: not _holds(stream.pid), 30.0), "the idle stream worker kept its request"
    finally:
        session.close()
        assert serve.stop() == 0


@pytest.mark.slow
def test_no_cpu_latency_asks_nothing(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    serve = Serve(ep, tmp_path / "s.mcap", "--no-cpu-latency")
    session = _session(ep)
    try:
        assert wait_until(lambda: "wbik: walking stream" in serve.output, 10.0)
        assert "idle CPUs may sleep" not in serve.output and "kept awake" not in serve.output
        sub = session.declare_subscriber("wbik/go1/joints", lambda _s: None)
        assert solve_soon(WbikClient("go1", session=session, timeout=3.0)) is not None
        time.sleep(1.0)
        assert not _holds(serve.worker("solve").pid) and not _holds(serve.worker("stream").pid)
        sub.undeclare()
    finally:
        session.close()
        assert serve.stop() == 0

