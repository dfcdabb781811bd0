"""The walking controller on the 20 s reference walk (trot forward at 0.5 m/s, turn, step sideways, stop).

- offline: the controller's tick loop run directly (no clock, no transport), on flat ground and on a
  bumpy height field: tick wall time p50/p99, the tick's CPU time p99 (thread time: what the tick
  costs when the machine is shared, preemption excluded), and the share spent in the IK step;
- real time: ``wbik serve`` in a child process (embedded router on a free loopback port, MCAP log
  on, stream at 500 Hz) driven by ``wbik walk``'s publisher in this process for the whole script:
  the share of missed ticks and the loop's own tick compute p50/p99 (RobotState.timing).

Targets at 500 Hz: tick p99 under the 2 ms period; under 0.1 % missed ticks.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from harness import free_port, pct

ROOT = Path(__file__).resolve().parents[2]
PERIOD_US = 2000.0
MISSED_TARGET = 0.1  # %


def offline(terrain_name: str, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from wbik.core import load_robot
    from wbik.core.walking import FlatTerrain, WalkingController, bumps, command_at, scripted_walk
    from wbik.core.walking.script import Segment

    terrain = FlatTerrain() if terrain_name == "flat" else bumps(amplitude=0.04, wavelength=1.0, seed=3)
    ctl = WalkingController(load_robot("go1"), terrain)
    segs = scripted_walk("trot")
    scale = seconds / 20.0
    segs = [Segment(s.duration * scale, s.command) for s in segs]
    dt = 0.002
    n = int(round(seconds / dt))
    tick, cpu, ik = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        cmd = command_at(segs, k * dt)
        t0, c0 = time.perf_counter(), time.thread_time()
        s = ctl.tick(dt, cmd)
        cpu[k] = time.thread_time() - c0
        tick[k] = time.perf_counter() - t0
        ik[k] = s.step.solve_time_s
    return tick * 1e6, cpu * 1e6, ik * 1e6


def realtime(seconds: float, progress) -> dict:
    from wbik.core.walking import scripted_walk
    from wbik.core.walking.script import Segment
    from wbik.server.cli.walk import CommandPublisher, run_walk
    from wbik.v1 import stream_pb2

    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    logdir = tempfile.mkdtemp(prefix="wbik-bench-walk-")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "service"), str(ROOT / "clients")]))
    proc = subprocess.Popen([sys.executable, "-m", "wbik_client.cli", "serve",
                             "--listen", ep, "--log-dir", logdir, "--rate", "500"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=str(ROOT))
    try:
        deadline = time.monotonic() + 60
        for line in proc.stdout:
            if "walking stream" in line or time.monotonic() > deadline:
                break
        threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()
        states = []
        with CommandPublisher("go1", connect=[ep]) as pub:
            if not pub.wait_for_state(20):
                raise RuntimeError("the stream published no state")

            def on_state(sample):  # every state of the walk, beside the publisher's own subscriber
                m = stream_pb2.RobotState()
                m.ParseFromString(sample.payload.to_bytes())
                states.append(m)

            sub = pub.session.declare_subscriber("wbik/go1/state", on_state)
            scale = seconds / 20.0
            segs = [Segment(s.duration * scale, s.command) for s in scripted_walk("trot")]
            progress(f"real-time walk, {seconds:g} s at 500 Hz")
            first = pub.latest().timing
            run_walk(segs, pub, rate=50.0, progress=False)
            time.sleep(0.2)
            sub.undeclare()
            last = states[-1].timing
        ticks = last.ticks_total - first.ticks_total
        missed = last.missed_total - first.missed_total
        compute = np.array([s.timing.compute for s in states if s.timing.ticks_total > first.ticks_total]) * 1e6
        return {"ticks": ticks, "missed": missed, "compute_us": compute, "received": len(states)}
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(logdir, ignore_errors=True)  # the service's log: the bench reads the states it received


def run(args) -> list[dict]:
    seconds = 4.0 if args.quick else 20.0
    rows = []
    for terrain in ("flat", "heightfield"):
        args.progress(f"offline {seconds:g} s walk on {terrain}")
        tick, cpu, ik = offline(terrain, seconds)
        p, pik, pc = pct(tick), pct(ik), pct(cpu)
        anchor = {"name": "500 Hz period", "value": PERIOD_US}
        rows.append({"section": "walk", "metric": f"p50 tick, offline walk on {terrain} (n={len(tick)})",
                     "value": p["p50"], "unit": "us", "anchor": anchor, "samples": [float(x) for x in tick]})
        rows.append({"section": "walk", "metric": f"p99 tick, offline walk on {terrain}",
                     "value": p["p99"], "unit": "us", "anchor": anchor,
                     "target": f"< {PERIOD_US:.0f} us", "passed": bool(p["p99"] < PERIOD_US)})
        rows.append({"section": "walk", "metric": f"p99 tick CPU time (thread), offline walk on {terrain}",
                     "value": pc["p99"], "unit": "us", "anchor": anchor,
                     "target": f"< {PERIOD_US:.0f} us", "passed": bool(pc["p99"] < PERIOD_US)})
        rows.append({"section": "walk", "metric": f"p50 IK step share of the tick ({terrain})",
                     "value": 100.0 * pik["p50"] / p["p50"], "unit": "%"})
    rt = realtime(seconds, args.progress)
    total = rt["ticks"] + rt["missed"]
    share = 100.0 * rt["missed"] / total if total else float("nan")
    rows.append({"section": "walk", "metric": f"missed ticks at 500 Hz, real-time walk ({rt['ticks']} ticks)",
                 "value": share, "unit": "%",
                 "target": f"< {MISSED_TARGET} %", "passed": bool(share < MISSED_TARGET)})
    pc = pct(rt["compute_us"])
    rows.append({"section": "walk", "metric": "p50 loop tick compute, real time", "value": pc["p50"],
                 "unit": "us", "anchor": {"name": "500 Hz period", "value": PERIOD_US}})
    rows.append({"section": "walk", "metric": "p99 loop tick compute, real time", "value": pc["p99"],
                 "unit": "us", "anchor": {"name": "500 Hz period", "value": PERIOD_US},
                 "target": f"< {PERIOD_US:.0f} us", "passed": bool(pc["p99"] < PERIOD_US)})
    return rows


if __name__ == "__main__":
    import argparse

    ns = argparse.Namespace(quick="--quick" in sys.argv, progress=lambda m: print(m, file=sys.stderr))
    for r in run(ns):
        r.pop("samples", None)
        print(r)
