"""Feedforward torques: gravity plus the stance-force QP, checked against pinocchio's inverse dynamics.

Conventions checked here: f_i is the force the ground exerts on foot i (world axes, +z up on flat
ground); τ = g_joints(q) − Σ J_i,jointsᵀ f_i; the base rows Σ J_i,baseᵀ f_i = g_base(q) hold. With
those forces applied as external forces at the feet, rnea(q, 0, 0, f_ext) = g(q) − Σ J_iᵀ f_i has
zero base rows and joint rows equal to τ.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import example, given, settings, strategies as st

from helpers import corner_forces
from wbik.core import load_robot
from wbik.core.dynamics import (
    DEFAULT_MU,
    Feedforward,
    FeedforwardOptions,
    GainOptions,
    StanceForceOptions,
    cone_margin,
    contact_frame,
)
from wbik.core.walking import SlopeTerrain

G = 9.81


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


@pytest.fixture(scope="module")
def ff(go1):
    return Feedforward(go1)


def rnea_with_contacts(robot, q, forces):
    """rnea(q, 0, 0, f_ext) with each foot's world force applied at the foot, in its parent joint's frame."""
    m = robot.model
    d = m.createData()
    pin.framesForwardKinematics(m, d, q)
    fext = pin.StdVec_Force()
    for _ in range(m.njoints):
        fext.append(pin.Force.Zero())
    for foot, f in zip(robot.feet, forces):
        fid = robot.frame_id(foot)
        j = m.frames[fid].parentJoint
        oMi = d.oMi[j]
        f_local = oMi.rotation.T @ f
        arm = oMi.rotation.T @ (d.oMf[fid].translation - oMi.translation)
        fext[j] = fext[j] + pin.Force(f_local, np.cross(arm, f_local))
    return pin.rnea(m, d, q, np.zeros(m.nv), np.zeros(m.nv), fext)


def tilted(robot, roll, pitch, yaw):
    q = robot.q_stand.copy()
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, yaw)).coeffs()
    return q


def test_standing_go1_carries_its_weight_evenly_and_rnea_agrees(go1, ff):
    q = go1.q_stand
    tau, kp, kd, forces, info = ff.compute(q, None, [True] * 4)
    mass = pin.computeTotalMass(go1.model)
    assert info.status == "ok" and info.balanced and not info.fallback
    assert forces[:, 2].sum() == pytest.approx(mass * G, rel=1e-9)
    # the Go1's centre of mass sits near the middle of its stance: each foot ≈ m·g/4 (measured: 31.6–32.7 N of 32.1)
    np.testing.assert_allclose(forces[:, 2], mass * G / 4, rtol=0.05)
    assert np.abs(forces[:, :2]).max() < 1e-3           # no tangential push needed on flat ground
    full = rnea_with_contacts(go1, q, forces)
    np.testing.assert_allclose(full[:6], 0.0, atol=1e-6)
    np.testing.assert_allclose(full[go1.idx_v], tau, atol=1e-9)
    # the knees carry the load: |τ_calf| is a few N·m, in the limits
    assert np.all(np.abs(tau) < ff.effort) and np.abs(tau).max() > 2.0


def test_tilted_base_balances_with_friction(go1, ff):
    q = tilted(go1, 0.1, -0.15, 0.7)
    tau, _, _, forces, info = ff.compute(q, None, [True] * 4)
    assert info.balanced
    full = rnea_with_contacts(go1, q, forces)
    np.testing.assert_allclose(full[:6], 0.0, atol=1e-6)
    np.testing.assert_allclose(full[go1.idx_v], tau, atol=1e-9)
    for f in forces:
        assert cone_margin(f, (0, 0, 1), DEFAULT_MU) >= -1e-9


def test_gravity_matches_pinocchio_for_a_foot_in_the_air(go1, ff):
    """No stance: τ is the legs' own gravity, g_joints(q) of computeGeneralizedGravity."""
    q = go1.q_stand
    tau, _, _, forces, info = ff.compute(q, None, [False] * 4)
    assert info.status == "no_stance" and not info.balanced
    g = pin.computeGeneralizedGravity(go1.model, go1.model.createData(), q)
    np.testing.assert_allclose(tau, g[go1.idx_v], atol=1e-12)
    assert not forces.any()


def test_a_foot_not_yet_down_applies_none_of_its_force(go1, ff):
    """``applied``: the distribution still balances over every planned stance foot, but a foot the robot
    has not put down (λ = 0) is not pushed against the ground: its leg gets the gravity torque alone, the
    feet on the ground keep the share the distribution gave them (not the whole weight), a half-landed
    foot applies half of its force."""
    q = go1.q_stand
    contacts = [True] * 4
    tau_all, _, _, f_all, info_all = ff.compute(q, None, contacts)
    tau, _, _, forces, info = ff.compute(q, None, contacts, applied=[0.0, 1.0, 1.0, 0.5])
    assert info.status == info_all.status == "ok"
    assert not forces[0].any()
    np.testing.assert_allclose(forces[1:3], f_all[1:3], atol=1e-12)
    np.testing.assert_allclose(forces[3], 0.5 * f_all[3], atol=1e-12)
    g = pin.computeGeneralizedGravity(go1.model, go1.model.createData(), q)[go1.idx_v]
    legs = [np.asarray(go1.legs[f], dtype=int) for f in go1.feet]
    np.testing.assert_allclose(tau[legs[0]], g[legs[0]], atol=1e-12)           # FL: its own gravity only
    np.testing.assert_allclose(tau[legs[1]], tau_all[legs[1]], atol=1e-12)    # FR: as planned
    assert abs(tau[legs[3]] - g[legs[3]]).max() < abs(tau_all[legs[3]] - g[legs[3]]).max()
    with pytest.raises(ValueError):
        ff.compute(q, None, contacts, applied=[1.0, 1.0, 1.0])
    with pytest.raises(ValueError):
        ff.compute(q, None, contacts, applied=[1.5, 1.0, 1.0, 1.0])


@pytest.mark.parametrize("pair", [(0, 3), (1, 2)])
def test_trot_pair_stays_in_the_cones_and_reports_the_unbalanced_moment(go1, ff, pair):
    """Two diagonal feet cannot hold the moment of gravity about their line: the QP returns the closest
    distribution inside the cones and says how far from balance it is (for the Go1 ~0.3 N, ~0.15 N·m)."""
    contacts = [i in pair for i in range(4)]
    tau, _, _, forces, info = ff.compute(go1.q_stand, None, contacts)
    assert not info.fallback and info.n_stance == 2
    for i in range(4):
        if i in pair:
            assert cone_margin(forces[i], (0, 0, 1), DEFAULT_MU) >= -1e-6 * ff.weight
        else:
            assert not forces[i].any()
    assert forces[:, 2].sum() == pytest.approx(ff.weight, rel=0.02)
    assert info.status == ("ok" if info.balanced else "unbalanced")
    assert info.balanced == (max(info.force_residual,
                                 info.torque_residual / ff.length) <= ff.options.balance_tolerance * ff.weight)
    # the residual reported is the one of the returned forces: the base rows of rnea
    full = rnea_with_contacts(go1, go1.q_stand, forces)
    assert np.linalg.norm(full[:3]) == pytest.approx(info.force_residual, rel=1e-6, abs=1e-9)
    np.testing.assert_allclose(full[go1.idx_v], tau, atol=1e-9)


def test_front_feet_alone_cannot_hold_the_robot(go1, ff):
    _, _, _, forces, info = ff.compute(go1.q_stand, None, [True, True, False, False])
    assert info.status == "unbalanced" and not info.balanced and not info.fallback
    assert info.torque_residual > 1.0           # the rear half's weight tips it (measured ~13 N·m)
    for f in forces[:2]:
        assert cone_margin(f, (0, 0, 1), DEFAULT_MU) >= -1e-6 * ff.weight


def test_extra_wrench_and_desired_acceleration(go1, ff):
    """A desired CoM acceleration a (world) makes the contacts push m·(a − g) in total."""
    mass = ff.mass
    a = np.array([0.8, -0.4, 1.0])
    _, _, _, forces, info = ff.compute(go1.q_stand, None, [True] * 4, base_acceleration=np.r_[a, 0.0, 0.0, 0.0])
    assert info.balanced
    np.testing.assert_allclose(forces.sum(axis=0), mass * (a + [0, 0, G]), rtol=1e-7, atol=1e-6)
    # the same as a wrench: force at the CoM
    _, _, _, forces2, info2 = ff.compute(go1.q_stand, None, [True] * 4,
                                         base_wrench_extra=np.r_[mass * a, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(forces2, forces, atol=1e-6)
    # a yaw torque about the CoM comes out of tangential forces: Σ (p_i − c) × f_i = T
    T = np.array([0.0, 0.0, 5.0])
    _, _, _, forces3, info3 = ff.compute(go1.q_stand, None, [True] * 4, base_wrench_extra=np.r_[0, 0, 0, T])
    assert info3.balanced
    d = go1.model.createData()
    c = pin.centerOfMass(go1.model, d, go1.q_stand)
    pin.framesForwardKinematics(go1.model, d, go1.q_stand)
    feet = np.array([d.oMf[go1.frame_id(f)].translation for f in go1.feet])
    np.testing.assert_allclose(sum(np.cross(p - c, f) for p, f in zip(feet, forces3)), T, atol=1e-5)
    np.testing.assert_allclose(forces3.sum(axis=0), [0, 0, ff.weight], atol=1e-5)


def test_friction_limits_a_sideways_push_and_says_so(go1, ff):
    """Asking for more sideways force than μ·m·g allows: the forces sit on the cone, the status says unbalanced."""
    F = np.array([0.0, 1.5 * DEFAULT_MU * ff.weight, 0.0])
    _, _, _, forces, info = ff.compute(go1.q_stand, None, [True] * 4, base_wrench_extra=np.r_[F, 0, 0, 0])
    assert info.status == "unbalanced" and info.solver_called
    assert forces[:, 1].sum() <= DEFAULT_MU * forces[:, 2].sum() * (1 + 1e-6)
    for f in forces:
        assert cone_margin(f, (0, 0, 1), DEFAULT_MU) >= -1e-6 * ff.weight


def test_sloped_ground_normals(go1, ff):
    """On a 15° slope with its normals the forces stay in the tilted cones and still balance gravity."""
    slope = SlopeTerrain(gx=math.tan(math.radians(15)))
    n = slope.normal(0.0, 0.0)
    _, _, _, forces, info = ff.compute(go1.q_stand, None, [True] * 4, normals=slope)
    assert info.balanced
    np.testing.assert_allclose(forces.sum(axis=0), [0, 0, ff.weight], atol=1e-5)
    for f in forces:
        assert cone_margin(f, n, DEFAULT_MU) >= -1e-6 * ff.weight
    # Σf = m·g vertical on a 15° slope needs a tangential share m·g·sin 15° ≤ μ·m·g·cos 15°: μ = 0.2 < tan 15° cannot
    low = Feedforward(go1, FeedforwardOptions(forces=StanceForceOptions(mu=0.2)))
    _, _, _, forces_low, info_low = low.compute(go1.q_stand, None, [True] * 4, normals=np.tile(n, (4, 1)))
    assert info_low.status == "unbalanced"
    for f in forces_low:
        assert cone_margin(f, n, 0.2) >= -1e-6 * ff.weight


def test_contact_frame_is_orthonormal_with_the_normal_last():
    for n in ([0, 0, 1], [0.3, -0.2, 1.0], [1.0, 0.0, 0.1], [0, 1, 0]):
        C = contact_frame(n)
        np.testing.assert_allclose(C.T @ C, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(C[:, 2], np.asarray(n) / np.linalg.norm(n), atol=1e-12)
        assert np.linalg.det(C) == pytest.approx(1.0)
    np.testing.assert_allclose(contact_frame([0, 0, 1]), np.eye(3), atol=1e-12)
    with pytest.raises(ValueError):
        contact_frame([0, 0, 0])


def test_gains_stance_vs_swing_scaled_by_the_load(go1, ff):
    """Stance and swing legs get their own gains; the Go1 (the reference robot) gets the reference
    gains on every joint (within its 0.1 % load rounding), a smaller robot softer ones."""
    from wbik.core.dynamics.gains import JointGains, robot_load

    contacts = [True, False, False, True]
    _, kp, kd, _, _ = ff.compute(go1.q_stand, None, contacts)
    o = GainOptions()
    s = robot_load(go1) / o.reference_load
    assert s == pytest.approx(1.0, rel=1e-3)
    for foot, down in zip(go1.feet, contacts):
        j = go1.legs[foot]
        np.testing.assert_allclose(kp[j], s * (o.stance_kp if down else o.swing_kp))
        np.testing.assert_allclose(kd[j], s * (o.stance_kd if down else o.swing_kd))
    solo = load_robot("solo12")
    kp_solo, kd_solo = JointGains(solo)([True] * 4)
    load = pin.computeTotalMass(solo.model) * G * 0.223          # 2.5 kg, 0.22 m high: 5.5 N·m
    np.testing.assert_allclose(kp_solo, o.stance_kp * load / o.reference_load, rtol=0.01)
    np.testing.assert_allclose(kd_solo / kp_solo, o.stance_kd / o.stance_kp)
    # a joint is never asked for a stiffness at which 0.05 rad of error saturates it
    talos = load_robot("talos")
    kp_t, _ = JointGains(talos)([True, True])
    effort = talos.model.effortLimit[talos.idx_v]
    assert np.all(kp_t <= effort / 0.05 + 1e-9) and kp_t.max() > 100
    # explicit gains: scale 1 keeps them as given
    kp1, kd1 = JointGains(solo, GainOptions(scale=1.0))([False] * 4)
    np.testing.assert_allclose(kp1, o.swing_kp)
    np.testing.assert_allclose(kd1, o.swing_kd)


def test_qp_backend_failure_falls_back_to_gravity_flagged(go1):
    """A backend that fails is retried once by another (proxqp), and when that fails too it is reported,
    never hidden: τ falls back to the joints' gravity, flagged.

    The failure is real: daqp capped at one active-set change per call cannot settle a QP whose
    cones bind on several feet (a sideways push beyond friction plus a yaw torque).
    """
    from wbik.core.backends import make_backend
    from wbik.core.dynamics.stance_forces import RETRY_BACKEND

    ff = Feedforward(go1)
    wrench = np.r_[0.0, 2.0 * DEFAULT_MU * ff.weight, 0.0, 0.0, 0.0, 30.0]
    _, _, _, exact, ok = ff.compute(go1.q_stand, None, [True] * 4, base_wrench_extra=wrench)
    assert ok.solver_called and not ok.fallback and ff.qp.retries == 0
    ff.qp.backend.max_iterations = 1
    _, _, _, forces, info = ff.compute(go1.q_stand, None, [True] * 4, base_wrench_extra=wrench)
    assert not info.fallback and ff.qp.retries == 1  # the retry solved it, to the same forces
    np.testing.assert_allclose(forces, exact, atol=1e-6 * ff.weight)
    # proxqp's result is refined on its active set (exact whatever its iterations): the retry that fails here
    # is a capped daqp in its place
    assert ff.qp._retry is not None and ff.qp._retry.name == RETRY_BACKEND
    ff.qp._retry = make_backend("daqp")
    ff.qp._retry.max_iterations = 1
    tau, kp, _, forces, info = ff.compute(go1.q_stand, None, [True] * 4, base_wrench_extra=wrench)
    assert info.status == "qp_failed" and info.fallback and not info.balanced and ff.qp.retries == 2
    assert "QP failed" in info.message and "iteration limit" in info.message
    g = pin.computeGeneralizedGravity(go1.model, go1.model.createData(), go1.q_stand)
    np.testing.assert_allclose(tau, g[go1.idx_v])
    assert not forces.any() and kp.shape == (12,)


def test_bad_inputs_fail_loudly(go1, ff):
    with pytest.raises(ValueError):
        ff.compute(np.full(go1.nq, np.nan), None, [True] * 4)
    with pytest.raises(ValueError):
        ff.compute(go1.q_stand, None, [True] * 3)
    with pytest.raises(ValueError):
        StanceForceOptions(f_min=10.0, f_max=5.0).validate()
    with pytest.raises(ValueError):
        Feedforward(load_robot("planar2"))


def _support_margin(points: np.ndarray, c: np.ndarray) -> float:
    """Signed distance of c inside the convex hull of the 2-D points (negative: outside)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    # hull.equations: a·x + b ≤ 0 inside, with unit normals a
    return float(-(hull.equations[:, :2] @ c + hull.equations[:, 2]).max())


@settings(max_examples=60, deadline=None)
@given(
    subset=st.sampled_from([(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3), (0, 1, 2, 3)]),
    joints=st.lists(st.floats(-0.25, 0.25), min_size=12, max_size=12),
    rpy=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-math.pi, math.pi)),
)
# a stance on which daqp cycles (exit flag -2): the QP is solved again by proxqp (StanceForceQP.retries)
@example(subset=(1, 2, 3), rpy=(-0.037109375, 0.0, 0.0),
         joints=[0.0, 0.0, 0.0, 0.0546875, 0.25, 0.0, -0.134765625, -0.23790234419819578, 0.0, 0.0, 0.05859375,
                 0.0937283639571001])
def test_random_stances_on_flat_ground_satisfy_cones_and_balance(go1, ff, subset, joints, rpy):
    """≥ 3 stance feet, random joints and base attitude, flat ground: the forces are inside the cones
    (to 1e-6·m·g); when the centre of mass is over the support polygon (≥ 5 mm inside) vertical forces
    alone could balance it, and the QP's base rows hold to 1e-6·m·g; the info reports what it found."""
    q = go1.q_stand.copy()
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(*rpy)).coeffs()
    q[go1.idx_q] = np.clip(q[go1.idx_q] + np.array(joints), go1.q_min, go1.q_max)
    contacts = [i in subset for i in range(4)]
    tau, _, _, forces, info = ff.compute(q, None, contacts)
    assert not info.fallback
    for i in range(4):
        if contacts[i]:
            assert cone_margin(forces[i], (0, 0, 1), DEFAULT_MU, 0.0, 2 * ff.weight) >= -1e-6 * ff.weight
        else:
            assert not forces[i].any()
    full = rnea_with_contacts(go1, q, forces)
    np.testing.assert_allclose(full[go1.idx_v], tau, atol=1e-8)
    d = go1.model.createData()
    com = pin.centerOfMass(go1.model, d, q)
    pin.framesForwardKinematics(go1.model, d, q)
    feet = np.array([d.oMf[go1.frame_id(go1.feet[i])].translation[:2] for i in subset])
    if _support_margin(feet, com[:2]) >= 0.005:
        assert info.balanced and info.status == "ok"
        np.testing.assert_allclose(forces.sum(axis=0), [0, 0, ff.weight], atol=1e-6 * ff.weight)
        np.testing.assert_allclose(full[:6], 0.0, atol=1e-6 * ff.weight)
    assert info.balanced == (max(info.force_residual,
                                 info.torque_residual / ff.length) <= ff.options.balance_tolerance * ff.weight)


def test_base_feedback_pushes_toward_the_plan(go1, ff):
    """The PD's signs: 1 cm below the plan → a_z = +1 m/s² (the contacts push 1.3 N harder per cm);
    rolled +0.1 rad past the plan → α_x = −0.1·K_p (−5 rad/s²), a moment I_G·α from the feet; yaw is left
    alone, unless asked: then with its own gains."""
    from wbik.core.dynamics import BaseFeedbackGains, base_acceleration

    g = BaseFeedbackGains()
    R = np.eye(3)
    acc = base_acceleration(g, [0, 0, 0.29], R, np.zeros(3), np.zeros(3), [0, 0, 0.30], R)
    np.testing.assert_allclose(acc, [0, 0, 1.0, 0, 0, 0], atol=1e-12)
    _, _, _, forces, info = ff.compute(go1.q_stand, None, [True] * 4, base_acceleration=acc)
    assert info.balanced and forces[:, 2].sum() == pytest.approx(ff.mass * (G + 1.0), rel=1e-7)
    rolled = pin.rpy.rpyToMatrix(0.1, 0.0, 0.0)
    acc = base_acceleration(g, np.zeros(3), rolled, np.zeros(3), np.zeros(3), np.zeros(3), R)
    np.testing.assert_allclose(acc[3:], [-0.1 * g.kp_attitude, 0, 0], atol=1e-9)
    assert g.kp_attitude == 50.0
    yawed = pin.rpy.rpyToMatrix(0.0, 0.0, 0.3)
    assert np.allclose(base_acceleration(g, np.zeros(3), yawed, np.zeros(3), np.zeros(3), np.zeros(3), R), 0.0)
    gy = BaseFeedbackGains(yaw=True)
    a_little = pin.rpy.rpyToMatrix(0.0, 0.0, 0.1)
    turning = base_acceleration(gy, np.zeros(3), a_little, np.zeros(3), [0, 0, 0.2], np.zeros(3), R)
    np.testing.assert_allclose(turning[3:], [0, 0, -0.1 * gy.kp_yaw - 0.2 * gy.kd_yaw], atol=1e-9)
    # velocity feedback and the bounds: 2 m/s too slow asks for 10 m/s², clamped to 5
    acc = base_acceleration(g, np.zeros(3), R, np.zeros(3), np.zeros(3), np.zeros(3), R, plan_velocity=[2.0, 0, 0])
    np.testing.assert_allclose(acc[:3], [g.max_linear, 0, 0])
    # the attitude correction becomes a moment from the feet: Σ (p_i − c) × f_i = I_G·α
    alpha = np.array([-3.0, 2.0, 0.0])
    _, _, _, forces, info = ff.compute(go1.q_stand, None, [True] * 4, base_acceleration=np.r_[0, 0, 0, alpha])
    d = go1.model.createData()
    pin.ccrba(go1.model, d, go1.q_stand, np.zeros(go1.nv))
    c = pin.centerOfMass(go1.model, d, go1.q_stand)
    pin.framesForwardKinematics(go1.model, d, go1.q_stand)
    feet = np.array([d.oMf[go1.frame_id(f)].translation for f in go1.feet])
    assert info.balanced
    np.testing.assert_allclose(sum(np.cross(p - c, f) for p, f in zip(feet, forces)), d.Ig.inertia @ alpha, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), stance=st.sampled_from([(True, True), (True, False), (False, True)]))
def test_a_planned_motion_is_the_dynamics_of_the_forces_the_soles_carry(seed, stance):
    """``motion=(v, a)``: with the soles' corner forces applied, the joints accelerate as planned and the
    base as those forces let it. Checked through pinocchio's rnea with the forces as external forces:
    for the base acceleration that zeroes its rows (M_bb a_b = −rnea_b(q, v, [0, a_j], f_ext)), the
    joint rows are τ. A single sole cannot carry an arbitrary plan, so the base's acceleration differs."""
    from wbik.core.walking.biped_controller import BipedController

    robot = load_robot("g1")
    ff = BipedController(robot).feedback.feedforward
    m, d = robot.model, robot.model.createData()
    rng = np.random.default_rng(seed)
    q = robot.q_stand.copy()
    q[robot.idx_q] += 0.1 * rng.standard_normal(robot.n_joints)
    q = robot.clip(q)
    v, a = 0.3 * rng.standard_normal(m.nv), 0.5 * rng.standard_normal(m.nv)
    tau, _, _, _, info = ff.compute(q, None, list(stance), motion=(v, a))
    free = np.abs(tau) < ff.effort  # a joint at its effort limit is clipped
    assert np.count_nonzero(~free) == info.saturated <= 2
    fext = corner_forces(robot, ff, q, stance, info.contact_forces)
    a0 = a.copy()
    a0[:6] = 0.0
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T
    a_b = np.linalg.solve(M[:6, :6], -pin.rnea(m, d, q, v, a0, fext)[:6])
    a1 = a.copy()
    a1[:6] = a_b
    g = pin.rnea(m, d, q, v, a1, fext)
    weight = pin.computeTotalMass(m) * G
    assert np.abs(g[:6]).max() < 1e-9 * weight
    np.testing.assert_allclose(g[robot.idx_v][free], tau[free], atol=1e-9 * weight)
