"""`wbik ros2`: the walking stream's setpoints reaching a ROS 2 subscriber, and what the node costs.

``wbik serve`` as users start it (500 Hz stream, log on), ``wbik ros2`` joined to it (from .venv-ros2, a
ROS domain of this run's, discovery on this machine only), and two subscriber processes side by side for
the same seconds (``ros2_probe.py``): a ROS 2 node (rclpy, Fast DDS) on ``joint_commands``, and the anchor,
a plain Zenoh subscriber of ``wbik/go1/joints``, the path the node itself takes from the service. Latency
is from ``JointSetpoints.stamp`` (the service's clock when its tick finished, just before it publishes) to
the subscriber's callback, on the same clock. The node's CPU is its process's user + system time over the
measured seconds, in % of one core.

Targets: ROS 2 p50 < 1 ms, p99 < 3 ms; the node < 50 % of a core at 500 Hz.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import psutil
from harness import ROOT, Child, child_env, endpoint, latency_rows, pct, tmpdir

sys.path.insert(0, str(ROOT / "tests"))
from ros_domain import take_domain

HERE = ROOT / "tests" / "bench"
ROS_VENV = ROOT / ".venv-ros2"
RATE = 500.0
P50_TARGET_US, P99_TARGET_US = 1000.0, 3000.0
CPU_TARGET = 50.0  # % of a core
WARMUP_S = 3.0


class _Proc:
    """A child whose output is read by a thread; ``wait_for(prefix)`` returns the first such line."""

    def __init__(self, argv, env):
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                                     stdin=subprocess.DEVNULL, cwd=str(ROOT))
        self.lines: list[str] = []
        threading.Thread(target=lambda: [self.lines.append(x.rstrip("\n")) for x in self.proc.stdout],
                         daemon=True).start()

    def wait_for(self, prefix: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if line.startswith(prefix):
                    return line
            if self.proc.poll() is not None and not any(x.startswith(prefix) for x in self.lines):
                break
            time.sleep(0.02)
        raise RuntimeError(f"{self.proc.args[:3]} gave no {prefix!r}: {' | '.join(self.lines[-10:])}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(2)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def measure(duration: float, serve_args: tuple[str, ...] = ()) -> dict:
    import json

    if not (ROS_VENV / "bin" / "wbik").exists():
        raise RuntimeError(f"{ROS_VENV} is missing: `make bench` makes it (make .venv-ros2/.installed)")
    domain, lock = take_domain()
    env = {**child_env(), "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.pop("ROS_LOCALHOST_ONLY", None)
    ep = endpoint()
    procs: list[_Proc] = []
    try:
        with tmpdir() as d, Child("serve", "--listen", ep, "--", "--log-dir", d, "--rate", str(RATE),
                                       *serve_args):
            bridge = _Proc([str(ROS_VENV / "bin" / "wbik"), "ros2", "--connect", ep], env)
            procs.append(bridge)
            bridge.wait_for("wbik ros2: node", 60)
            probe_args = ["--duration", str(duration), "--warmup", str(WARMUP_S)]
            ros = _Proc([str(ROS_VENV / "bin" / "python"), str(HERE / "ros2_probe.py"), "ros", *probe_args], env)
            zen = _Proc([sys.executable, str(HERE / "ros2_probe.py"), "zenoh", "--connect", ep, *probe_args], env)
            procs += [ros, zen]
            ros.wait_for("READY", 60)
            zen.wait_for("READY", 60)
            node = psutil.Process(bridge.proc.pid)
            time.sleep(WARMUP_S)  # the probes' warm-up: discovery, and the node subscribing the stream
            t0, c0 = time.monotonic(), sum(node.cpu_times()[:2])
            time.sleep(duration)
            cpu = 100.0 * (sum(node.cpu_times()[:2]) - c0) / (time.monotonic() - t0)
            results = {}
            for name, p in (("ros", ros), ("zenoh", zen)):
                line = p.wait_for("RESULT", duration + 60)
                results[name] = json.loads(line[len("RESULT"):])
            return {"ros": results["ros"]["latency_us"], "zenoh": results["zenoh"]["latency_us"], "cpu": cpu,
                    "domain": domain}
    finally:
        for p in reversed(procs):
            p.stop()
        lock.close()


def _rows(sec: str, res: dict, duration: float, label: str, with_targets: bool) -> list[dict]:
    ros, zen = res["ros"], res["zenoh"]
    pz, p = pct(zen), pct(ros)
    anchors = {k: {"name": f"bare Zenoh subscriber {k}, same run", "value": pz[k]} for k in ("p50", "p99")}
    targets = {"p50": (f"< {P50_TARGET_US:g} us", p["p50"] < P50_TARGET_US),
               "p99": (f"< {P99_TARGET_US:g} us", p["p99"] < P99_TARGET_US)} if with_targets else None
    rows = latency_rows(sec, f"setpoint publication → ROS 2 subscriber (joint_commands){label}", ros, ("p50", "p99"),
                        anchors=anchors, targets=targets)
    rows += latency_rows(sec, f"setpoint publication → Zenoh subscriber (the anchor){label}", zen, ("p50", "p99"))
    rows.append({"section": sec, "metric": f"setpoints the ROS 2 subscriber received, % of the {len(zen)} the Zenoh "
                                           f"one did in {duration:g} s{label}",
                 "value": 100.0 * len(ros) / max(len(zen), 1), "unit": "%"})
    cpu = {"section": sec, "metric": f"wbik ros2 CPU at {RATE:g} Hz (% of a core){label}", "value": res["cpu"],
           "unit": "%"}
    if with_targets:
        cpu.update(target=f"< {CPU_TARGET:g} %", passed=res["cpu"] < CPU_TARGET)
    return [*rows, cpu]


def run(args) -> list[dict]:
    """As users start `wbik serve` (the targets), then with `--no-log`: the log writer, a process of its own
    on the same two cores, delays the stream's publication itself (the anchor's p99 with it and without)."""
    duration = 3.0 if args.quick else 20.0
    rows = []
    for serve_args, label, targets in (((), "", True), (("--no-log",), ", wbik serve --no-log", False)):
        args.progress(f"wbik serve {' '.join(serve_args)} at {RATE:g} Hz, wbik ros2, a ROS 2 and a Zenoh subscriber "
                      f"for {duration:g} s")
        rows += _rows("ros2", measure(duration, serve_args), duration, label, targets)
    return rows
