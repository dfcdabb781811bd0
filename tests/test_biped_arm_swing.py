"""The arm swing (core/walking/arm_swing.py): the upper body carries the legs' yaw momentum the other way."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from wbik.core import load_robot
from wbik.core.walking import BaseCommand
from wbik.core.walking.arm_swing import ArmSwing, ArmSwingOptions
from wbik.core.walking.biped_controller import BipedController, biped_options
from wbik.core.walking.footsteps import Footstep

sys.path.insert(0, str(Path(__file__).resolve().parent))
from biped_walk import kinematic_walk, walk_metrics

MENAGERIE_G1 = Path(__file__).resolve().parent / "data" / "menagerie_g1"


@pytest.mark.parametrize("name", ["g1", "talos"])
def test_the_swing_carries_yaw_momentum_alone(name):
    """K: per unit of the upper body's own L_z, no linear momentum and no roll or pitch momentum
    (the centroidal map at the standing pose), and no leg moves."""
    r = load_robot(name)
    sw = ArmSwing(r, ArmSwingOptions(gain=1.0))
    v = np.zeros(r.nv)
    v[np.asarray(r.idx_v)[sw.upper]] = sw.K
    h = pin.computeCentroidalMap(r.model, r.model.createData(), r.q_stand).dot(v)
    np.testing.assert_allclose(h[[0, 1, 3, 4, 5]], [0, 0, 0, 0, 1], atol=1e-9)
    assert sw.enabled and not ArmSwing(r, ArmSwingOptions(gain=0.0)).enabled   # gain 0: off
    assert sw.legs_yaw_momentum(r.q_stand, v) == 0.0


def _yaw_momentum(walk) -> np.ndarray:
    r = walk.controller.robot
    m, d = r.model, r.model.createData()
    out = []
    for k in range(len(walk.q) - 1):
        pin.computeCentroidalMomentum(m, d, walk.q[k], pin.difference(m, walk.q[k], walk.q[k + 1]) / walk.dt)
        out.append(d.hg.angular[2])
    return np.array(out)


def test_the_g1_walks_with_its_yaw_momentum_cancelled():
    """At 0.3 m/s the plan's legs carry ±0.69 N·m·s of yaw momentum, changing sign every step; the
    arms and the waist carry it back: the whole body's |L_z| stays under a quarter of that, with the
    soles still, the joints in their limits."""
    r = load_robot("g1")

    def walk(gain):
        o = biped_options(r)
        o.arm_swing.gain = gain
        return kinematic_walk("g1", lambda t: BaseCommand(0.3) if t >= 0.5 else BaseCommand(), 3.5, options=o)

    plain, swing = walk(0.0), walk(1.0)
    n = int(1.5 / plain.dt)   # the walk under way
    legs = np.percentile(np.abs(_yaw_momentum(plain)[n:]), 99)
    body = np.percentile(np.abs(_yaw_momentum(swing)[n:]), 99)
    assert legs > 0.2
    assert body < 0.25 * legs
    m = walk_metrics(swing)
    assert m.slip < 1e-3 and m.outside_limits == 0 and m.ik_failed == 0
    offsets = np.abs(swing.controller.arm_swing.offset)
    assert 0 < offsets.max() < swing.controller.options.arm_swing.max_offset


def test_menagerie_g1_walks_03():
    """Menagerie's G1 at 0.3 m/s with the default options: the arm swing carries three quarters of the
    legs' yaw momentum back (docs/walking-bipeds.md) and the stride feedback. Without the swing its stance foot
    spins on its toe (no torsional friction, three close contact points) and it falls at 6.5 s."""
    from wbik.sim import Simulation
    from wbik.sim.lockstep import Lockstep
    from wbik.sim.menagerie_g1 import menagerie_g1_model

    r = load_robot("g1")
    o = biped_options(r)
    assert o.arm_swing.gain > 0.0
    run = Lockstep(BipedController(r, options=o), Simulation(menagerie_g1_model(MENAGERIE_G1)))
    log = run.run(8.0, lambda t: BaseCommand(0.3) if t >= 1.0 else BaseCommand())
    assert not log.fell
    assert abs(log.velocity_heading(2.0)[0] - 0.3) < 0.3 * 0.3


def _late_walk(gain: float, seconds: float) -> tuple[float | None, float]:
    """Menagerie's G1 walking vx 0.2 with the loop as late as the wire at its worst: each setpoint applied
    3 ticks late, each measurement 6 ticks old (its age given: a repeated one is older), a fifth of the
    ticks handed the previous one again. (time of the fall or None, forward speed over the last 5 s)."""
    import collections

    from wbik.sim import Simulation
    from wbik.sim.menagerie_g1 import menagerie_g1_model

    r = load_robot("g1")
    o = biped_options(r)
    o.arm_swing.gain = gain
    ctl = BipedController(r, options=o)
    sim = Simulation(menagerie_g1_model(MENAGERIE_G1))
    sim.reset(ctl.q.copy())
    inbox = collections.deque([sim.measure()] * 7, maxlen=7)
    outbox: collections.deque = collections.deque()
    rng = np.random.default_rng(2)
    x, handed = [], inbox[0]
    for k in range(int(round(seconds / 0.002))):
        handed = handed if rng.random() < 0.2 else inbox[0]
        s = ctl.tick(0.002, BaseCommand(0.2) if k * 0.002 >= 1.0 else BaseCommand(), handed, k * 0.002 - handed.time)
        outbox.append(s.motor)
        if len(outbox) > 3:
            sim.command(outbox.popleft())
        sim.step(0.002)
        inbox.append(sim.measure())
        t = sim.truth()
        if abs(t.rpy[0]) > 0.7 or abs(t.rpy[1]) > 0.7:
            return t.time, float("nan")
        x.append(t.base_position[0])
    return None, float((x[-1] - x[-2500]) / 5.0)


def test_the_default_swing_survives_a_loop_as_late_as_the_wire():
    """The swing moves joints the loop controls only as well as it is timely: at full gain, 12–18 ms of
    loop delay turn it into a yaw rocking of its own and Menagerie's G1 falls (here at 11.7 s; over the wire
    in real time, in 2 runs of 2); at the default three quarters it walks (docs/walking-bipeds.md)."""
    default = biped_options(load_robot("g1")).arm_swing.gain
    assert 0.0 < default < 1.0
    fell, vx = _late_walk(default, 14.0)
    assert fell is None and abs(vx - 0.2) <= 0.15 * 0.2, (fell, vx)
    fell_full, _ = _late_walk(1.0, 14.0)   # why the default is not 1 (if it walks now, say so in the docs)
    assert fell_full is not None


def test_the_stride_feedback_lengthens_the_steps_a_robot_lands_short():
    """At a touch-down the footsteps' velocity gains ``stride_feedback`` times the landing's shortfall
    against where the command alone puts the foot, per step period, within ``max_stride_correction``
    of the command; a still command clears it."""
    r = load_robot("g1")
    ctl = BipedController(r)
    o = ctl.options
    for _ in range(int(1.8 / 0.002)):   # open loop: a walk under way, a swing in progress
        ctl.tick(0.002, BaseCommand(0.2))
    assert ctl.scheduler.phase == "single" and ctl._liftoff_support is not None
    side = ctl.scheduler.swing
    b = ctl.base.state
    nominal = ctl._liftoff_nominal
    yaw = ctl._liftoff_support.yaw
    short = Footstep(side, nominal.x - 0.02 * np.cos(yaw), nominal.y - 0.02 * np.sin(yaw), nominal.yaw)
    before = ctl._v_corr.copy()   # what the steps so far asked (the plan's own step adjustments)
    assert np.abs(before).max() < 0.1 * 0.2
    ctl._stride_feedback(side, short)
    np.testing.assert_allclose(ctl._v_corr - before, [o.stride_feedback * 0.02 / o.timing.step, 0.0], atol=1e-9)
    for _ in range(100):
        ctl._stride_feedback(side, short)
    np.testing.assert_allclose(ctl._v_corr[0], o.max_stride_correction * b.vx)
    assert ctl._velocity()[0] == pytest.approx(b.vx * (1 + o.max_stride_correction))
    b.vx = 0.0
    ctl._stride_feedback(side, short)
    assert not ctl._v_corr.any()
