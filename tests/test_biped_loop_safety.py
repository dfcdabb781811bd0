"""A biped's closed loop when things go wrong, in lockstep on the simulated G1: the loop closing on a
robot that stands elsewhere than the plan, measurements that stop, a fall (detection, safe mode,
resume), measurements repeated and late as a network delivers them. (The Go1's: test_loop_safety.py.)"""

from __future__ import annotations

import numpy as np

from wbik.core import load_robot
from wbik.core.walking import BaseCommand
from wbik.core.walking.biped_controller import BipedController
from wbik.sim import Push, Simulation
from wbik.sim.link import LinkOptions
from wbik.sim.lockstep import Lockstep

DT = 0.002


def test_closing_the_loop_after_an_open_loop_walk_anchors_the_plan_on_the_robot():
    """The plan walked 0.5 m with nobody measuring; the robot stands at the origin. The first measured
    tick anchors the plan on it (both feet where they are measured, the setpoints its own joints) and
    it then stands still."""
    robot = load_robot("g1")
    ctl = BipedController(robot)
    for _ in range(int(4.0 / DT)):
        ctl.tick(DT, BaseCommand(vx=0.2))
    assert ctl.base_target.translation[0] > 0.4
    sim = Simulation.for_robot("g1")
    sim.reset(BipedController(robot).q.copy())  # standing at the origin
    m = sim.measure()
    s = ctl.tick(DT, BaseCommand(), m, 0.0)
    assert s.anchored and s.closed_loop and s.biped.phase == "stand"
    np.testing.assert_allclose(s.joints, m.joint_positions, atol=5e-3)
    assert np.linalg.norm(s.base_position[:2] - s.estimate.position[:2]) < 0.02
    log = Lockstep(ctl, sim, place=False).run(2.0, BaseCommand())
    assert not log.fell
    assert np.linalg.norm(np.array(log.velocity)[:, :2], axis=1).max() < 0.05


def test_measurements_that_stop_stand_the_biped_and_that_return_anchor_it_again():
    """Standing closed loop, the measurements stop while a walk is commanded: it does not walk, the
    motors keep their gains and a feedforward; after more than the hold, the first measurement anchors
    the plan again."""
    ctl = BipedController(load_robot("g1"))
    sim = Simulation.for_robot("g1")
    run = Lockstep(ctl, sim)
    assert not run.run(1.0, BaseCommand()).fell
    states = []
    for _ in range(int(1.0 / DT)):
        s = ctl.tick(DT, BaseCommand(vx=0.2))
        sim.command(s.motor)
        sim.step(DT)
        states.append(s)
    assert all(s.measurements_lost and not s.closed_loop and s.biped.phase == "stand" for s in states)
    assert all(s.motor.kp.min() > 0 and np.abs(s.motor.tau).max() > 1.0 for s in states)
    truth = sim.truth()
    assert np.abs(truth.rpy[:2]).max() < 0.1
    s = ctl.tick(DT, BaseCommand(), sim.measure(), 0.0)
    assert s.anchored and not s.measurements_lost and not s.fall_reason
    assert not run.run(1.0, BaseCommand()).fell


def test_a_fall_is_detected_and_the_motors_only_damp_until_resume():
    """Pushed over (300 N sideways for 0.2 s while standing): the fall is declared; from then on every
    motor damps (kp 0, q̇ 0, τ 0) around the measured joints and commands are ignored; resume() while
    it lies declares it fallen again; set upright, resume() anchors the plan on it and it stands."""
    robot = load_robot("g1")
    ctl = BipedController(robot)
    sim = Simulation.for_robot("g1", pushes=[Push(0.5, (0.0, 300.0, 0.0), 0.2)])
    log = Lockstep(ctl, sim).run(2.5, BaseCommand(), stop_on_fall=False)
    assert log.fell_at is not None and log.fall_detected_at is not None and ctl.fall_reason
    m = sim.measure()
    s = ctl.tick(DT, BaseCommand(vx=0.2), m, 0.0)
    assert s.fall_reason and s.estimate is not None
    assert not s.motor.kp.any() and not s.motor.dq.any() and not s.motor.tau.any() and s.motor.kd.min() > 0
    np.testing.assert_allclose(s.joints, np.clip(m.joint_positions, robot.q_min, robot.q_max), atol=1e-12)
    assert ctl.tick(DT, BaseCommand(vx=0.2)).fall_reason  # unmeasured: still only damping
    assert ctl.resume()
    assert ctl.tick(DT, BaseCommand(), sim.measure(), 0.0).fall_reason, "resumed lying down: fallen again"
    sim.pushes.clear()
    sim.reset(BipedController(robot).q.copy())  # picked up and set down standing
    assert ctl.resume() and not ctl.resume()
    s = ctl.tick(DT, BaseCommand(), sim.measure(), 0.0)
    assert s.anchored and not s.fall_reason
    log = Lockstep(ctl, sim, place=False).run(2.0, BaseCommand())
    assert not log.fell and log.fall_detected_at is None


def test_a_measurement_is_fused_once_and_late_repeated_ones_still_balance_it():
    """The same measurement handed twice is fused once (the estimate propagated by its age); standing
    and stepping off on measurements 5 ± 2 ms late, 20 % repeated, 1 % lost, the G1 does not fall."""
    ctl = BipedController(load_robot("g1"))
    sim = Simulation.for_robot("g1")
    sim.reset(ctl.q.copy())
    m = sim.measure()
    a = ctl.tick(DT, BaseCommand(), m, 0.0)
    b = ctl.tick(DT, BaseCommand(), m, DT)
    assert a.measurement_fused and not b.measurement_fused and ctl.feedback.age == DT
    link = LinkOptions(latency=0.005, jitter=0.002, repeat=0.2, drop=0.01, seed=3)
    run = Lockstep(BipedController(load_robot("g1")), Simulation.for_robot("g1"), link=link)
    log = run.run(3.0, lambda t: BaseCommand(vx=0.2) if t > 1.0 else BaseCommand())
    assert not log.fell and run.intake.counts.repeated > 0
    assert 0.5 < np.mean(log.fused) < 0.95
