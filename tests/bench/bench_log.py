"""The MCAP log: its cost on the solve round trip, the rate it sustains, and the cost of a log() call.

- ``overhead``: p50 of the solve round trip (client process → ``wbik serve`` process) with the log
  on — requests, replies and the Foxglove visual channels — against the same with the log off,
  measured alternately in the same run. Target: at most 10 % of the log-off p50.
- ``sustained write rate``: one producer thread logging reply-sized messages (a real SolveReply,
  ~500 B) into a :class:`McapLog` for a few seconds (zstd chunks, 0.1 s flush cadence, to disk);
  written messages ÷ time until ``close()`` returned. Target: at least 20,000 messages per second.
- ``log() call``: what the request path pays per message (a ``put_nowait``), also when the queue is
  full and the message is dropped.
"""

from __future__ import annotations

import time

from harness import pct, stance_request, tmpdir

OVERHEAD_TARGET = 0.10
RATE_TARGET = 20_000.0


def reply_bytes() -> bytes:
    from wbik.core import load_robot, solve
    from wbik.server import codec

    robot = load_robot("go1")
    req = stance_request()
    problem, note = codec.request_to_problem(robot, req)
    return codec.ReplyEncoder(robot).encode(req, solve(robot, problem), note)


def measure_rate(duration: float) -> dict[str, float]:
    from wbik.server.mcaplog import McapLog
    from wbik.v1 import solve_pb2

    data = reply_bytes()
    with tmpdir() as d:
        log = McapLog(f"{d}/rate.mcap")
        n = 0
        waits = 0
        t0 = time.perf_counter()
        t_end = t0 + duration
        while time.perf_counter() < t_end:
            for _ in range(1000):
                t = time.time_ns()
                while not log.log("/wbik/go1/solve/reply", solve_pb2.SolveReply, data, t):
                    waits += 1  # the benchmark waits for room; the service would count a drop
                    log.stats.dropped -= 1
                    time.sleep(0.0002)
                n += 1
        stats = log.close()
        elapsed = time.perf_counter() - t0
        import os

        size = sum(os.path.getsize(p) for p in stats.paths)
    return {"rate": stats.written / elapsed, "written": stats.written, "bytes_per_msg": len(data),
            "file_mb": size / 1e6, "elapsed": elapsed, "waits": waits}


def measure_call(n: int) -> tuple[list[float], list[float]]:
    """log() call times (µs): with room in the queue, and with the queue full (a drop)."""
    import threading

    from wbik.server.mcaplog import McapLog
    from wbik.v1 import solve_pb2

    data = reply_bytes()
    with tmpdir() as d:
        log = McapLog(f"{d}/call.mcap", queue_size=n + 10)
        gate = threading.Event()
        log.add_observer(lambda *a: gate.wait())  # stall the writer so the queue only fills
        ok = []
        for _ in range(n):
            t0 = time.perf_counter_ns()
            log.log("/x", solve_pb2.SolveReply, data, 1)
            ok.append((time.perf_counter_ns() - t0) / 1000)
        for _ in range(20):
            log.log("/x", solve_pb2.SolveReply, data, 1)
        full = []
        for _ in range(n):
            t0 = time.perf_counter_ns()
            log.log("/x", solve_pb2.SolveReply, data, 1)
            full.append((time.perf_counter_ns() - t0) / 1000)
        gate.set()
        log.close()
    return ok, full


def run(args) -> list[dict]:
    from bench_roundtrip import measure_interleaved

    from wbik_client.client import DEFAULT_BUSY_WAIT_S

    n, duration = (300, 30.0) if args.quick else (3000, 180.0)
    poll = DEFAULT_BUSY_WAIT_S * 1e6
    # interleaved blocks by one client, so drift on a shared machine hits both alike
    got = measure_interleaved([{"name": "on", "kind": "get", "server": "serve", "wait_us": poll},
                               {"name": "off", "kind": "get", "server": "serve-nolog", "wait_us": poll}],
                              n, duration, progress=args.progress)
    on, off = got["on"]["lat_us"], got["off"]["lat_us"]
    p_on, p_off = pct(on), pct(off)
    overhead = (p_on["p50"] - p_off["p50"]) / p_off["p50"]
    rows = [
        {"section": "log", "metric": "p50 solve round trip, log on (with visual channels)",
         "value": p_on["p50"], "unit": "us", "anchor": {"name": "log off p50", "value": p_off["p50"]}},
        {"section": "log", "metric": "p99 solve round trip, log on", "value": p_on["p99"],
         "unit": "us", "anchor": {"name": "log off p99", "value": p_off["p99"]}},
        {"section": "log", "metric": "logging overhead on the round trip p50", "value": 100 * overhead, "unit": "%",
         "target": f"≤ {100 * OVERHEAD_TARGET:.0f} % of p50", "passed": overhead <= OVERHEAD_TARGET},
    ]
    rate_s = 2.0 if args.quick else 6.0
    args.progress(f"sustained write rate, {rate_s:.0f} s")
    r = measure_rate(rate_s)
    rows.append({"section": "log",
                 "metric": f"sustained write rate ({r['bytes_per_msg']} B replies, zstd, flush 0.1 s)",
                 "value": r["rate"], "unit": "msg/s",
                 "target": f"≥ {RATE_TARGET:,.0f} msg/s", "passed": r["rate"] >= RATE_TARGET})
    rows.append({"section": "log", "metric": "file size per message (zstd)",
                 "value": 1e6 * r["file_mb"] / max(1, r["written"]), "unit": "B"})
    args.progress("log() call cost")
    ok, full = measure_call(20000 if not args.quick else 2000)
    pk, pf = pct(ok), pct(full)
    rows.append({"section": "log", "metric": "p50 log() call, queue has room", "value": pk["p50"], "unit": "us"})
    rows.append({"section": "log", "metric": "p99 log() call, queue has room", "value": pk["p99"], "unit": "us"})
    rows.append({"section": "log", "metric": "p99 log() call, queue full (dropped, counted)",
                 "value": pf["p99"], "unit": "us"})
    return rows
