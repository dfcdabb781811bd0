"""Kinematics: analytic Jacobians against central finite differences on the Lie group; the 2-link planar
arm in closed form.

Tolerance: with the FD step h = 1e-6 the central difference is exact to O(h²) ≈ 1e-12 (truncation)
plus O(ε/h) ≈ 1e-10 (round-off) times the size of the second derivatives, so analytic and FD
Jacobians must agree to FD_ATOL = 1e-6 absolute (metres or radians per unit tangent step) — far
below any slip such as a sign, a swapped column or a base twist expressed in the wrong frame
(each would be off by order 0.1–1).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings, strategies as st

from wbik.core import load_robot
from wbik.core.kinematics import (
    com_jacobian,
    fd_com_jacobian,
    fd_frame_jacobian,
    fd_jacobian_of,
    frame_jacobian,
    frame_placement,
    frame_position,
)
from wbik.core.robot import planar2

FD_ATOL = 1e-6
ROBOTS = ["go1", "go2", "a1", "solo12", "anymal_c", "talos", "g1", "planar2", "planar3"]


def random_floating_q(robot, rng):
    """Random in-limit joints and a random base pose (position and unit quaternion)."""
    q = robot.random_q(rng, margin=0.02)
    if robot.floating:
        q[:3] = rng.uniform(-1, 1, 3)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
    return q


@pytest.mark.parametrize("name", ROBOTS)
def test_analytic_frame_jacobians_match_finite_differences(name):
    robot = load_robot(name)
    rng = np.random.default_rng(sum(map(ord, name)))
    frames = list(robot.feet) + [robot.base_frame]
    for _ in range(3):
        q = random_floating_q(robot, rng)
        for frame in frames:
            J = frame_jacobian(robot, q, frame)
            J_fd = fd_frame_jacobian(robot, q, frame, step=1e-6)
            assert np.max(np.abs(J - J_fd)) < FD_ATOL, (name, frame)
            if robot.floating or frame != robot.base_frame:   # a fixed base frame never moves
                assert np.max(np.abs(J)) > 0.01   # not comparing zeros with zeros


@pytest.mark.parametrize("name", ["go1", "talos", "planar3"])
def test_com_jacobian_matches_finite_differences(name):
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    q = random_floating_q(robot, rng)
    assert np.max(np.abs(com_jacobian(robot, q) - fd_com_jacobian(robot, q))) < FD_ATOL


def test_finite_difference_detects_a_wrong_base_convention():
    """The FD check is sharp: a WORLD-frame Jacobian (not world-aligned at the frame) fails it."""
    robot = load_robot("go1")
    q = random_floating_q(robot, np.random.default_rng(3))
    J_world = frame_jacobian(robot, q, "FL_foot", reference=pin.ReferenceFrame.WORLD)
    assert np.max(np.abs(J_world - fd_frame_jacobian(robot, q, "FL_foot"))) > 0.05


def test_fd_step_is_configurable_and_converges():
    robot = load_robot("go1")
    q = random_floating_q(robot, np.random.default_rng(4))
    J = frame_jacobian(robot, q, "RR_foot")
    errs = [np.max(np.abs(J - fd_frame_jacobian(robot, q, "RR_foot", step=h))) for h in (1e-2, 1e-3, 1e-4)]
    assert errs[0] > errs[1] > errs[2]          # O(h²): each tenfold smaller step is ~100× better
    assert errs[0] / errs[1] > 30
    with pytest.raises(ValueError):
        fd_jacobian_of(robot, q, lambda x: x[:3], step=0.0)


def test_fk_of_any_frame():
    robot = load_robot("go1")
    q = robot.q_stand
    for frame in ("FL_calf", "base", "FL_foot"):
        assert frame_position(robot, q, frame) == pytest.approx(frame_placement(robot, q, frame).translation)
    # Lifting the base lifts every frame by the same amount.
    q2 = q.copy()
    q2[2] += 0.1
    assert frame_position(robot, q2, "FL_foot") - frame_position(robot,
                                                                 q, "FL_foot") == pytest.approx([0, 0, 0.1], abs=1e-12)


# --- the 2-link planar arm, in closed form -------------------------------------------------------------


def textbook_jacobian(l1, l2, q1, q2):
    """Seed 000 equation (1), errata-corrected."""
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
    return np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])


def test_seed000_numeric_example():
    robot = planar2(1.0, 1.0)
    J = frame_jacobian(robot, np.array([math.pi / 4, math.pi / 2]), "tip")[:2]
    r2 = math.sqrt(2.0)
    assert J == pytest.approx(np.array([[-r2, -1 / r2], [0.0, -1 / r2]]), abs=1e-12)
    # ṗ = J q̇ for q̇ = (1, 0): (−√2, 0)
    assert J @ np.array([1.0, 0.0]) == pytest.approx([-r2, 0.0], abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    l1=st.floats(0.1, 3.0), l2=st.floats(0.1, 3.0),
    q1=st.floats(-math.pi, math.pi), q2=st.floats(-math.pi, math.pi),
)
def test_planar2_jacobian_and_determinant(l1, l2, q1, q2):
    robot = planar2(l1, l2)
    J6 = frame_jacobian(robot, np.array([q1, q2]), "tip")
    J = J6[:2]
    assert J == pytest.approx(textbook_jacobian(l1, l2, q1, q2), abs=1e-12)
    assert np.linalg.det(J) == pytest.approx(l1 * l2 * math.sin(q2), abs=1e-12)
    assert np.allclose(J6[2], 0.0) and np.allclose(J6[3:5], 0.0)   # planar: no z motion, rotation about z only
    assert J6[5] == pytest.approx([1.0, 1.0])


@pytest.mark.parametrize("q2", [0.0, math.pi])
@pytest.mark.parametrize("q1", [-1.0, 0.3, 2.0])
def test_planar2_singular_at_q2_zero_and_pi(q1, q2):
    l1, l2 = 1.0, 0.6
    J = frame_jacobian(planar2(l1, l2), np.array([q1, q2]), "tip")[:2]
    assert abs(np.linalg.det(J)) < 1e-12
    assert np.linalg.matrix_rank(J, tol=1e-9) == 1
    # At q2 = 0 both columns are parallel to (−sin q1, cos q1): motion only perpendicular to the arm.
    direction = np.array([-math.sin(q1), math.cos(q1)])
    for col in J.T:
        assert abs(col[0] * direction[1] - col[1] * direction[0]) < 1e-12
