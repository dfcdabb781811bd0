"""Solve round trip over Zenoh, next to its parts, all measured in one run and interleaved.

- ``solve``: the IK core alone (``wbik.core.solve`` on the decoded stance problem), back to back;
  and each right after an untimed bare get, to show how much slower it runs on the caches that
  a network round leaves behind (as every solve inside a service does);
- ``request path``: the service's whole path without the network (``SolveHandler.handle``: decode,
  validate, solve, encode);
- ``bare get``: eclipse-zenoh's own floor, a queryable answering a reply-sized payload;
- ``round trip``: a client process → a ``wbik`` service process (embedded router, MCAP log on
  with its Foxglove visual channels in a writer process, as ``wbik serve`` runs by default); then
  the same without the visual channels, with the log off, and with the writer on a thread of the
  service's process, to show what the tap costs.

All of them are timed by one client process, in blocks of 100 taken in a fresh random order each
round, so the speed drift of a shared VM (up to 2× over minutes here) falls on every series alike.
The target's four series run first, with only their two servers alive; the variants then run
together, next to the default service again, and are compared within their group.
Client and servers busy-poll as WbikClient and ``wbik serve`` do by default; the bare get and the
round trip are also shown with a client that blocks at once, and with neither end polling. A
solve served by another process over a plain pipe shows what a cross-process request/response
costs on this machine without Zenoh or the codec.

One request at a time. Target: p50(round trip) ≤ p50(bare get) + 1.5 × p50(solve), p99 ≤ 2 ms.
"""

from __future__ import annotations

import json
import os
import time
from contextlib import ExitStack

from harness import Child, endpoint, latency_rows, pct, stance_request, tmpdir
from wbik.server.service import DEFAULT_BUSY_POLL_S
from wbik_client.client import DEFAULT_BUSY_WAIT_S

P99_TARGET_US = 2000.0


def measure_solve(n: int, duration: float) -> tuple[list[float], int]:
    """In-process solve times (µs) of the stance problem, and the reply size in bytes."""
    from wbik.core import load_robot, solve
    from wbik.server import codec

    robot = load_robot("go1")
    req = stance_request()
    problem, note = codec.request_to_problem(robot, req)
    for _ in range(20):
        solve(robot, problem)
    out, t_end = [], time.monotonic() + duration
    for _ in range(n):
        if time.monotonic() > t_end:
            break
        t0 = time.perf_counter_ns()
        result = solve(robot, problem)
        out.append((time.perf_counter_ns() - t0) / 1000)
    size = len(codec.result_to_reply(robot, req, result, note).SerializeToString())
    return out, size


def measure_edge(n: int, duration: float) -> list[float]:
    """``IKService.handle`` (µs): the service's request path minus Zenoh, as ``wbik serve`` builds
    it (MCAP log with its visual channels)."""
    from wbik.server.app import AppOptions, ServiceApp
    from wbik.server.zenoh_config import ZenohOptions

    payload = stance_request().SerializeToString()
    with tmpdir() as d:
        app = ServiceApp(AppOptions(robot="go1", namespace="bench-edge", zenoh=ZenohOptions(mode="peer", listen=[endpoint()]), log_dir=None, log_path=f"{d}/edge.mcap"))
        service, log = app.service, app.mcap
        try:
            for _ in range(20):
                service.handle(payload, time.time_ns())
            out, t_end = [], time.monotonic() + duration
            for _ in range(n):
                if time.monotonic() > t_end:
                    break
                taps: list = []
                t0 = time.perf_counter_ns()
                ok, _ = service.handle(payload, time.time_ns(), taps)
                out.append((time.perf_counter_ns() - t0) / 1000)
                for entry in taps:  # as the service does: logged once the reply is out
                    log.log(*entry)
                assert ok
        finally:
            app.close()
    return out


# The servers a mixed measurement can talk to: procs.py role and arguments (the endpoint is added).
SERVERS = {
    "bare": ("bare", ["--reply-size", "{reply_size}"]),
    "wbik": ("wbik", ["--log", "{logdir}"]),                    # as ``wbik serve`` runs by default
    "wbik-novis": ("wbik", ["--log", "{logdir}", "--no-visuals"]),
    "wbik-nolog": ("wbik", []),
    "wbik-logthread": ("wbik", ["--log", "{logdir}", "--log-in-process"]),   # the writer on a thread of the service
    "wbik-nopoll": ("wbik", ["--log", "{logdir}", "--busy-poll-us", "0"]),  # the service sleeps at once between requests
}


def measure_interleaved(series: list[dict], n: int, duration: float, block: int = 100, progress=None, reply_size: int = 488) -> dict[str, dict]:
    """Latency series measured in interleaved blocks by one client process (procs.py ``mix``).

    A series is ``{"name", "kind": "solve" | "handle" | "get", ...}``; a ``get`` series (and a ``solve`` series to be timed right after a get) names its
    server (a key of :data:`SERVERS`), started here once and shared by the series that use it.
    Returns, per series name, ``{"lat_us": [...], "solve_us": [...], "cpu_us": [...], "errors": k}``
    (the service's solve time and its solving thread's CPU time, from parsed replies).
    """
    wanted = sorted({s["server"] for s in series if s.get("server")})
    with tmpdir() as d, ExitStack() as stack:
        plan_series = []
        where = {}
        for name in wanted:
            role, extra = SERVERS[name]
            ep = endpoint()
            logdir = f"{d}/{name}"
            if "{logdir}" in extra:
                os.makedirs(logdir)
            child = stack.enter_context(Child(role, "--listen", ep, *[a.format(logdir=logdir, reply_size=reply_size) for a in extra]))
            where[name] = (ep, child.info["keys"][0])
        for s in series:
            entry = {k: v for k, v in s.items() if k != "server"}
            if s.get("server"):
                entry["connect"], entry["key"] = where[s["server"]]
            plan_series.append(entry)
        plan = {"series": plan_series, "n": n, "block": block, "duration": duration, "seed": 1}
        if progress:
            progress(f"{len(series)} series × {n} samples in blocks of {block}, interleaved ({len(wanted)} server processes)")
        mix = Child("mix", "--plan", json.dumps(plan), ready_timeout=0)
        try:
            res = mix.result(duration + 120)
        finally:
            mix.close()
    out = res["series"]
    for name, got in out.items():
        if got["errors"]:
            raise RuntimeError(f"series {name!r}: {got['errors']} requests got no reply")
    return out


def run(args) -> list[dict]:
    n, duration = (300, 30.0) if args.quick else (4000, 240.0)
    _, reply_size = measure_solve(20, 5.0)
    poll = DEFAULT_BUSY_WAIT_S * 1e6
    # 1. the target: the round trip and its anchors, with no other server alive
    target = [
        {"name": "solve", "kind": "solve"},
        {"name": "handle", "kind": "handle"},
        {"name": "bare", "kind": "get", "server": "bare", "wait_us": poll},
        {"name": "rt", "kind": "get", "server": "wbik", "wait_us": poll, "parse": True},
        {"name": "solve-cold", "kind": "solve", "server": "bare", "wait_us": poll},  # each solve right after an untimed bare get
    ]
    got = measure_interleaved(target, n, duration, progress=args.progress, reply_size=reply_size)
    # 2. the variants, next to the default service again (more servers alive: compare within it)
    variants = [
        {"name": "solve-2", "kind": "solve"},
        {"name": "rt-2", "kind": "get", "server": "wbik", "wait_us": poll},
        {"name": "rt-novis", "kind": "get", "server": "wbik-novis", "wait_us": poll},
        {"name": "rt-nolog", "kind": "get", "server": "wbik-nolog", "wait_us": poll},
        {"name": "rt-logthread", "kind": "get", "server": "wbik-logthread", "wait_us": poll},
        {"name": "bare-blocking", "kind": "get", "server": "bare", "wait_us": 0},
        {"name": "rt-blocking", "kind": "get", "server": "wbik", "wait_us": 0},
        {"name": "rt-nopoll", "kind": "get", "server": "wbik-nopoll", "wait_us": 0},
        {"name": "pipe", "kind": "pipe", "server_poll_us": DEFAULT_BUSY_POLL_S * 1e6, "wait_us": poll},
        {"name": "pipe-solve", "kind": "pipe", "solve": True, "server_poll_us": DEFAULT_BUSY_POLL_S * 1e6, "wait_us": poll},
    ]
    got.update(measure_interleaved(variants, n // 2, duration, progress=args.progress, reply_size=reply_size))
    lat = {k: v["lat_us"] for k, v in got.items()}
    s, e, b, r = pct(lat["solve"]), pct(lat["handle"]), pct(lat["bare"]), pct(lat["rt"])
    budget = b["p50"] + 1.5 * s["p50"]
    bb, s2 = pct(lat["bare-blocking"]), pct(lat["solve-2"])
    budget_blocking = bb["p50"] + 1.5 * s2["p50"]
    rows = latency_rows("roundtrip", "solve, in process", lat["solve"])
    rows += latency_rows("roundtrip", "solve, in process, each right after a bare get (the caches a network round leaves)", lat["solve-cold"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "solve in process, back to back", "value": s["p50"]}})
    rows += latency_rows("roundtrip", "request path, in process (decode, validate, solve, encode)", lat["handle"], anchors={"p50": {"name": "solve p50", "value": s["p50"]}})
    rows += latency_rows("roundtrip", f"bare zenoh get ({reply_size} B reply)", lat["bare"])
    rows += latency_rows(
        "roundtrip", "solve round trip (client process → wbik serve, log on)", lat["rt"],
        anchors={"p50": {"name": "bare p50 + 1.5 × solve p50", "value": budget}, "p99": {"name": "bare get p99", "value": b["p99"]}},
        targets={"p50": (f"≤ {budget:.0f} us (bare + 1.5 × solve)", r["p50"] <= budget), "p99": (f"≤ {P99_TARGET_US:.0f} us", r["p99"] <= P99_TARGET_US)},
    )
    rows += latency_rows("roundtrip", "solve inside the service during the round trip (reply.solve_time_us)", got["rt"]["solve_us"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "solve in process", "value": s["p50"]}})
    rows += latency_rows("roundtrip", "CPU time of the service's solving thread within that solve (reply.solve_cpu_us)", got["rt"]["cpu_us"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "its wall time", "value": pct(got["rt"]["solve_us"])["p50"]}})
    rows += latency_rows("roundtrip", "[variants, measured together] solve round trip as above (default service)", lat["rt-2"], keys=("p50", "p90", "p99"),
                         anchors={"p50": {"name": "solve in process, same group", "value": s2["p50"]}})
    rows += latency_rows("roundtrip", "solve round trip, MCAP log on without visual channels", lat["rt-novis"], keys=("p50", "p90", "p99"))
    rows += latency_rows("roundtrip", "solve round trip, MCAP log off", lat["rt-nolog"], keys=("p50", "p90", "p99"))
    rows += latency_rows("roundtrip", "solve round trip, MCAP writer on a thread of the service (--log-in-process)", lat["rt-logthread"], keys=("p50", "p90", "p99"))
    rows += latency_rows("roundtrip", "bare zenoh get, client blocks at once (busy_wait_s=0)", lat["bare-blocking"], keys=("p50", "p99"), plot=False)
    rows += latency_rows("roundtrip", "solve round trip, client blocks at once (busy_wait_s=0)", lat["rt-blocking"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "its bare p50 + 1.5 × solve p50", "value": budget_blocking}})
    rows += latency_rows("roundtrip", "solve round trip, neither end busy-polls (--busy-poll-us 0, busy_wait_s=0)", lat["rt-nopoll"], keys=("p50", "p99"), plot=False)
    rows += latency_rows("roundtrip", "one byte to another process and back over a pipe (no Zenoh)", lat["pipe"], keys=("p50", "p99"), plot=False)
    rows += latency_rows("roundtrip", "the stance solve served by another process over a pipe (no Zenoh, no codec)", lat["pipe-solve"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "pipe + solve in process", "value": pct(lat["pipe"])["p50"] + s2["p50"]}})
    rows.append({"section": "roundtrip", "metric": "overhead: p50 round trip − bare get − solve", "value": r["p50"] - b["p50"] - s["p50"], "unit": "us", "anchor": {"name": "request path − solve", "value": e["p50"] - s["p50"]}})
    return rows
