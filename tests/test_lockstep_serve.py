"""`wbik serve --lockstep` with `wbik sim --lockstep`, separate processes over Zenoh: each tick waits for
the measurement that answers the previous setpoints, so the same commands give the same run, bit for
bit, run after run."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import zenoh

from conftest import free_port
from helpers import Collector, CommandSender
from test_faults_process import WBIK, start_serve, stop
from wbik.server.zenoh_config import ZenohOptions
from wbik.v1 import stream_pb2

from wbik_client import protocol as keyexprs


def _run(tmp_path, name: str, *serve_flags: str) -> dict[str, np.ndarray]:
    """A service, a command held at vx 0.4 from before the simulation starts, 1.5 s of simulated walk."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    serve = start_serve(endpoint, tmp_path / f"logs-{name}", *serve_flags)
    session = zenoh.open(ZenohOptions(mode="client", connect=[endpoint]).to_config())
    try:
        states = Collector(session, keyexprs.state("go1"), stream_pb2.RobotState)
        with CommandSender(session, vx=0.4, gait="trot"):
            # the stream says it is there (and holds the command) before anything is simulated
            assert states.wait(lambda m: m.command_sequence > 0, 30.0) is not None
            record = tmp_path / f"{name}.npz"
            sim = subprocess.run([WBIK, "sim", "--connect", endpoint, "--view", "none", "--duration", "1.5",
                                  "--record", str(record), *(["--lockstep"] if "--lockstep" in serve_flags else [])],
                                 capture_output=True, text=True, timeout=120)
            assert sim.returncode == 0, sim.stdout + sim.stderr
    finally:
        session.close()
        stop(serve)
    with np.load(record) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.slow
def test_a_lockstep_run_is_the_same_run_bit_for_bit(tmp_path):
    a = _run(tmp_path, "a", "--lockstep")
    b = _run(tmp_path, "b", "--lockstep")
    assert len(a["t"]) == len(b["t"]) == 751  # the first measurement, then one per setpoint
    for key in ("position", "rpy", "velocity", "feet", "contacts"):
        assert np.array_equal(a[key], b[key]), key
    assert a["position"][-1, 0] > 0.3  # and it walked
