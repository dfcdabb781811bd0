"""Process faults, with `wbik serve` in its own process on loopback.

* SIGKILL of the service and its log writer process together (as a crash of the machine would)
  in the middle of a stream: the log is left unfinished; a restart on the same log directory
  recovers it (messages up to the kill, minus at most the flush window) and serves again — the
  client that was connected carries on without being reopened. (SIGKILL of the service alone
  leaves a finished log: tests/test_log_process.py.)
* A slow subscriber on ``joints``: the service's memory stays flat, its log drops nothing, and the
  other subscribers keep receiving. (Zenoh drops samples for a slow session at the router: puts
  use congestion control "drop"; the MCAP queue is bounded.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest
import zenoh
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from conftest import free_port
from helpers import solve_soon, wait_until
from wbik.server.mcaplog.recovery import is_finished, is_locked
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import stream_pb2

from wbik_client.client import WbikClient

WBIK = os.path.join(os.path.dirname(sys.executable), "wbik")


def start_serve(endpoint: str, log_dir: Path, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen([WBIK, "serve", "--listen", endpoint, "--log-dir", str(log_dir), *extra],
                            # its own group, with its log writer
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    seen = []
    for line in proc.stdout:  # recovery warnings may come first
        seen.append(line)
        if line.startswith("wbik: serving"):
            break
    else:
        proc.wait()
        raise AssertionError("wbik serve did not start:\n" + "".join(seen))
    threading.Thread(target=proc.stdout.read, daemon=True).start()  # drain
    return proc


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class Counter:
    def __init__(self, session, key, cls, delay: float = 0.0):
        self.n, self.last, self.cls, self.delay = 0, None, cls, delay
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        m = self.cls()
        m.ParseFromString(sample.payload.to_bytes())
        self.n += 1
        self.last = m
        if self.delay:
            time.sleep(self.delay)


@pytest.mark.slow
def test_sigkill_mid_stream_then_restart_recovers_and_serves(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    logs = tmp_path / "logs"
    proc = start_serve(endpoint, logs, "--rate", "200", "--cmd-timeout", "2", "--log-visual-rate", "10")
    session = zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())
    try:
        client = WbikClient("go1", session=session, timeout=3.0)
        assert client.wait_for_service(10.0)
        joints = Counter(session, "wbik/go1/joints", stream_pb2.JointSetpoints)
        pub = session.declare_publisher("wbik/go1/cmd/base")
        for seq in range(1, 61):
            pub.put(stream_pb2.BaseCommand(sequence=seq, vx=0.3).SerializeToString())
            if seq % 20 == 0:
                solve_soon(client)
            time.sleep(0.02)
        sent_before_kill = seq
        time.sleep(1.0)  # ten 0.1 s flush windows: everything above is on disk
        assert joints.n > 50
        os.killpg(proc.pid, signal.SIGKILL)  # the service and its log writer process
        proc.wait(timeout=10)
        (first,) = logs.glob("*.mcap")
        assert wait_until(lambda: not is_locked(first), 10.0), "the log writer process outlived the kill"
        assert not is_finished(first), "a SIGKILLed writer cannot have finished its file"

        proc = start_serve(endpoint, logs, "--rate", "200", "--cmd-timeout", "2", "--log-visual-rate", "10")
        assert is_finished(first), "the restart did not recover the unfinished log"
        reply = solve_soon(client)  # the same client session, reconnected by itself
        assert reply.joint_positions
        n = joints.n
        assert wait_until(lambda: joints.n > n + 20, 10.0), "joints did not resume after the restart"
    finally:
        stop(proc)
        session.close()
    with open(first, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        seqs = [m.sequence for _, ch, _, m in reader.iter_decoded_messages(topics=["/wbik/go1/cmd/base"])]
    assert "wbik.recovery" in meta
    assert seqs == list(range(1, sent_before_kill + 1)), f"commands lost or reordered in the recovered log: {seqs[-5:]}"


@pytest.mark.slow
def test_slow_subscriber_grows_no_queue(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_serve(endpoint, tmp_path / "logs", "--rate", "500", "--log-visual-rate", "10")
    service = psutil.Process(proc.pid)
    slow_session = zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())
    fast_session = zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())
    try:
        # 20 Hz of a 500 Hz stream
        slow = Counter(slow_session, "wbik/go1/joints", stream_pb2.JointSetpoints, delay=0.05)
        fast = Counter(fast_session, "wbik/go1/state", stream_pb2.RobotState)
        assert wait_until(lambda: fast.n > 100 and slow.n > 0, 10.0)
        time.sleep(2.0)  # let allocations settle
        rss0, ticks0, n_fast0 = service.memory_info().rss, fast.last.tick, fast.n
        time.sleep(6.0)
        rss1, ticks1, n_fast1 = service.memory_info().rss, fast.last.tick, fast.n
        ticks = ticks1 - ticks0
        # 3,000 ticks are due in 6 s; a tenth of them shows the loop did not stall (the rest is the
        # scheduler's business on a loaded 2-core machine)
        assert ticks > 300, f"the control loop stalled behind the slow subscriber: {ticks} ticks"
        assert n_fast1 - n_fast0 > 0.5 * ticks, "the fast subscriber lost most samples because of the slow one"
        assert slow.n < 0.5 * ticks1, "the slow subscriber cannot have kept up: where did its samples wait?"
        growth = (rss1 - rss0) / 2**20
        # thousands of samples the slow subscriber never took: had they queued, that is megabytes per second
        assert growth < 15.0, f"service memory grew by {growth:.1f} MiB in 6 s"
    finally:
        slow_session.close()
        fast_session.close()
        stop(proc)
    (log,) = (tmp_path / "logs").glob("*.mcap")
    with open(log, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert int(meta["wbik.log"]["dropped"]) == 0, meta["wbik.log"]  # the log's bounded queue never overflowed
