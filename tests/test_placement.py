"""Worker placement: ``wbik serve --solve-cpus/--stream-cpus/--stream-priority`` on real processes.

The CPU lists are checked against what this process may use; a placed service's workers run on
their CPUs (every thread of each: the kernel's affinity lists read back), and the walking loop's
thread, and only it, runs SCHED_FIFO at the asked priority. Where the test runs without the right
to real-time priority, the same command must fail with its one line and exit code 1 instead.
"""

from __future__ import annotations

import os
import resource
import subprocess

import pytest

from conftest import free_port
from helpers import wait_until
from test_serve_processes import WBIK, Serve
from wbik.server.placement import Placement, describe, parse_cpus

CPUS = sorted(os.sched_getaffinity(0))
PRIORITY = 10


def test_cpu_lists_parse_and_are_checked_against_this_machine():
    first = CPUS[0]
    assert parse_cpus(str(first)) == (first,)
    if CPUS == list(range(first, CPUS[-1] + 1)):  # contiguous, as on most machines
        assert parse_cpus(f"{first}-{CPUS[-1]}") == tuple(CPUS)
    assert parse_cpus(f" {first} , {first}") == (first,)
    for bad in ("x", "", "1-", "-1", "3-1", "1,,2"):
        with pytest.raises(ValueError, match="is not a CPU list"):
            parse_cpus(bad)
    with pytest.raises(ValueError, match=r"CPU 4096 is not available here \(this process may use "):
        parse_cpus("4096")
    with pytest.raises(ValueError, match="priority must be 1-99"):
        Placement(priority=100)
    assert describe(Placement((0, 1), 80)) == "CPUs 0,1, SCHED_FIFO 80"
    assert describe(Placement()) == ""


@pytest.mark.parametrize("flags, line", [
    (["--stream-cpus", "4096"], "--stream-cpus 4096: CPU 4096 is not available here"),
    (["--solve-cpus", "a"], "--solve-cpus a: 'a' is not a CPU list"),
    (["--stream-priority", "120"], "--stream-priority: real-time priority must be 1-99"),
])
def test_a_bad_placement_is_one_line_and_exit_2(tmp_path, flags, line):
    r = subprocess.run([WBIK, "serve", "--listen", f"tcp/127.0.0.1:{free_port()}", "--log", str(tmp_path / "x.mcap"),
                        *flags], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stdout == "" and r.stderr.count("\n") == 1 and line in r.stderr, r.stderr


def _may_raise_priority() -> bool:
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= PRIORITY


def test_placed_workers_run_where_they_were_put(tmp_path):
    solve_cpu, stream_cpu = CPUS[0], CPUS[-1]
    ep = f"tcp/127.0.0.1:{free_port()}"
    flags = ["--solve-cpus", str(solve_cpu), "--stream-cpus", str(stream_cpu), "--stream-priority", str(PRIORITY)]
    if not _may_raise_priority():
        r = subprocess.run([WBIK, "serve", "--listen", ep, "--log", str(tmp_path / "s.mcap"), *flags],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 1
        assert "cannot give the walking loop real-time priority 10: not permitted" in r.stderr, r.stderr
        assert "Traceback" not in r.stdout + r.stderr
        return
    serve = Serve(ep, tmp_path / "s.mcap", *flags)
    try:
        assert f"solve worker on CPU {solve_cpu}" in serve.output
        # the stream's start line follows the first one: read by another thread, it may not be in yet
        assert wait_until(lambda: f"on CPU {stream_cpu}, SCHED_FIFO {PRIORITY}" in serve.output, 10.0), serve.output
        for role, cpu in (("solve", solve_cpu), ("stream", stream_cpu)):
            worker = serve.worker(role)
            threads = [t.id for t in worker.threads()]
            assert len(threads) > 3  # the interpreter, Zenoh's runtime, the loop: every one of them placed
            assert {tid: os.sched_getaffinity(tid) for tid in threads} == {tid: {cpu} for tid in threads}
            fifo = [tid for tid in threads if os.sched_getscheduler(tid) == os.SCHED_FIFO]
            if role == "stream":
                assert len(fifo) == 1 and os.sched_getparam(fifo[0]).sched_priority == PRIORITY
            else:
                assert fifo == []
    finally:
        assert serve.stop() == 0
