"""Shared fixtures: a real Zenoh router in-process on a free loopback port, a service, a client;
and the ``core`` mark on the IK core's tests.

Everything binds to 127.0.0.1; multicast scouting is off, so tests never touch another host.
"""

from __future__ import annotations

import signal
import socket
import subprocess

import pytest
import zenoh

from wbik.server.app import AppOptions, ServiceApp
from wbik.server.zenoh_config import ZenohOptions

from wbik_client import WbikClient

# tests/ros2/ needs ROS 2 (rclpy): `make test` runs it apart, in .venv-ros2 (see the Makefile and its conftest.py)
collect_ignore = ["ros2"]

# The IK core's tests (service/wbik/core, no Zenoh): `make test` runs them a second time with the
# compiled kernel switched off (WBIK_KERNEL=0 pytest -m core), so the numpy path is run as the core
# too, not only compared with the kernel. A test of the kernel itself skips in that pass.
CORE_TESTS = frozenset({
    "test_backends", "test_builder", "test_closed_loop", "test_convergence", "test_diagnostics", "test_estimation",
    "test_feedforward", "test_in_place", "test_kalman", "test_kernel", "test_kinematics", "test_limits",
    "test_methods", "test_oneshot", "test_readme_library", "test_robots", "test_solve", "test_special_cases",
    "test_tasks", "test_walking_quality", "test_walking_units",
})


def pytest_collection_modifyitems(items):
    for item in items:
        if item.module is not None and item.module.__name__.rpartition(".")[2] in CORE_TESTS:
            item.add_marker(pytest.mark.core)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def router():
    """An in-process Zenoh router listening on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(ZenohOptions(mode="router", listen=[endpoint]).to_config())
    yield endpoint
    session.close()


@pytest.fixture
def service(router, tmp_path):
    """A go1 service joined to ``router`` as a peer, logging to tmp_path/service.mcap."""
    opts = AppOptions(robot="go1", zenoh=ZenohOptions(mode="peer", connect=[router]),
                      log_path=str(tmp_path / "service.mcap"))
    app = ServiceApp(opts)
    yield app
    app.close()


@pytest.fixture
def client(router, service):
    c = WbikClient("go1", connect=[router], timeout=5.0)
    assert c.wait_for_service(10.0), "service liveliness token not seen"
    yield c
    c.close()


@pytest.fixture
def served(tmp_path):
    """`wbik serve` with the walking stream on a free port, in its own process; yields (endpoint, log path)."""
    from helpers import USER_ENV, WBIK

    ep = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "serve.mcap"
    proc = subprocess.Popen([WBIK, "serve", "--listen", ep, "--log", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=USER_ENV)
    assert "serving" in proc.stdout.readline()
    assert "walking stream" in proc.stdout.readline()
    yield ep, log
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
