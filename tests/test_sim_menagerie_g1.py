"""MuJoCo Menagerie's G1 (tests/data/menagerie_g1, mesh visuals stripped) as a second, independently made model."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from wbik.core.robot import load_robot
from wbik.core.walking import BaseCommand
from wbik.core.walking.biped_controller import BipedController
from wbik.sim import Simulation, robot_model
from wbik.sim.lockstep import Lockstep
from wbik.sim.menagerie_g1 import FEET, menagerie_g1_model

DATA = Path(__file__).parent / "data" / "menagerie_g1"


def test_the_copied_files_are_the_ones_source_md_names():
    table = (DATA / "SOURCE.md").read_text()
    for name in ("g1_mjx.xml", "scene_mjx.xml"):
        want = re.search(rf"\| {re.escape(name)} \|.*\| ([0-9a-f]{{64}}) \|", table).group(1)
        assert hashlib.sha256((DATA / name).read_bytes()).hexdigest() == want
    assert "BSD" in (DATA / "LICENSE").read_text()
    assert "mesh" not in (DATA / "g1_mjx.xml").read_text().split("<worldbody>")[1]  # no mesh geom left


def test_joints_and_masses_map_onto_the_urdf_model():
    g1 = load_robot("g1")
    sim = Simulation(menagerie_g1_model(DATA))
    m = sim.mj_model
    assert m.nmesh == 0 and m.nu == g1.n_joints
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, m.njnt)]
    assert sorted(names) == sorted(g1.joint_names)
    ours = Simulation(robot_model(g1)).mj_model
    assert m.body_mass.sum() == pytest.approx(ours.body_mass.sum(), rel=1e-4)
    # its own actuator limits (50 N·m at the ankles, the URDF says 35) and joint friction: a different model
    ankle = g1.joint_names.index("left_ankle_pitch_joint")
    assert sim.mj_model.actuator_forcerange[sim._act[ankle], 1] == 50.0
    assert m.dof_frictionloss[m.jnt_dofadr[1:]].max() == pytest.approx(0.1)
    with pytest.raises(ValueError, match="flat terrain"):
        from wbik.core.walking.terrain import SlopeTerrain

        menagerie_g1_model(DATA, SlopeTerrain(0.1))


def test_the_biped_controller_stands_it_on_its_capsule_feet():
    sim = Simulation(menagerie_g1_model(DATA))
    ctl = BipedController(load_robot("g1"))
    log = Lockstep(ctl, sim).run(2.0, BaseCommand())
    assert not log.fell
    t = sim.truth()
    assert t.contacts.all()
    assert t.foot_forces[:, 2].sum() == pytest.approx(sim.mj_model.body_mass.sum() * 9.81, rel=0.02)
    np.testing.assert_allclose(t.foot_positions[:, 2], 0.035, atol=2e-3)   # the capsules' bottoms on the floor
    assert set(sim.model.feet) == set(FEET)
