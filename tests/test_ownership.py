"""One owner per robot, with real `wbik serve` processes on one Zenoh network.

Two services join a router (as on a robot's network: a router, the robot's driver, the service).
A second one on the same namespace refuses to start, in one line, exit 2, and the first goes on;
with --take-over the first stops streaming at once and exits 5, in one line, and the second streams
in its place. The setpoints the robot receives tell whose they are (each service counts its own
ticks): the last tick of the first arrives before the first tick of the second — no overlap.
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time

import pytest
import zenoh

from helpers import USER_ENV, WBIK, wait_until
from wbik.server.supervisor import DISPLACED
from wbik.v1 import stream_pb2

from wbik_client import protocol
from wbik_client.cli_support import Exit


def serve(router: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([WBIK, "serve", "--connect", router, "--no-log", "--no-cpu-latency", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=USER_ENV)


def started(proc: subprocess.Popen) -> None:
    for _ in range(3):
        line = proc.stdout.readline()
        if "walking stream" in line:
            return
    raise AssertionError(f"no start line: {line!r}")


class Setpoints:
    """Every JointSetpoints on the robot's key, with the time it arrived."""

    def __init__(self, session):
        self.lock = threading.Lock()
        self.got: list[tuple[float, int]] = []
        self.sub = session.declare_subscriber(protocol.joints("go1"), self._on)

    def _on(self, sample) -> None:
        m = stream_pb2.JointSetpoints.FromString(sample.payload.to_bytes())
        with self.lock:
            self.got.append((time.monotonic(), m.tick))

    def snapshot(self) -> list[tuple[float, int]]:
        with self.lock:
            return list(self.got)


def test_the_exit_code_of_a_displaced_service_is_the_tables():
    assert DISPLACED == Exit.DISPLACED == 5


@pytest.mark.slow
def test_a_second_service_refuses_then_takes_over_and_the_two_streams_never_overlap(router):
    with zenoh.open(protocol.client_config([router])) as s:
        setpoints = Setpoints(s)  # a subscriber: the loop streams at its full rate
        claimed: list[float] = []  # when the take-over token appeared
        _watch = s.liveliness().declare_subscriber(protocol.takeover_any("go1"),
                                                   lambda sample: sample.kind == zenoh.SampleKind.PUT
                                                   and claimed.append(time.monotonic()))
        first = serve(router)
        second = third = None
        try:
            started(first)
            assert wait_until(lambda: len(setpoints.snapshot()) > 500, 20.0), "the first service does not stream"
            # without --take-over: one line, exit 2, and the first goes on
            refused = subprocess.run([WBIK, "serve", "--connect", router, "--no-log", "--no-cpu-latency"],
                                     capture_output=True, text=True, timeout=120, env=USER_ENV)
            assert refused.returncode == Exit.USAGE, refused.stderr
            assert refused.stderr.count("\n") == 1 and "Traceback" not in refused.stderr
            assert "another wbik service is live on wbik/go1" in refused.stderr and "--take-over" in refused.stderr
            n = len(setpoints.snapshot())
            assert wait_until(lambda: len(setpoints.snapshot()) > n + 200, 5.0) and first.poll() is None
            # with --take-over: the first stops, the second streams
            before = setpoints.snapshot()
            last_first_tick, since = before[-1][1], len(before) - 1
            second = serve(router, "--take-over")
            started(second)
            assert first.wait(30) == Exit.DISPLACED
            # its one line (besides the loop's own warnings: on a busy machine it may say it missed ticks)
            err = "".join(line for line in first.stderr.read().splitlines(keepends=True) if "of its ticks" not in line)
            assert err.count("\n") == 1 and "wbik serve: error: wbik/go1 was taken over by another wbik service" in err
            assert "stopped streaming setpoints" in err
            # the second's own setpoints (its ticks start at 0), counted after the first's last one seen: counted
            # over the whole snapshot, the first's older ticks met this at once and, on a loaded machine, the
            # second had not streamed yet
            assert wait_until(lambda: sum(1 for _, k in setpoints.snapshot()[since:] if k < last_first_tick // 2)
                              > 500, 30.0), "the second service does not stream"
            got = setpoints.snapshot()[since:]
        finally:
            for p in (first, second, third):
                if p is not None and p.poll() is None:
                    p.send_signal(signal.SIGTERM)
                    p.communicate(timeout=30)
    # whose is each setpoint: the first service's ticks run on from where they were, the second's start at 0
    boundary = next(i for i, (_, k) in enumerate(got) if k < last_first_tick // 2)
    firsts, seconds = got[:boundary], got[boundary:]
    assert firsts[-1][1] >= last_first_tick and all(k < last_first_tick // 2 for _, k in seconds), "interleaved"
    gap = seconds[0][0] - firsts[-1][0]  # > 0: no two streams at once
    assert gap > 0, f"the two services streamed together for {-gap * 1e3:.1f} ms"
    assert len(claimed) == 1 and firsts[-1][0] < seconds[0][0]
    print(f"take-over: the first service's last setpoint {(firsts[-1][0] - claimed[0]) * 1e3:.0f} ms after the "
          f"take-over token, {gap * 1e3:.0f} ms before the second's first")
