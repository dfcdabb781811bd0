"""The other quadrupeds wbik knows (go2, a1, solo12, anymal_c) walk in physics as the Go1 does: the
walking controller's defaults closed on a MuJoCo model built from each one's URDF, in lockstep.
Short runs and loose bounds; `make bench BENCH_ARGS="--only quadrupeds"` measures their envelope."""

from __future__ import annotations

import numpy as np
import pytest

from wbik.core import load_robot
from wbik.core.walking import BaseCommand, WalkingController, WalkingOptions
from wbik.sim import Simulation
from wbik.sim.lockstep import Lockstep


def _walk(name: str, gait: str, vx: float, seconds: float):
    ctl = WalkingController(load_robot(name), options=WalkingOptions(gait=gait))
    return Lockstep(ctl, Simulation.for_robot(name)).run(seconds, BaseCommand(vx=vx, gait=gait))


@pytest.mark.parametrize("name, gait, vx, seconds", [
    ("go2", "trot", 0.3, 5.0), ("a1", "trot", 0.3, 5.0), ("solo12", "trot", 0.3, 5.0), ("anymal_c", "trot", 0.3, 5.0),
    # the one that needs its own swing apex (Robot.swing_apex): with the Go1's 8 cm anymal_c's walk falls at
    # 4–5.5 s (with its 6 cm: heading within 0.17 rad throughout)
    ("anymal_c", "walk", 0.2, 7.0),
])
def test_walks_forward_at_the_commanded_speed_without_falling_or_turning(name, gait, vx, seconds):
    log = _walk(name, gait, vx, seconds)
    assert not log.fell, f"{name} fell at {log.fell_at:.2f} s"
    v, vy, wz = log.velocity_heading(last=2.0)
    assert abs(v - vx) <= 0.15 * vx, f"{name}: {v:.3f} m/s for {vx}"
    assert abs(vy) <= 0.03 and abs(wz) <= 0.05, f"{name}: vy {vy:.3f} m/s, wz {wz:.3f} rad/s"
    yaw = np.unwrap(log.trace().rpy[:, 2])
    assert np.abs(yaw).max() < 0.25, f"{name}: heading off by {np.abs(yaw).max():.2f} rad"
    assert log.ik_failed == 0
