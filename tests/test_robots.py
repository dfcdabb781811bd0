"""Robot models: every named robot loads, stands inside its limits with bent knees, and knows its legs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbik.core import Configuration, load_robot, robot_names
from wbik.core.robot import planar2, planar3

QUADRUPEDS = ["go1", "go2", "a1", "solo12", "anymal_c"]
HUMANOIDS = ["talos", "g1"]
FLOATING = QUADRUPEDS + HUMANOIDS


def test_every_listed_robot_is_known():
    assert set(FLOATING + ["planar2", "planar3"]) <= set(robot_names())


@pytest.mark.parametrize("name", FLOATING)
def test_floating_robot_stands_inside_its_limits(name):
    r = load_robot(name)
    assert r.floating and r.nq == r.n_joints + 7 and r.nv == r.n_joints + 6
    qj = r.joints_of(r.q_stand)
    assert np.all(qj >= r.q_min) and np.all(qj <= r.q_max)
    c = Configuration(r, r.q_stand)
    feet_z = [c.position(f)[2] for f in r.feet]
    assert min(feet_z) == pytest.approx(0.0, abs=1e-12)  # lowest foot on the ground
    assert c.position(r.base_frame)[2] > 0.1                 # base well above the feet
    expected_feet = 4 if name in QUADRUPEDS else 2
    assert len(r.feet) == expected_feet


@pytest.mark.parametrize("name", FLOATING)
def test_legs_are_the_chains_to_the_feet(name):
    r = load_robot(name)
    seen: set[int] = set()
    for foot in r.feet:
        leg = r.legs[foot]
        assert len(leg) == (3 if name in QUADRUPEDS else 6)
        assert not seen & set(leg.tolist())   # legs share no joint
        seen |= set(leg.tolist())
        # Moving a joint off the leg does not move the foot; moving a leg joint does.
        c0 = Configuration(r, r.q_stand)
        J = c0.jacobian(foot)[:3]
        off_leg = np.setdiff1d(r.idx_v, r.leg_v(foot))
        assert np.allclose(J[:, off_leg], 0.0, atol=1e-12)
        # the leg alone can move the foot anywhere nearby
        assert np.linalg.matrix_rank(J[:, r.leg_v(foot)], tol=1e-3) == 3


@pytest.mark.parametrize("name", QUADRUPEDS)
def test_quadruped_stance_is_bent_kneed(name):
    """Not a straight leg: the hip-to-foot distance is clearly shorter than the straight-leg reach."""
    r = load_robot(name)
    c = Configuration(r, r.q_stand)
    for foot in r.feet:
        hip_joint = r.model.joints[r.model.getJointId(r.joint_names[r.legs[foot][1]])]
        hip = c.data.oMi[r.model.getJointId(r.joint_names[r.legs[foot][1]])].translation
        knee = c.data.oMi[r.model.getJointId(r.joint_names[r.legs[foot][2]])].translation
        foot_p = c.position(foot)
        straight = np.linalg.norm(knee - hip) + np.linalg.norm(foot_p - knee)
        assert np.linalg.norm(foot_p - hip) < 0.95 * straight
        assert hip_joint.nq == 1


def test_urdf_path_loads_with_guessed_feet():
    path = load_robot("go1").urdf_path  # the URDF file example-robot-data installs
    r = load_robot(str(path))
    assert r.floating and set(r.feet) == {"FL_foot", "FR_foot", "RL_foot", "RR_foot"}
    assert r.n_joints == 12


def test_unknown_robot_is_a_key_error():
    with pytest.raises(KeyError, match="unknown robot"):
        load_robot("no_such_robot")


@pytest.mark.parametrize("l1,l2", [(1.0, 1.0), (0.7, 0.3), (2.0, 0.5)])
def test_planar2_forward_kinematics_is_the_textbook_formula(l1, l2):
    r = planar2(l1, l2)
    assert not r.floating and r.nq == r.nv == r.n_joints == 2
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 2)
        p = Configuration(r, q).position("tip")
        assert p == pytest.approx([l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]),
                                   l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1]), 0.0], abs=1e-12)


def test_planar3_and_names():
    r = planar3(0.5, 0.4, 0.3)
    q = np.array([0.2, -0.4, 0.9])
    p = Configuration(r, q).position("tip")
    a = np.cumsum(q)
    assert p[:2] == pytest.approx([0.5 * math.cos(a[0]) + 0.4 * math.cos(a[1]) + 0.3 * math.cos(a[2]),
                                   0.5 * math.sin(a[0]) + 0.4 * math.sin(a[1]) + 0.3 * math.sin(a[2])], abs=1e-12)
    assert load_robot("planar2") is planar2() and load_robot("planar3").n_joints == 3
    assert load_robot("planar2").q_stand == pytest.approx([math.pi / 4, math.pi / 2])


def test_fixed_base_has_no_quaternion_and_refuses_base_tasks():
    import pinocchio as pin

    from wbik.core.tasks import BasePoseTask

    r = planar2()
    q = r.clip(np.array([4.0, -4.0]))
    assert q == pytest.approx([math.pi, -math.pi])   # clipped, nothing renormalised
    with pytest.raises(ValueError, match="fixed base"):
        BasePoseTask.for_robot(r, pin.SE3.Identity())
    assert r.make_q(None, None, [0.1, 0.2]) == pytest.approx([0.1, 0.2])
    assert r.make_q([1, 2, 3], [0, 0, 0, 1], [0.1, 0.2]) == pytest.approx([0.1, 0.2])   # no base: ignored


@pytest.mark.parametrize("bad", [(0.0, 1.0), (-1.0, 1.0), (float("nan"), 1.0)])
def test_planar_rejects_bad_lengths(bad):
    with pytest.raises(ValueError):
        planar2(*bad)


def test_random_q_within_margin():
    r = load_robot("go1")
    rng = np.random.default_rng(1)
    for _ in range(50):
        qj = r.joints_of(r.random_q(rng, margin=0.1))
        span = r.q_max - r.q_min
        assert np.all(qj >= r.q_min + 0.1 * span - 1e-12) and np.all(qj <= r.q_max - 0.1 * span + 1e-12)


def test_every_core_test_module_named_for_the_second_pass_exists():
    """`make test` runs the modules conftest.CORE_TESTS names again without the compiled kernel: a
    module renamed or removed must not drop out of that pass unseen."""
    from pathlib import Path

    from conftest import CORE_TESTS

    here = Path(__file__).parent
    assert {p.stem for p in here.glob("test_*.py")} >= CORE_TESTS
