"""The ROS 2 suite's fixtures: a ROS domain of its own, the processes a user starts, a ROS 2 peer in the test.

This suite runs in ``.venv-ros2`` (``make test`` runs it after the main suite, with
``--confcutdir=tests/ros2``): rclpy, zenoh and protobuf are importable here, the IK core is not. The
service and the simulator run as processes of ``.venv`` (``wbik serve``, ``wbik sim``), the node as a
process of ``.venv-ros2`` (``wbik ros2``), the ROS 2 peers in this process.

Isolation: each module takes a ROS_DOMAIN_ID no other run on this machine holds (a lock file per domain,
and no UDP socket bound in the domain's port block), Zenoh ports are free loopback ports, and discovery
is ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: nothing leaves 127.0.0.1.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # before any rclpy.init, for this process too
os.environ.pop("ROS_LOCALHOST_ONLY", None)

import rclpy
import zenoh
from rclpy.executors import SingleThreadedExecutor

from wbik.v1 import info_pb2

from wbik_client import protocol as keyexprs

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from helpers import wait_until as wait_for  # noqa: F401 (the tests' deadline polling, from tests/helpers.py)
from ros_domain import take_domain

ROOT = Path(__file__).resolve().parents[2]
WBIK = ROOT / ".venv" / "bin" / "wbik"            # the service and the simulator
WBIK_ROS = Path(sys.executable).with_name("wbik")  # this environment's: `wbik ros2`
DEADLINE = 60.0

if not WBIK.exists():
    raise pytest.UsageError(f"{WBIK} is missing: run the ROS 2 suite through `make test` (it makes .venv first)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    """A command of the user's (``wbik serve``, ``wbik sim``, ``wbik ros2``) as a child process: its output
    kept, a line waited for, stopped with SIGINT (then killed) at the end."""

    def __init__(self, argv: list[str], env: dict[str, str], name: str):
        self.name = name
        self.lines: list[str] = []
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                                     cwd=str(ROOT), stdin=subprocess.DEVNULL)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def output(self) -> str:
        return "\n".join(self.lines[-60:])

    def wait_line(self, text: str, timeout: float = DEADLINE) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if text in line:
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"{self.name} printed no {text!r} (exit {self.proc.poll()}):\n{self.output()}")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(2)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._reader.join(5)
        return self.proc.returncode


@pytest.fixture(scope="module")
def domain():
    d, lock = take_domain()
    yield d
    lock.close()


@pytest.fixture(scope="module")
def env(domain):
    e = dict(os.environ)
    e.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RUST_LOG="error",
             PYTHONUNBUFFERED="1")
    return e


def wait_info(endpoint: str, ns: str, timeout: float = DEADLINE) -> info_pb2.RobotInfo:
    """The RobotInfo of the service at ``endpoint`` once it answers."""
    deadline = time.monotonic() + timeout
    with zenoh.open(keyexprs.client_config([endpoint])) as s:
        while time.monotonic() < deadline:
            for r in s.get(keyexprs.info(ns), timeout=1.0):
                if r.ok is not None:
                    return info_pb2.RobotInfo.FromString(r.ok.payload.to_bytes())
            time.sleep(0.2)
    raise AssertionError(f"no service answered on {keyexprs.info(ns)} at {endpoint}")


def start_serve(env, tmp: Path, *flags: str) -> tuple[Proc, str]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    # no log, no polling, no CPUs kept awake: these tests share two cores with everything else on the machine
    serve = Proc([str(WBIK), "serve", "--listen", ep, "--no-log", "--busy-poll-us", "0", "--no-cpu-latency", *flags],
                 env, "wbik serve")
    try:
        serve.wait_line("wbik: serving" if "--no-stream" in flags else "walking stream")
    except BaseException:
        serve.stop()
        raise
    return serve, ep


def start_bridge(env, ep: str, *flags: str) -> Proc:
    bridge = Proc([str(WBIK_ROS), "ros2", "--connect", ep, *flags], env, "wbik ros2")
    try:
        bridge.wait_line("wbik ros2: node")
    except BaseException:
        bridge.stop()
        raise
    return bridge


class RosPeer:
    """A plain rclpy node in the test, spun by a thread of its own, on the module's domain."""

    def __init__(self, domain: int, name: str = "peer"):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def collect(self, msg_type, topic: str, qos, convert=lambda m: m):
        """A list that fills with ``(receive time ns, convert(msg))`` of each message on ``topic``."""
        got: list = []
        self.node.create_subscription(msg_type, topic, lambda m: got.append((time.time_ns(), convert(m))), qos)
        return got

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10)
        assert not self._thread.is_alive(), "the peer's executor thread did not stop"
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def peer(domain):
    p = RosPeer(domain)
    yield p
    p.close()
