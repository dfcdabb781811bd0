"""The walking controller closed on a simulated robot's measurements (MuJoCo, the Go1 built from its
URDF), in lockstep: it walks at the commanded speed, does not fall, and the estimator follows the
simulator's ground truth. Looser bounds than ``make bench --only physics`` on shorter runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbik.core import load_robot
from wbik.core.walking import BaseCommand, WalkingController
from wbik.sim import Simulation, menagerie_model
from wbik.sim.lockstep import Lockstep


@pytest.fixture(scope="module")
def trot():
    """10 s of trotting at 0.3 m/s with the measurements fed back (the controller's defaults)."""
    ctl = WalkingController(load_robot("go1"))
    run = Lockstep(ctl, Simulation.for_robot("go1"))
    return run.run(10.0, BaseCommand(vx=0.3, gait="trot"))


def test_trots_at_the_commanded_speed_without_falling(trot):
    assert not trot.fell, f"fell at {trot.fell_at:.2f} s"
    vx, vy, wz = trot.velocity_heading(last=5.0)
    assert abs(vx - 0.3) <= 0.15 * 0.3, f"achieved {vx:.3f} m/s for 0.3"
    assert abs(vy) <= 0.03 and abs(wz) <= 0.05
    assert trot.ik_failed == 0
    z = np.array(trot.position)[:, 2] - np.array(trot.ground)
    assert z.min() > 0.2  # the trunk rides near its plan (0.265 m above the feet), not sagging toward a fall


def test_the_estimate_follows_the_simulators_truth(trot):
    v_rms, drift = trot.estimate_errors(last=5.0)
    assert v_rms < 0.05, f"velocity error {v_rms:.3f} m/s rms"
    assert drift < 0.1, f"position drift {drift:.3f} m over the run"
    est_z = np.array(trot.estimate_position)[:, 2]
    true_z = np.array(trot.position)[:, 2]
    assert np.abs(est_z - true_z)[-2500:].max() < 0.02


def test_the_plan_stays_with_the_robot(trot):
    """Re-anchoring: the plan is never further than its bound (5 cm) from the estimate, so the
    plan and the robot cannot drift apart."""
    off = np.linalg.norm(np.array(trot.estimate_position)[:, :2] - np.array(trot.plan_position)[:, :2], axis=1)
    assert off.max() <= 0.05 + 1e-6
    assert trot.plan_offset().max() < 0.1


def test_open_loop_is_the_plan():
    """Without measurements the controller runs open loop as it always did: no estimate, positions
    and velocities only (no torques, no gains); it falls short of the speed on position servos
    (the reason the loop is closed)."""
    ctl = WalkingController(load_robot("go1"))
    s = ctl.tick(0.002, BaseCommand(vx=0.3))
    assert not s.closed_loop and s.estimate is None and s.feedforward_status == ""
    assert not s.motor.tau.any() and not s.motor.kp.any() and not s.motor.kd.any()
    run = Lockstep(WalkingController(load_robot("go1")), Simulation.for_robot("go1"),
                   closed_loop=False, motors="position")
    log = run.run(6.0, BaseCommand(vx=0.3, gait="trot"))
    assert not log.fell
    assert log.velocity_heading(last=3.0)[0] < 0.8 * 0.3


MENAGERIE = Path(__file__).parent / "data" / "menagerie_go1"


def _sim(model: str) -> Simulation:
    if model == "menagerie":  # a second Go1, made by others: damped joints, soft feet
        return Simulation(menagerie_model(MENAGERIE, motors="pd"))
    return Simulation.for_robot("go1")


@pytest.mark.parametrize("model", ["own", "menagerie"])
def test_stands_level_on_its_plan_after_walking(model):
    """After a walk and a stop the robot stands as planned: level within 0.02 rad, the trunk within
    5 mm of its planned height above its feet; every foot that landed is held on the ground (a
    foot still in the air at its planned touch-down is put down, not held where it was)."""
    ctl = WalkingController(load_robot("go1"))
    run = Lockstep(ctl, _sim(model))
    log = run.run(5.0, lambda t: BaseCommand(vx=0.3, gait="trot") if t < 2.5 else BaseCommand())
    assert not log.fell
    truth = run.sim.truth()
    roll, pitch = truth.rpy[:2]
    assert abs(roll) < 0.02 and abs(pitch) < 0.02, f"stands rolled {roll:+.3f}, pitched {pitch:+.3f} rad"
    radius = ctl.robot.foot_radius
    np.testing.assert_allclose(ctl.feet_targets[:, 2], radius, atol=1e-9)  # the plan's feet on the ground
    # the legs' extension: the trunk above the feet's centres, as planned (soft feet sink: not counted)
    extension = truth.base_position[2] - truth.foot_positions[:, 2].mean()
    planned = ctl.base_target.translation[2] - radius
    assert abs(extension - planned) < 0.005, f"trunk {1e3 * (extension - planned):+.1f} mm off its plan"


@pytest.mark.parametrize("model", ["own", "menagerie"])
def test_trots_sideways_at_the_commanded_speed(model):
    """Sideways at 0.3 m/s, where a landing point chosen once at lift-off let the trunk rock in roll
    until it fell: the swinging feet re-aim with the velocity of each tick."""
    run = Lockstep(WalkingController(load_robot("go1")), _sim(model))
    log = run.run(6.0, BaseCommand(vy=0.3, gait="trot"))
    assert not log.fell, f"fell at {log.fell_at:.2f} s"
    vx, vy, wz = log.velocity_heading(last=3.0)
    assert abs(vy - 0.3) <= 0.1 * 0.3 and abs(vx) < 0.03 and abs(wz) < 0.05, (vx, vy, wz)
    roll = np.array(log.rpy)[-1500:, 0]
    assert np.sqrt(np.mean(roll ** 2)) < 0.12  # rocking, bounded (it grew to a fall)


@pytest.mark.parametrize("model", ["own", "menagerie"])
def test_trots_sideways_without_drifting_backward(model):
    """Sideways at 0.2 m/s the trunk crept backward (5.4 cm per 5 m on the URDF's model, 9.6 cm on
    Menagerie's): the leading feet land late, and pushed by a stance force while still in the air they
    struck the ground and slid, the foot diagonal to them carried the trunk alone and crept. A planned
    stance foot now applies its force once the robot's contact says it touched (:mod:`.landing_load`)."""
    run = Lockstep(WalkingController(load_robot("go1")), _sim(model))
    log = run.run(8.0, BaseCommand(vy=0.2, gait="trot"))
    assert not log.fell, f"fell at {log.fell_at:.2f} s"
    drift = log.lateral_drift(5.0)
    assert drift < 0.05, f"{100 * drift:.1f} cm of drift per 5 m"
    assert abs(log.velocity_heading(last=5.0)[1] - 0.2) <= 0.1 * 0.2
