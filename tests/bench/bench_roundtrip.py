"""Solve round trip over Zenoh, as users start the service, next to its parts, interleaved.

- ``solve``: the IK core alone (``wbik.core.solve`` on the decoded stance problem), back to back;
- ``request path``: the service's whole path without the network (``SolveHandler.handle``: decode,
  validate, solve, encode);
- ``bare get``: eclipse-zenoh's own floor, a queryable answering a reply-sized payload with the
  router embedded in its process — the topology of ``wbik serve``, whose solve worker embeds it;
- ``round trip``: a client process → ``wbik serve`` itself (procs.py role ``serve``: supervisor,
  log writer, solve worker with the router, stream worker), as started by default (walking stream
  on, log on), and with ``--no-stream``; each from a plain eclipse-zenoh client that blocks for its
  reply (as a remote user writes it) and from one that polls as ``WbikClient`` does, next to the
  bare get from the same kind of client. Nobody subscribes to the stream here: it idles, as a
  default service with no walking client does (bench_stream measures it busy).

All of them are timed by one client process, in blocks of 100 taken in a fresh random order each
round, so the speed drift of a shared VM (up to 2× over minutes here) falls on every series alike.
The target's series run first, with only their servers alive; the variants (log off, log without
visuals, service not polling, a solve served over a pipe, the solve right after a bare get) then
run together, next to the default service again, and are compared within their group. In that
group the service's request path (``SolveHandler``, no log) is also served by a bare queryable
that stamps each answer with when the query reached its Python and when the answer was ready: the
legs of that round trip (to the server, in it, back) are set next to the same legs of a stamped
bare get and to the request path in process, which says where the overhead over the budget goes.

One request at a time. Targets (default ``wbik serve``, plain client): p50(round trip) ≤
p50(bare get) + p50(solve) + 150 µs; p99 ≤ 1.5 ms.
"""

from __future__ import annotations

import json
import os
import time
from contextlib import ExitStack

from harness import Child, endpoint, latency_rows, pct, stance_request, tmpdir

from wbik.server.service import DEFAULT_BUSY_POLL_S

from wbik_client.client import DEFAULT_BUSY_WAIT_S

P99_TARGET_US = 1500.0
OVERHEAD_TARGET_US = 150.0  # p50 round trip − bare get − solve in process


def measure_solve(n: int, duration: float) -> tuple[list[float], int]:
    """In-process solve times (µs) of the stance problem, and the reply size in bytes."""
    from wbik.core import load_robot, solve as solve_problem
    from wbik.server import codec

    robot = load_robot("go1")
    req = stance_request()
    problem, note = codec.request_to_problem(robot, req)

    def solve(p):  # as the service solves it (a solver kept for the problem's layout)
        return solve_problem(robot, p)

    for _ in range(20):
        solve(problem)
    out, t_end = [], time.monotonic() + duration
    for _ in range(n):
        if time.monotonic() > t_end:
            break
        t0 = time.perf_counter_ns()
        result = solve(problem)
        out.append((time.perf_counter_ns() - t0) / 1000)
    size = len(codec.ReplyEncoder(robot).encode(req, result, note))
    return out, size


def measure_edge(n: int, duration: float) -> list[float]:
    """``IKService.handle`` (µs): the service's request path minus Zenoh, as ``wbik serve`` builds
    it (MCAP log with its visual channels)."""
    from wbik.server.app import AppOptions, ServiceApp
    from wbik.server.zenoh_config import ZenohOptions

    payload = stance_request().SerializeToString()
    with tmpdir() as d:
        app = ServiceApp(AppOptions(robot="go1", namespace="bench-edge",
                                    zenoh=ZenohOptions(mode="peer", listen=[endpoint()]),
                                    log_dir=None, log_path=f"{d}/edge.mcap"))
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
    # ``wbik serve`` as started: stream on, log on
    "serve": ("serve", ["--", "--log-dir", "{logdir}"]),
    "serve-nostream": ("serve", ["--", "--log-dir", "{logdir}", "--no-stream"]),
    "serve-nolog": ("serve", ["--", "--no-log"]),
    "serve-novis": ("serve", ["--", "--log-dir", "{logdir}", "--no-log-visuals"]),
    # the solve worker sleeps at once between requests
    "serve-nopoll": ("serve", ["--", "--log-dir", "{logdir}", "--busy-poll-us", "0"]),
    # the in-process assembly (ServiceApp), one process
    "wbik-nolog": ("wbik", []),
    # stamped (the legs of each round trip): the bare answer, and the service's request path (no log,
    # no stream, no supervisor) served by the same bare queryable
    "bare-stamps": ("bare", ["--reply-size", "{reply_size}", "--stamps"]),
    "bare-handle": ("bare", ["--handle", "--stamps"]),
}


def measure_interleaved(series: list[dict], n: int, duration: float, block: int = 100,
                        progress=None, reply_size: int = 488) -> dict[str, dict]:
    """Latency series measured in interleaved blocks by one client process (procs.py ``mix``).

    A series is ``{"name", "kind": "solve" | "handle" | "get", ...}``; a ``get`` series (and a ``solve`` series to be
    timed right after a get) names its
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
            child = stack.enter_context(Child(role, "--listen", ep,
                                              *[a.format(logdir=logdir, reply_size=reply_size) for a in extra]))
            where[name] = (ep, child.info["keys"][0])
        for s in series:
            entry = {k: v for k, v in s.items() if k != "server"}
            if s.get("server"):
                entry["connect"], entry["key"] = where[s["server"]]
            plan_series.append(entry)
        plan = {"series": plan_series, "n": n, "block": block, "duration": duration, "seed": 1}
        if progress:
            progress(f"{len(series)} series × {n} samples in blocks of {block}, interleaved "
                     f"({len(wanted)} server processes)")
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
    n, duration = (300, 40.0) if args.quick else (3000, 300.0)
    _, reply_size = measure_solve(20, 5.0)
    poll = DEFAULT_BUSY_WAIT_S * 1e6
    # 1. the targets: the default service and --no-stream, plain and polling clients, each next to the bare get
    target = [
        {"name": "solve", "kind": "solve"},
        {"name": "handle", "kind": "handle"},
        {"name": "bare", "kind": "get", "server": "bare", "wait_us": 0},
        {"name": "rt", "kind": "get", "server": "serve", "wait_us": 0, "parse": True},
        {"name": "rt-nostream", "kind": "get", "server": "serve-nostream", "wait_us": 0, "parse": True},
        {"name": "bare-poll", "kind": "get", "server": "bare", "wait_us": poll},
        {"name": "rt-poll", "kind": "get", "server": "serve", "wait_us": poll},
        {"name": "rt-nostream-poll", "kind": "get", "server": "serve-nostream", "wait_us": poll},
    ]
    got = measure_interleaved(target, n, duration, progress=args.progress, reply_size=reply_size)
    # 2. the variants, next to the default service again (more servers alive: compare within it)
    variants = [
        {"name": "solve-2", "kind": "solve"},
        {"name": "rt-2", "kind": "get", "server": "serve", "wait_us": 0},
        {"name": "rt-nolog", "kind": "get", "server": "serve-nolog", "wait_us": 0},
        {"name": "rt-novis", "kind": "get", "server": "serve-novis", "wait_us": 0},
        {"name": "rt-nopoll", "kind": "get", "server": "serve-nopoll", "wait_us": 0},
        # each solve right after an untimed bare get
        {"name": "solve-cold", "kind": "solve", "server": "bare", "wait_us": 0},
        {"name": "pipe", "kind": "pipe", "server_poll_us": DEFAULT_BUSY_POLL_S * 1e6, "wait_us": 0},
        {"name": "pipe-solve", "kind": "pipe", "solve": True,
         "server_poll_us": DEFAULT_BUSY_POLL_S * 1e6, "wait_us": 0},
        # where the round trip goes: the request path in process, and served by a bare queryable, stamped
        {"name": "handle-2", "kind": "handle"},
        {"name": "bare-stamps", "kind": "get", "server": "bare-stamps", "wait_us": 0, "stamps": True},
        {"name": "bare-handle", "kind": "get", "server": "bare-handle", "wait_us": 0, "stamps": True},
    ]
    got.update(measure_interleaved(variants, n // 2, duration, progress=args.progress, reply_size=reply_size))
    lat = {k: v["lat_us"] for k, v in got.items()}
    s, e, b, r = pct(lat["solve"]), pct(lat["handle"]), pct(lat["bare"]), pct(lat["rt"])
    budget = b["p50"] + s["p50"] + OVERHEAD_TARGET_US
    bp, s2 = pct(lat["bare-poll"]), pct(lat["solve-2"])
    sec = "roundtrip"
    rows = latency_rows(sec, "solve, in process", lat["solve"])
    rows += latency_rows(sec, "request path, in process (decode, validate, solve, encode)",
                         lat["handle"], anchors={"p50": {"name": "solve p50", "value": s["p50"]}})
    rows += latency_rows(
        sec, f"bare zenoh get, plain client ({reply_size} B reply, router in the queryable's process)", lat["bare"]
    )
    rows += latency_rows(
        sec, "solve round trip, plain client → wbik serve (default: stream on, log on)", lat["rt"],
        anchors={"p50": {"name": f"bare p50 + solve p50 + {OVERHEAD_TARGET_US:.0f} us", "value": budget},
                 "p99": {"name": "bare get p99", "value": b["p99"]}},
        targets={"p50": (f"≤ {budget:.0f} us (bare + solve + {OVERHEAD_TARGET_US:.0f})", r["p50"] <= budget),
                 "p99": (f"≤ {P99_TARGET_US:.0f} us", r["p99"] <= P99_TARGET_US)},
    )
    rows.append({"section": sec,
                 "metric": "overhead: p50 round trip − bare get − solve (default wbik serve, plain client)",
                 "value": r["p50"] - b["p50"] - s["p50"], "unit": "us",
                 "anchor": {"name": "request path − solve", "value": e["p50"] - s["p50"]}})
    rows += latency_rows(sec, "solve inside the service during the round trip (reply.solve_time_us)",
                         got["rt"]["solve_us"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "solve in process", "value": s["p50"]}})
    rows += latency_rows(sec, "CPU time of the service's solving thread within that solve (reply.solve_cpu_us)",
                         got["rt"]["cpu_us"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "its wall time", "value": pct(got["rt"]["solve_us"])["p50"]}})
    rows += latency_rows(sec, "solve round trip, plain client → wbik serve --no-stream",
                         lat["rt-nostream"], keys=("p50", "p90", "p99"),
                         anchors={"p50": {"name": "bare p50 + solve p50", "value": b["p50"] + s["p50"]}})
    rows += latency_rows(sec, "bare zenoh get, polling client (as WbikClient, 2 ms)",
                         lat["bare-poll"], keys=("p50", "p99"), plot=False)
    rows += latency_rows(sec, "solve round trip, WbikClient-like polling client → wbik serve (default)",
                         lat["rt-poll"], keys=("p50", "p90", "p99"),
                         anchors={"p50": {"name": "its bare p50 + solve p50", "value": bp["p50"] + s["p50"]}})
    rows += latency_rows(sec, "solve round trip, polling client → wbik serve --no-stream",
                         lat["rt-nostream-poll"], keys=("p50", "p90", "p99"), plot=False)
    rows += latency_rows(sec, "[variants, measured together] solve round trip, default service, plain client",
                         lat["rt-2"], keys=("p50", "p90", "p99"),
                         anchors={"p50": {"name": "solve in process, same group", "value": s2["p50"]}})
    rows += latency_rows(sec, "solve round trip, --no-log", lat["rt-nolog"], keys=("p50", "p90", "p99"))
    rows += latency_rows(sec, "solve round trip, --no-log-visuals", lat["rt-novis"], keys=("p50", "p90", "p99"))
    rows += latency_rows(sec, "solve round trip, --busy-poll-us 0 (neither end polls)",
                         lat["rt-nopoll"], keys=("p50", "p99"), plot=False)
    rows += latency_rows(sec, "solve, in process, each right after a bare get (the caches a network round leaves)",
                         lat["solve-cold"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "solve in process, back to back", "value": s2["p50"]}})
    rows += latency_rows(sec, "one byte to another process and back over a pipe (no Zenoh)",
                         lat["pipe"], keys=("p50", "p99"), plot=False)
    rows += _legs_rows(sec, got, s2["p50"])
    rows += latency_rows(sec, "the stance solve served by another process over a pipe (no Zenoh, no codec)",
                         lat["pipe-solve"], keys=("p50", "p99"), plot=False,
                         anchors={"p50": {"name": "pipe + solve in process",
                                          "value": pct(lat["pipe"])["p50"] + s2["p50"]}})
    return rows


def _legs_rows(sec: str, got: dict, solve_p50: float) -> list[dict]:
    """Where a round trip goes: the request path served by a bare queryable (no log, no stream, no
    supervisor) next to the bare answer, each leg from the server's stamps (p50 of each leg)."""
    import numpy as np

    bare, served = np.array(got["bare-stamps"]["legs_us"]), np.array(got["bare-handle"]["legs_us"])
    if not len(bare) or not len(served):
        raise RuntimeError("the stamped series recorded no legs")
    b50, s50 = np.median(bare, axis=0), np.median(served, axis=0)
    h50 = pct(got["handle-2"]["lat_us"])["p50"]
    rows = latency_rows(sec, "[where it goes] the request path served by a bare queryable (no log, stream, supervisor)",
                        got["bare-handle"]["lat_us"], keys=("p50", "p99"), plot=False,
                        anchors={"p50": {"name": "stamped bare get p50 + request path in process p50",
                                         "value": pct(got["bare-stamps"]["lat_us"])["p50"] + h50}})
    for k, leg in enumerate(("to the server's Python", "in the server (decode, validate, solve, encode)",
                             "from the answer to the client")):
        anchor = ({"name": "the request path in process", "value": h50} if k == 1
                  else {"name": "bare get, same leg", "value": float(b50[k])})
        rows.append({"section": sec, "metric": f"p50 leg {leg}, request path served", "value": float(s50[k]),
                     "unit": "us", "anchor": anchor})
    rows.append({"section": sec, "metric": "p50 request path in process − solve in process (same group)",
                 "value": h50 - solve_p50, "unit": "us"})
    return rows
