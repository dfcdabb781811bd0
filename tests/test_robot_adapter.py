"""The integrator's guide's robot adapter (docs/robot_adapter.py) against a real `wbik serve`: a MuJoCo
Go1 with its motor law in the adapter closes the loop and walks, as docs/robot-integration.md says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from conftest import free_port
from helpers import Collector, CommandSender
from test_faults_process import WBIK, start_serve, stop
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import stream_pb2

from wbik_client import protocol as keyexprs

ROOT = Path(__file__).resolve().parents[1]
ADAPTER = ROOT / "docs" / "robot_adapter.py"
GUIDE = ROOT / "docs" / "robot-integration.md"


def test_the_guide_names_the_adapter_and_its_length():
    lines = ADAPTER.read_text().splitlines()
    assert f"({len(lines)} lines" in GUIDE.read_text(), "the guide's line count of the adapter is stale"


@pytest.mark.slow
def test_the_adapter_closes_the_loop_and_walks(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    xml = tmp_path / "go1.xml"
    dump = subprocess.run([WBIK, "sim", "--robot", "go1", "--dump-mjcf", str(xml)], capture_output=True, text=True)
    assert dump.returncode == 0, dump.stderr
    serve = start_serve(endpoint, tmp_path / "logs")
    session = zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())
    try:
        states = Collector(session, keyexprs.state("go1"), stream_pb2.RobotState)
        robot = subprocess.Popen([sys.executable, str(ADAPTER), str(xml), endpoint, "8"], stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True)
        assert states.wait(lambda m: m.mode == stream_pb2.LOOP_MODE_CLOSED, 30.0) is not None, "never closed"
        with CommandSender(session, period=0.05, vx=0.3, gait="trot"):
            out, _ = robot.communicate(timeout=60)
        assert robot.returncode == 0, out
        closed = [m for m in states.snapshot() if m.mode == stream_pb2.LOOP_MODE_CLOSED]
        assert len(closed) > 500 and closed[-1].measurement.rejected == 0
        assert max(m.measurement.fused_ticks for m in closed) > 500
    finally:
        session.close()
        stop(serve)
    x, z = (float(v) for v in re.search(r"x = ([-+\d.]+) m, z = ([-+\d.]+) m", out).groups())
    assert x > 0.5 and z > 0.2, out  # walked forward and stands
