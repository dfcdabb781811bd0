"""The bipeds in MuJoCo, closed loop in lockstep: flat soles in the model, standing still, a short walk.

Short on purpose (a few simulated seconds each); the 20 s walks, the velocities achieved, the push
and the second G1 model are in ``make bench`` (tests/bench/bench_biped.py).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from wbik.core import load_robot
from wbik.core.walking import BaseCommand
from wbik.core.walking.biped_controller import BipedController
from wbik.core.walking.soles import robot_soles
from wbik.sim import Simulation
from wbik.sim.lockstep import Lockstep


@pytest.mark.parametrize("name", ["g1", "talos"])
def test_the_model_stands_on_two_flat_soles(name):
    """Each foot touches the ground with a box whose bottom is the sole (four contact points each,
    the soles' plane ``depth`` below the foot frames), not a sphere at the frame."""
    robot = load_robot(name)
    sim = Simulation.for_robot(name)
    m = sim.mj_model
    soles = robot_soles(robot)
    for sole in soles:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, sole.frame)
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        x0, x1, y0, y1 = sole.box
        np.testing.assert_allclose(m.geom_size[g][:2], [(x1 - x0) / 2, (y1 - y0) / 2])
    ctl = BipedController(robot)
    sim.reset(ctl.q.copy())
    for _ in range(150):
        sim.command(ctl.tick(0.002, BaseCommand(), sim.measure()).motor)
        sim.step(0.002)
    feet = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, s.frame): 0 for s in soles}
    d = sim.mj_data
    for i in range(d.ncon):
        for g in d.contact[i].geom:
            if g in feet:
                feet[g] += 1
    assert list(feet.values()) == [4, 4]
    t = sim.truth()
    np.testing.assert_allclose(t.foot_positions[:, 2], [s.depth for s in soles], atol=2e-3)


def test_the_g1_stands_still_closed_loop():
    ctl = BipedController(load_robot("g1"))
    run = Lockstep(ctl, Simulation.for_robot("g1"))
    log = run.run(3.0, BaseCommand())
    assert not log.fell
    p = np.array(log.position)
    assert np.linalg.norm(p[-1, :2] - p[0, :2]) < 0.01
    assert np.abs(np.array(log.rpy)[:, :2]).max() < 0.02
    s = ctl.tick(0.002, BaseCommand(), run.sim.measure())
    assert s.closed_loop and s.feedforward_status == "ok" and s.motor.tau.any() and s.motor.kp.min() > 0


@pytest.mark.parametrize("name", ["g1", "talos"])
def test_a_short_closed_loop_walk_does_not_fall(name):
    """Four seconds of walking forward at 0.2 m/s on the estimate, the measured DCM and the soles'
    feedforward: no fall, the body moves forward, the IK never fails."""
    ctl = BipedController(load_robot(name))
    run = Lockstep(ctl, Simulation.for_robot(name))
    log = run.run(5.0, lambda t: BaseCommand(vx=0.2) if t > 0.5 else BaseCommand())
    assert not log.fell and log.ik_failed == 0
    p = np.array(log.position)
    assert p[-1, 0] - p[0, 0] > 0.4
    assert abs(np.array(log.rpy)[-1, 2]) < 0.15


def test_menageries_g1_steps_in_place_without_a_fall():
    """MuJoCo Menagerie's G1 (its own inertias, armatures, joint friction and capsule feet) stepping in
    place for 7 s on the plan made for the URDF model: the pendulum with the legs' pivot (plan on the
    CoM's height alone: the robot's DCM lags the plan's, the feedback drives the ZMP to the sole's outer
    edge, the capsule heel rolls and the robot fell at 4.4 s)."""
    from pathlib import Path

    from wbik.sim.menagerie_g1 import menagerie_g1_model

    robot = load_robot("g1")
    ctl = BipedController(robot)   # the default options: gait walk at a zero command steps in place
    run = Lockstep(ctl, Simulation(menagerie_g1_model(Path(__file__).parent / "data" / "menagerie_g1")))
    log = run.run(7.0, lambda t: BaseCommand(gait="walk") if t > 1.0 else BaseCommand())
    assert not log.fell and log.ik_failed == 0
    assert np.abs(np.array(log.rpy)[:, :2]).max() < 0.05
    contacts = np.array(log.contacts)
    assert contacts[len(contacts) // 2:].sum(axis=1).min() == 1   # it does step: single supports in the second half


def test_the_feedforward_keeps_the_centre_of_pressure_off_the_soles_edges():
    """Walking closed loop, the soles' feedforward asks each standing sole for a centre of pressure at least
    ``sole_margin`` inside the model's sole (the swinging leg's momentum asks for the heel and the toe; with
    the model's own corners the QP put it on the edge, where a sole that is not exactly the model's rolls)."""
    from wbik.core.walking.soles import margin

    robot = load_robot("g1")
    ctl = BipedController(robot)
    model_soles = robot_soles(robot)
    ff = ctl.feedback.feedforward
    cops = []
    compute = ff.compute

    def recording(q, *args, **kwargs):
        out = compute(q, *args, **kwargs)
        forces, contacts = out[-1].contact_forces, args[1]
        if forces is not None:
            k = 0
            for i, down in enumerate(contacts):
                if down:
                    f = np.asarray(forces[k:k + len(ff.points[i])])
                    k += len(ff.points[i])
                    if f[:, 2].sum() > 50.0:
                        cops.append((i, (ff.points[i][:, :2] * f[:, 2:3]).sum(axis=0) / f[:, 2].sum()))
        return out

    ff.compute = recording
    run = Lockstep(ctl, Simulation.for_robot("g1"))
    log = run.run(3.5, lambda t: BaseCommand(vx=0.3) if t > 0.5 else BaseCommand())
    assert not log.fell and len(cops) > 1000
    least = min(margin(c, model_soles[i].corners) for i, c in cops)
    assert least >= 0.01 - 1e-6          # the default sole_margin, 1 cm
