"""The MCAP writer read back for real: SIGKILL loss window, recovery, rotation, drop counting."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from helpers import wait_until
from wbik.server.app import AppOptions, ServiceApp
from wbik.server.mcaplog import McapLog, find_unfinished, is_finished, recover
from wbik.server.mcaplog.reading import read_log
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import solve_pb2

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(str(ROOT / d) for d in ("service", "clients"))}
TOPIC = "/wbik/go1/solve/request"


def req_bytes(k: int) -> bytes:
    return solve_pb2.SolveRequest(request_id=f"r{k}", robot="go1").SerializeToString()


def ids(path) -> list[str]:
    return [solve_pb2.SolveRequest.FromString(m.data).request_id for m in read_log(path).messages if m.topic == TOPIC]


def summary(path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary()


CHILD = r"""
import sys, time
from wbik.server.mcaplog import McapLog
from wbik.v1 import solve_pb2
log = McapLog(sys.argv[1], flush_interval=float(sys.argv[2]))
k = 0
t_mark = time.monotonic() + 0.3
marked = False
while True:
    payload = solve_pb2.SolveRequest(request_id=f"r{k}").SerializeToString()
    log.log("/wbik/go1/solve/request", solve_pb2.SolveRequest, payload, time.time_ns())
    if not marked and time.monotonic() > t_mark:
        print(f"mark {k}", flush=True)  # r0 .. r<k> are queued; the writer keeps going
        marked = True
    k += 1
    time.sleep(0.0005)
"""


@pytest.mark.parametrize("flush", [0.1, 0.05])
def test_sigkill_loses_at_most_the_flush_window(tmp_path, flush):
    """Everything logged ten flush windows before a SIGKILL is in the recovered file, as a gap-free
    prefix. (Ten windows, not one: how soon the writer thread runs is the scheduler's business.)"""
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(flush)],
                            stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        line = proc.stdout.readline().split()
        assert line[0] == "mark", line
        marked = int(line[1])
        time.sleep(10 * flush)
        t_kill = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert not is_finished(path)
    assert find_unfinished(tmp_path) == [path]  # the kernel dropped the writer's lock with the process
    report = recover(path)
    assert report.ok and report.messages > marked, report
    assert is_finished(path) and summary(path) is not None
    got = read_log(path)
    assert got.complete
    names = [solve_pb2.SolveRequest.FromString(m.data).request_id for m in got.messages]
    assert names == [f"r{k}" for k in range(len(names))]  # a gap-free prefix of what was logged
    assert len(names) > marked  # everything up to the mark survived
    lost_s = (t_kill - got.messages[-1].log_time) / 1e9
    assert 0 <= lost_s <= 10 * flush, f"lost the last {lost_s:.3f} s with flush_interval {flush}"
    assert got.metadata["wbik.recovery"]["messages"] == str(report.messages)


def test_recovery_keeps_exactly_the_complete_chunks(tmp_path):
    src = tmp_path / "full.mcap"
    log = McapLog(src, chunk_size=2000)  # many small chunks
    for k in range(600):
        log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(k), 1_000_000_000 + k)
    log.close()
    data = src.read_bytes()
    s = summary(src)
    chunks = sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) > 5
    for cut in (chunks[0].chunk_start_offset + 5, chunks[2].chunk_start_offset + chunks[2].chunk_length // 2,
                chunks[-1].chunk_start_offset + chunks[-1].chunk_length + 3, len(data) - 40):
        torn = tmp_path / f"torn_{cut}.mcap"
        torn.write_bytes(data[:cut])
        assert not is_finished(torn)
        rep = recover(torn)
        assert rep.ok
        with open(src, "rb") as f:
            r = make_reader(f)
            expected = 0
            for c in chunks:
                if c.chunk_start_offset + c.chunk_length <= cut:
                    expected += sum(1 for _ in r.iter_messages(starting_at=c.message_start_time,
                                                               ending_at=c.message_end_time))
        assert rep.messages == expected
        assert ids(torn) == [f"r{k}" for k in range(expected)]
        assert rep.lost_bytes > 0 and rep.kept_bytes + rep.lost_bytes == cut


def test_not_mcap_is_moved_aside_and_reported(tmp_path):
    bad = tmp_path / "junk.mcap"
    bad.write_bytes(b"this is not an mcap file at all")
    rep = recover(bad)
    assert not rep.ok and "magic" in rep.reason
    assert not bad.exists() and rep.moved_to.read_bytes().startswith(b"this is not")


def test_a_live_log_is_left_alone(tmp_path):
    log = McapLog(tmp_path / "live.mcap")
    try:
        log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(0), 1)
        time.sleep(0.25)
        assert not is_finished(log.path)
        assert find_unfinished(tmp_path) == []  # its flock says someone is writing it
    finally:
        log.close()
    assert is_finished(log.path)


def test_service_recovers_earlier_logs_on_start(router, tmp_path):
    src = tmp_path / "src.mcap"
    with McapLog(src) as log:
        for k in range(50):
            log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(k), 1_000 + k)
    d = tmp_path / "logs"
    d.mkdir()
    crashed = d / "20260101T000000.000Z.mcap"
    crashed.write_bytes(src.read_bytes()[:-100])  # torn summary, messages intact
    app = ServiceApp(AppOptions(zenoh=ZenohOptions(mode="peer", connect=[router]), log_dir=str(d)))
    try:
        assert [r.path for r in app.recovered] == [crashed]
        assert app.recovered[0].ok and app.recovered[0].messages == 50
        assert is_finished(crashed) and ids(crashed) == [f"r{k}" for k in range(50)]
        assert app.log_path.parent == d and app.log_path != crashed
    finally:
        app.close()


def test_rotation_by_size_loses_nothing_and_repeats_latched(tmp_path):
    first = tmp_path / "rot.mcap"
    log = McapLog(first, max_bytes=16_000, flush_interval=0.01, chunk_size=4000)
    log.latch("/robot_description", solve_pb2.SolveRequest, req_bytes(-1))
    n = 3000
    for k in range(n):
        log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(k), 10_000 + k)
        if k % 300 == 0:
            time.sleep(0.02)
    stats = log.close()
    assert stats.rotations >= 2 and len(stats.paths) == stats.rotations + 1
    assert stats.paths[1] == tmp_path / "rot.001.mcap"
    seen = []
    for p in stats.paths:
        assert is_finished(p) and summary(p) is not None
        c = read_log(p)
        assert c.messages[0].topic == "/robot_description"  # latched: every file starts with it
        assert c.metadata["wbik.log"]["written"] == str(len(c.messages))
        seen += [solve_pb2.SolveRequest.FromString(m.data).request_id for m in c.messages if m.topic == TOPIC]
        assert p.stat().st_size < 16_000 + 3 * 4000  # rotation happens within a chunk or two of the limit
    assert seen == [f"r{k}" for k in range(n)]


def test_rotation_by_duration(tmp_path):
    """A file is closed and the next one opened once it is ``max_duration`` old: each message here is
    logged after the file the previous one went to has been rotated away (two rotations after it
    was queued: the first may be one that was already under way), so each lands in a file of its own."""
    log = McapLog(tmp_path / "dur.mcap", max_duration=0.2, flush_interval=0.02)

    def files() -> int:
        return len(list(tmp_path.glob("dur*.mcap")))

    for k in range(4):
        before = files()
        log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(k), 10_000 + k)
        assert wait_until(lambda before=before: files() >= before + 2, 10.0), (
            f"no two rotations after message {k} within 10 s"
        )
    stats = log.close()
    assert len(stats.paths) >= 9 and stats.rotations == len(stats.paths) - 1
    found = [[int(i[1:]) for i in ids(p)] for p in stats.paths]
    assert [k for f in found for k in f] == [0, 1, 2, 3]
    assert all(len(f) <= 1 for f in found)


def test_a_rotated_log_holds_one_files_index_in_memory(tmp_path):
    """MCAP's writer keeps every chunk's index (for the file's summary) until the file is finished:
    one endless file grows by each chunk, a rotated one only until its next file."""
    import tracemalloc

    n = 6000

    def grown(name: str, **rotation) -> int:
        log = McapLog(tmp_path / f"{name}.mcap", chunk_size=256, flush_interval=60.0, **rotation)  # a chunk a message
        log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(-1), 1)
        assert wait_until(lambda: log.stats.written == 1, 10.0)
        before = tracemalloc.get_traced_memory()[0]
        for k in range(n):
            log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(k), 10_000 + k)
            if k % 500 == 0:
                assert wait_until(lambda k=k: log.stats.written >= k + 1, 10.0)  # no drops: the queue is drained
        assert wait_until(lambda: log.stats.written == n + 1, 30.0)
        held = tracemalloc.get_traced_memory()[0] - before
        stats = log.close()
        assert stats.dropped == 0
        chunks = 0
        for path in stats.paths:
            with open(path, "rb") as f:
                chunks += len(make_reader(f).get_summary().chunk_indexes)
        return held, chunks

    tracemalloc.start()
    try:
        (endless, chunks), (rotated, rotated_chunks) = grown("endless"), grown("rotated", max_bytes=60_000)
    finally:
        tracemalloc.stop()
    assert chunks > 500 and rotated_chunks >= chunks - 1, (chunks, rotated_chunks)
    assert 200 < endless / chunks < 5000, endless / chunks  # bytes held per chunk written, in one file
    assert rotated < endless / 4, (rotated, endless)
    assert len(list(tmp_path.glob("rotated*.mcap"))) >= 5


@pytest.mark.parametrize("writer", [{"flush_interval": 0.0}, {"max_duration": -5.0}, {"max_bytes": 0},
                                    {"flush_interval": float("nan")}])
def test_writer_options_it_would_refuse_fail_before_its_process_starts(tmp_path, writer):
    from wbik.server.mcaplog.process import LogProcess

    with pytest.raises(ValueError, match="must be positive"):
        McapLog(tmp_path / "a.mcap", **writer)
    with pytest.raises(ValueError, match="must be positive"):
        LogProcess(tmp_path / "b.mcap", writer=writer)
    assert list(tmp_path.iterdir()) == []  # no file, no folder, no process writing one


def test_serve_rotates_its_log_every_hour_unless_told_otherwise():
    from wbik.server.cli.serve import log_options

    from wbik_client.cli import build_parser

    assert AppOptions().log_max_duration == 3600.0
    for argv, expect in (([], 3600.0), (["--log-max-duration", "0"], None), (["--log-max-duration", "60"], 60.0)):
        args = build_parser(["serve", *argv]).parse_args(["serve", *argv])
        assert log_options(args)["log_max_duration"] == expect, argv


def test_overflow_drops_are_counted_warned_and_never_block(tmp_path, caplog):
    gate = threading.Event()
    log = McapLog(tmp_path / "drops.mcap", queue_size=10, warn_interval=0.0)
    log.add_observer(lambda *a: gate.wait())  # the writer thread stalls after its first message
    accepted = [log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(k), 1_000 + k) for k in range(200)]
    assert accepted.count(False) >= 200 - 11 and accepted[:10] == [True] * 10
    assert log.stats.dropped == accepted.count(False)
    with caplog.at_level(logging.WARNING, logger="wbik.log"):
        gate.set()
        stats = log.close()
    assert stats.written == accepted.count(True) and stats.dropped == 200 - stats.written
    meta = read_log(stats.path).metadata["wbik.log"]
    assert meta["dropped"] == str(stats.dropped) and meta["written"] == str(stats.written)
    assert any(f"dropped {stats.dropped} messages" in r.getMessage() for r in caplog.records), [
        r.getMessage() for r in caplog.records
    ]


def test_wbik_serve_killed_then_restarted_recovers_its_log(tmp_path):
    from conftest import free_port

    from wbik_client import WbikClient
    from wbik_client.client import make_request

    d = tmp_path / "logs"
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "wbik_client.cli", "serve", "--listen", ep, "--log-dir", str(d)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV,
                            start_new_session=True)  # its own process group, with its log writer process
    try:
        assert "serving wbik/go1/solve" in proc.stdout.readline()
        with WbikClient("go1", connect=[ep], timeout=10) as c:
            assert c.wait_for_service(10)
            for k in range(5):
                c.call(make_request({"FL_foot": [0.19, 0.13, 0.01 * k]}, request_id=f"k{k}"))
        time.sleep(1.0)  # ten flush intervals: everything is on disk
        os.killpg(proc.pid, signal.SIGKILL)  # the service and its writer at once, as a crash would
        proc.wait(timeout=10)
        time.sleep(0.5)  # the writer process is gone too (its group was killed)
    finally:
        if proc.poll() is None:
            proc.kill()
    [crashed] = list(d.glob("*.mcap"))
    assert not is_finished(crashed)
    out = subprocess.run([sys.executable, "-m", "wbik_client.cli", "log", "recover", str(d)],
                         capture_output=True, text=True, env=ENV, timeout=60)
    assert out.returncode == 0 and "recovered" in out.stdout, out.stdout + out.stderr
    got = read_log(crashed)
    assert [solve_pb2.SolveRequest.FromString(m.data).request_id for m in got.messages if m.topic == TOPIC] == [
        f"k{k}" for k in range(5)
    ]
    assert sum(m.topic == "/wbik/go1/solve/reply" for m in got.messages) == 5
    assert any(m.topic == "/robot_description" for m in got.messages)


def test_an_explicit_log_path_does_not_overwrite_a_crashed_log(router, tmp_path):
    path = tmp_path / "fixed.mcap"
    with McapLog(tmp_path / "src.mcap") as log:
        for k in range(20):
            log.log(TOPIC, solve_pb2.SolveRequest, req_bytes(k), 1_000 + k)
    path.write_bytes((tmp_path / "src.mcap").read_bytes()[:-100])
    app = ServiceApp(AppOptions(zenoh=ZenohOptions(mode="peer", connect=[router]), log_path=str(path)))
    try:
        [rep] = app.recovered
        assert rep.ok and rep.moved_to == tmp_path / "fixed.crashed.mcap"
        assert ids(rep.moved_to) == [f"r{k}" for k in range(20)]
    finally:
        app.close()
    assert is_finished(path) and ids(path) == []  # the new run's own log
