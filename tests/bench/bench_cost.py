"""Cost per request: CPU time, memory allocated, where the time goes, and resident memory over time.

- breakdown: the request path's stages timed one by one in this process (decode, validate →
  problem, solve, encode), with a pyinstrument profile of the whole ``IKService.handle`` written
  to ``<out>/profile_request_path.txt`` and ``.html``;
- CPU per request: in this process (the calling thread, and the whole process with the MCAP
  writer) and in a ``wbik serve`` process answering a client over Zenoh (all its threads and its
  MCAP writer process, from psutil);
- allocations per request (tracemalloc): the transient peak above the baseline during one
  request, and what stays allocated after many (a leak shows here);
- resident memory of a ``wbik serve`` process and its writer process under a saturating client for 10 minutes
  (``--quick``:
  20 s), sampled every second: growth from the end of warm-up to the end. Target: under 5 %.
"""

from __future__ import annotations

import gc
import time
import tracemalloc
from pathlib import Path

import numpy as np
import psutil
from harness import Child, endpoint, stance_request, tmpdir, tree_cpu_s, tree_rss

RSS_GROWTH_TARGET = 5.0  # %


class _InProcess:
    """The service as ``wbik serve`` builds it (MCAP log with its visual channels), on a loopback
    peer session, for calling ``handle`` directly."""

    def __init__(self, directory: str):
        from wbik.server.app import AppOptions, ServiceApp
        from wbik.server.zenoh_config import ZenohOptions

        self.app = ServiceApp(AppOptions(robot="go1", namespace="bench-cost",
                                         zenoh=ZenohOptions(mode="peer", listen=[endpoint()]),
                                         log_dir=None, log_path=f"{directory}/cost.mcap"))
        self.service, self.log = self.app.service, self.app.mcap
        self.payload = stance_request().SerializeToString()

    def request(self) -> None:
        taps: list = []
        ok, _ = self.service.handle(self.payload, time.time_ns(), taps)
        for entry in taps:
            self.log.log(*entry)
        assert ok

    def close(self) -> None:
        self.app.close()


def _median_us(fn, n: int, setup=None) -> float:
    """Median time of ``fn()`` (µs); with ``setup``, of ``fn(setup())``, setup untimed."""
    out = []
    for _ in range(n):
        arg = setup() if setup is not None else None
        t0 = time.perf_counter_ns()
        fn() if setup is None else fn(arg)
        out.append(time.perf_counter_ns() - t0)
    return float(np.median(out)) / 1000


def breakdown(n: int) -> dict[str, float]:
    from wbik.core import load_robot, solve
    from wbik.server import codec

    robot = load_robot("go1")
    payload = stance_request().SerializeToString()
    req = codec.decode_request(payload)
    problem, note = codec.request_to_problem(robot, req)
    result = solve(robot, problem)
    encoder, memo = codec.ReplyEncoder(robot), codec.OptionsMemo()
    # Each validation reads a message decoded afresh (untimed), as a request does: reading the
    # same message again is faster, since its sub-messages' Python wrappers then exist already.
    fresh = lambda: codec.decode_request(payload)  # noqa: E731
    return {
        "decode (SolveRequest.ParseFromString + size check)": _median_us(lambda: codec.decode_request(payload), n),
        "validate → IKProblem (a freshly decoded request)": _median_us(
            lambda r: codec.request_to_problem(robot, r, memo), n, fresh),
        "solve (IK core)": _median_us(lambda: solve(robot, problem), n),
        "encode (ReplyEncoder: SolveReply bytes)": _median_us(lambda: encoder.encode(req, result, note), n),
    }


def profile(svc: _InProcess, n: int, out: Path) -> Path:
    from pyinstrument import Profiler

    p = Profiler(interval=0.0002)
    p.start()
    for _ in range(n):
        svc.request()
    p.stop()
    out.mkdir(parents=True, exist_ok=True)
    (out / "profile_request_path.txt").write_text(p.output_text(unicode=True, color=False))
    (out / "profile_request_path.html").write_text(p.output_html())
    return out / "profile_request_path.txt"


def cpu_in_process(svc: _InProcess, n: int) -> tuple[float, float]:
    """(calling thread, whole process with its MCAP writer process) CPU µs per request."""
    me = psutil.Process()
    for _ in range(20):
        svc.request()
    time.sleep(0.3)
    t0, p0 = time.thread_time(), tree_cpu_s(me)
    for _ in range(n):
        svc.request()
    t1 = time.thread_time()
    time.sleep(0.3)  # let the writer finish what these requests queued
    p1 = tree_cpu_s(me)
    return (t1 - t0) / n * 1e6, (p1 - p0) / n * 1e6


def allocations(svc: _InProcess, n: int) -> tuple[float, float]:
    """(median transient peak bytes per request, retained bytes per request after n requests)."""
    for _ in range(50):
        svc.request()
    tracemalloc.start()
    try:
        peaks = []
        for _ in range(min(n, 300)):
            base, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            svc.request()
            _, peak = tracemalloc.get_traced_memory()
            peaks.append(peak - base)
        time.sleep(0.3)
        gc.collect()
        before, _ = tracemalloc.get_traced_memory()
        for _ in range(n):
            svc.request()
        time.sleep(0.3)  # the writer drains the queue: queued entries are not a leak
        gc.collect()
        after, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return float(np.median(peaks)), (after - before) / n


SERVER_VARIANTS = {  # label → (role, extra arguments; DIR is a temporary log folder)
    "bare queryable (Zenoh alone)": ("bare", []),
    "wbik serve, MCAP log off": ("wbik", []),
    "wbik serve, MCAP log on, no visual channels": ("wbik", ["--log", "DIR", "--no-visuals"]),
    "wbik serve, MCAP log on (default, with visual channels)": ("wbik", ["--log", "DIR"]),
}


def server_cpu_per_request(n: int, duration: float, role: str = "wbik",
                           extra: list[str] | None = None) -> tuple[float, int]:
    """CPU µs per request of a server process (all threads, and its log writer process) answering ``n``
    sequential gets."""
    ep = endpoint()
    with tmpdir() as d:
        with Child(role, "--listen", ep,
                   *[a.replace("DIR", d) for a in (extra if extra is not None else ["--log", "DIR"])]) as server:
            proc = psutil.Process(server.pid)
            key = server.info["keys"][0]
            client = Child("client", "--connect", ep, "--keys", key, "--n", n,
                           "--duration", duration, "--warmup", 0, ready_timeout=0)
            try:
                c0 = tree_cpu_s(proc)
                res = client.result(duration + 90)
                c1 = tree_cpu_s(proc)
            finally:
                client.close()
    count = len(res["per_key"][key]["lat_ns"])
    cpu = c1 - c0
    return cpu / max(1, count) * 1e6, count


def rss_soak(duration: float, progress) -> dict:
    """RSS of a ``wbik serve`` process (MCAP log on) under a saturating client, sampled every second."""
    ep = endpoint()
    samples: list[tuple[float, int]] = []
    with tmpdir() as d:
        with Child("wbik", "--listen", ep, "--log", d) as server:
            proc = psutil.Process(server.pid)
            key = server.info["keys"][0]
            client = Child("client", "--connect", ep, "--keys", key, "--n",
                           100_000_000, "--duration", duration, ready_timeout=0)
            try:
                t0 = time.monotonic()
                next_report = t0 + 60
                while client.proc.poll() is None and time.monotonic() - t0 < duration + 90:
                    samples.append((time.monotonic() - t0, tree_rss(proc)))
                    if time.monotonic() >= next_report:
                        progress(f"soak {time.monotonic() - t0:.0f}/{duration:.0f} s, RSS "
                                 f"{samples[-1][1] / 2**20:.1f} MiB")
                        next_report += 60
                    time.sleep(1.0)
                res = client.result(60)
            finally:
                client.close()
            log_bytes = sum(p.stat().st_size for p in Path(d).glob("*.mcap"))
    t = np.array([s[0] for s in samples])
    rss = np.array([s[1] for s in samples], dtype=float)
    warm = max(5.0, 0.1 * duration)
    after = rss[t >= warm]
    if after.size < 2:
        raise RuntimeError(f"too few RSS samples after warm-up ({rss.size} in all)")
    start = float(np.median(after[: max(1, after.size // 20)]))
    end = float(np.median(after[-max(1, after.size // 20):]))
    replies = len(res["per_key"][key]["lat_ns"])
    return {"start_mib": start / 2**20, "end_mib": end / 2**20, "max_mib": float(rss.max()) / 2**20,
            "growth_pct": 100.0 * (end - start) / start, "replies": replies, "log_mib": log_bytes / 2**20}


def run(args) -> list[dict]:
    quick = args.quick
    n = 300 if quick else 3000
    sec = "cost"
    rows = []
    args.progress("request path breakdown")
    for stage, us in breakdown(n).items():
        rows.append({"section": sec, "metric": f"p50 {stage}", "value": us, "unit": "us"})
    with tmpdir() as d:
        svc = _InProcess(d)
        try:
            args.progress("pyinstrument profile of IKService.handle")
            path = profile(svc, 200 if quick else 2000, Path(args.out))
            args.progress(f"profile written to {path}")
            args.progress("CPU per request, in process")
            thread_us, process_us = cpu_in_process(svc, n)
            args.progress("allocations per request (tracemalloc)")
            peak, retained = allocations(svc, n)
        finally:
            svc.close()
    rows.append({"section": sec, "metric": "CPU per request, in process: request thread",
                 "value": thread_us, "unit": "us"})
    rows.append({"section": sec, "metric": "CPU per request, in process: with the MCAP writer",
                 "value": process_us, "unit": "us"})
    for label, (role, extra) in SERVER_VARIANTS.items():
        args.progress(f"CPU per request over Zenoh: {label}")
        server_us, count = server_cpu_per_request(n, 120.0, role, extra)
        rows.append({"section": sec, "metric": f"CPU per request, {label} ({count} requests)", "value": server_us,
                     "unit": "us", "anchor": {"name": "in process, with writer", "value": process_us}})
    rows.append({"section": sec, "metric": "allocated per request: transient peak (tracemalloc)",
                 "value": peak / 1024, "unit": "KiB"})
    rows.append({"section": sec, "metric": f"allocated per request: retained after {n} requests",
                 "value": retained, "unit": "B"})
    soak = 20.0 if quick else 600.0
    args.progress(f"RSS soak for {soak:g} s under a saturating client")
    s = rss_soak(soak, args.progress)
    rows.append({"section": sec,
                 "metric": f"RSS growth (service + log writer) over {soak:g} s ({s['replies']} requests, "
                           f"{s['start_mib']:.1f} → {s['end_mib']:.1f} MiB)", "value": s["growth_pct"], "unit": "%",
                 "target": f"< {RSS_GROWTH_TARGET:g} %", "passed": s["growth_pct"] < RSS_GROWTH_TARGET})
    rows.append({"section": sec, "metric": "RSS max during the soak", "value": s["max_mib"], "unit": "MiB"})
    rows.append({"section": sec, "metric": "MCAP log written during the soak", "value": s["log_mib"], "unit": "MiB"})
    return rows
