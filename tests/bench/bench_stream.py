"""The walking stream of ``wbik serve`` (its own worker process), busy: a subscriber and commands.

``wbik serve`` as users start it (procs.py role ``serve``: log on, the stream at ``--rate``); a
client process publishes trotting base commands (vx = 0.3 m/s) at 50 Hz and subscribes the
setpoints and state, so the loop runs at its full rate. Three runs:

- **500 Hz**: missed ticks (slots the loop skipped, from RobotState.timing), tick compute, command
  → setpoint latency (from publishing BaseCommand #s to the first state that uses it; its floor is
  up to one period plus the tick's compute), setpoint interval at the client (jitter);
- **500 Hz while serving 200 solves/s**: the same stream while a plain client (blocking for its
  reply) asks for the stance solve 200 times a second; a probe process measures the bare get (to a
  bare queryable with its own embedded router) and the solve in process meanwhile, as anchors;
- **1 kHz**: missed ticks and tick compute, no solves;
- **placed**: the 1 kHz run and the run while serving again, with ``wbik serve --solve-cpus 0
  --stream-cpus 1 --stream-priority 80`` (a CPU each, the loop's thread SCHED_FIFO; README,
  Real-time placement). Skipped, and said so, on one CPU or without the right to real-time priority.

Targets: 500 Hz < 0.1 % missed, tick p99 < 2 ms; while serving, < 0.1 % missed and the solve round
trip p50 ≤ bare get p50 + solve p50 + 150 µs, p99 ≤ 1.5 ms; 1 kHz < 0.1 % missed, tick p99 < 500 µs.
"""

from __future__ import annotations

import json
import os
import resource

from harness import Child, endpoint, latency_rows, pct, tmpdir

MISSED_TARGET = 0.1     # %
P99_TARGET_US = {500.0: 2000.0, 1000.0: 500.0}
SOLVE_RATE = 200.0      # solves per second while the stream runs
RT_P99_TARGET_US = 1500.0
OVERHEAD_TARGET_US = 150.0
PLACED = ("--solve-cpus", "0", "--stream-cpus", "1", "--stream-priority", "80")
PLACED_NAME = "placed: stream CPU 1, SCHED_FIFO 80; solve CPU 0"


def can_place() -> str | None:
    """Why the placed runs cannot run here (None: they can)."""
    if len(os.sched_getaffinity(0)) < 2 or not {0, 1} <= os.sched_getaffinity(0):
        return "needs CPUs 0 and 1"
    if os.geteuid() != 0 and resource.getrlimit(resource.RLIMIT_RTPRIO)[0] < 80:
        return "no right to real-time priority 80 (root, CAP_SYS_NICE or ulimit -r)"
    return None


def measure_stream(rate: float, duration: float, solves: float = 0.0, serve_args: tuple[str, ...] = ()) -> dict:
    ep = endpoint()
    with tmpdir() as d, Child("serve", "--listen", ep, "--", "--log-dir", d, "--rate", str(rate),
                              *serve_args) as server:
        streamer = Child("streamer", "--connect", ep, "--duration", duration, ready_timeout=0)
        others = []
        try:
            if solves:
                bare_ep = endpoint()
                bare = Child("bare", "--listen", bare_ep, "--reply-size", "616")
                others.append(bare)
                client = Child("client", "--connect", ep, "--keys", server.info["keys"][0],
                               "--rate", solves, "--n", int(solves * duration * 2),
                               "--duration", duration, "--busy-wait-us", 0, "--parse", ready_timeout=0)
                others.append(client)
                plan = {"series": [{"name": "bare", "kind": "get", "connect": bare_ep, "key": "bench/bare",
                                    "wait_us": 0}, {"name": "solve", "kind": "solve"}],
                        "n": 10**6, "block": 20, "duration": duration, "seed": 2, "rate": 40.0}
                probe = Child("mix", "--plan", json.dumps(plan), ready_timeout=0)
                others.append(probe)
            res = streamer.result(duration + 120)
            if solves:
                got = client.result(duration + 120)["per_key"][server.info["keys"][0]]
                res["rt_us"] = [x / 1000 for x in got["lat_ns"]]
                res["rt_errors"] = got["errors"]
                res["rt_late"] = got["missed"]
                res["solve_us_service"] = got["solve_us"]
                anchors = probe.result(duration + 120)["series"]
                res["bare_us"], res["solve_us"] = anchors["bare"]["lat_us"], anchors["solve"]["lat_us"]
        finally:
            streamer.close()
            for c in others:
                c.close()
    return res


def _stream_rows(sec: str, rate: float, res: dict, duration: float, target_p99: float | None) -> list[dict]:
    missed, ticks = res["missed"], res["ticks"]
    share = 100.0 * missed / (missed + ticks) if ticks else float("nan")
    comp_us = [x * 1e6 for x in res["compute_s"]]
    lat_us = [x / 1000 for x in res["latency_ns"]]
    gaps_us = [x / 1000 for x in res["gaps_ns"]]
    rows = [{"section": sec, "metric": f"missed ticks ({missed} of {missed + (ticks or 0)} slots)",
             "value": share, "unit": "%",
             "target": f"< {MISSED_TARGET} %", "passed": share < MISSED_TARGET}]
    rows += latency_rows(sec, "tick compute", comp_us, keys=("p50", "p99", "max"),
                         anchors={"p50": {"name": "period", "value": 1e6 / rate}},
                         targets={"p99": (f"< {target_p99:.0f} us",
                                          pct(comp_us)["p99"] < target_p99)} if target_p99 else None)
    # A command waits for the next tick (0 to one period), then the tick's compute, then transport.
    rows += latency_rows(sec, "command → setpoint", lat_us, keys=("p50", "p99", "max"),
                         anchors={"p99": {"name": "period + tick compute p99",
                                          "value": 1e6 / rate + pct(comp_us)["p99"]}})
    rows += latency_rows(sec, "setpoint interval at client", gaps_us, keys=("p50", "p99", "max"),
                         plot=False, anchors={"p50": {"name": "period", "value": 1e6 / rate}})
    rows.append({"section": sec, "metric": "setpoints received per second",
                 "value": len(gaps_us) / duration if gaps_us else 0.0,
                 "unit": "Hz", "anchor": {"name": "rate", "value": rate}})
    return rows


def run(args) -> list[dict]:
    duration = 8.0 if args.quick else 60.0
    rows = []
    args.progress(f"stream at 500 Hz for {duration:g} s")
    rows += _stream_rows("stream 500 Hz", 500.0, measure_stream(500.0, duration), duration, P99_TARGET_US[500.0])

    args.progress(f"stream at 500 Hz while serving {SOLVE_RATE:g} solves/s for {duration:g} s")
    rows += _serving_rows(f"stream 500 Hz + {SOLVE_RATE:g} solves/s", duration)

    args.progress(f"stream at 1 kHz for {duration:g} s")
    rows += _stream_rows("stream 1 kHz", 1000.0, measure_stream(1000.0, duration), duration, P99_TARGET_US[1000.0])

    why_not = can_place()
    if why_not:
        args.progress(f"placed runs skipped: {why_not}")
        return rows
    args.progress(f"stream at 1 kHz, {PLACED_NAME}, for {duration:g} s")
    rows += _stream_rows(f"stream 1 kHz, {PLACED_NAME}", 1000.0, measure_stream(1000.0, duration, serve_args=PLACED),
                         duration, P99_TARGET_US[1000.0])
    args.progress(f"stream at 500 Hz while serving {SOLVE_RATE:g} solves/s, {PLACED_NAME}, for {duration:g} s")
    rows += _serving_rows(f"stream 500 Hz + {SOLVE_RATE:g} solves/s, {PLACED_NAME}", duration, PLACED)
    return rows


def _serving_rows(sec: str, duration: float, serve_args: tuple[str, ...] = ()) -> list[dict]:
    res = measure_stream(500.0, duration, SOLVE_RATE, serve_args)
    rows = _stream_rows(sec, 500.0, res, duration, None)[:2]
    b, s, r = pct(res["bare_us"]), pct(res["solve_us"]), pct(res["rt_us"])
    budget = b["p50"] + s["p50"] + OVERHEAD_TARGET_US
    rows += latency_rows(sec, "solve round trip, plain client, meanwhile", res["rt_us"], keys=("p50", "p99", "max"),
                         anchors={"p50": {"name": f"bare p50 + solve p50 + {OVERHEAD_TARGET_US:.0f} "
                                                  "us (probed meanwhile)", "value": budget},
                                  # the transport's own tail in the same minutes (20 Hz, fewer samples)
                                  "p99": {"name": "bare get p99, probed meanwhile", "value": b["p99"]}},
                         targets={"p50": (f"≤ {budget:.0f} us", r["p50"] <= budget),
                                  "p99": (f"≤ {RT_P99_TARGET_US:.0f} us", r["p99"] <= RT_P99_TARGET_US)})
    rows += latency_rows(sec, "bare zenoh get meanwhile (probe, 20 Hz)",
                         res["bare_us"], keys=("p50", "p99"), plot=False)
    rows += latency_rows(sec, "solve in process meanwhile (probe, 20 Hz)",
                         res["solve_us"], keys=("p50", "p99"), plot=False)
    rows += latency_rows(sec, "solve inside the service meanwhile (reply.solve_time_us)",
                         res["solve_us_service"], keys=("p50", "p99"), plot=False)
    rows.append({"section": sec, "metric": "solves answered per second",
                 "value": len(res["rt_us"]) / duration, "unit": "req/s",
                 "anchor": {"name": "asked", "value": SOLVE_RATE}})
    rows.append({"section": sec, "metric": "solve requests unanswered / sent late by the client",
                 "value": float(res["rt_errors"]), "unit": "",
                 "anchor": {"name": "late slots", "value": float(res["rt_late"])}})
    return rows
