"""The simulated robot: standing under its motors, measurement conventions, determinism, pushes, noise."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from wbik.core.motor import MotorCommand
from wbik.core.robot import load_robot
from wbik.sim import Push, SensorNoise, Simulation

G = 9.81


@pytest.fixture(scope="module")
def go1():
    return load_robot("go1")


def _stand(sim, kp=300.0, kd=5.0, tau=None):
    n = sim.n_joints
    sim.command(MotorCommand(sim.model.q_stand[7:], np.zeros(n), np.full(n, kp),
                             np.full(n, kd), np.zeros(n) if tau is None else tau))


def _stance_torques(robot, q):
    """Joint torques that hold q with the weight shared equally by the four feet: τ = g(q) − Σ Jᵢᵀ fᵢ (quasi-static)."""
    m, d = robot.model, robot.model.createData()
    g = pin.computeGeneralizedGravity(m, d, q)
    pin.computeJointJacobians(m, d, q)
    pin.framesForwardKinematics(m, d, q)
    f = np.array([0.0, 0.0, pin.computeTotalMass(m) * G / len(robot.feet)])
    tau = g.copy()
    for foot in robot.feet:
        J = pin.getFrameJacobian(m, d, robot.frame_id(foot), pin.LOCAL_WORLD_ALIGNED)[:3]
        tau -= J.T @ f
    assert np.abs(tau[:6]).max() < 0.1 * np.abs(tau[6:]).max() + 1.0  # the base is nearly balanced by the feet
    return tau[robot.idx_v]


@pytest.mark.parametrize("name", ["go1", "a1"])
def test_a_high_gain_stand_holds_its_pose(name):
    sim = Simulation.for_robot(name)
    q0 = sim.model.q_stand.copy()
    _stand(sim)
    sim.step(2.0)
    t = sim.truth()
    assert abs(t.base_position[2] - q0[2]) < 0.01
    assert np.abs(t.rpy[:2]).max() < 0.01
    assert np.abs(t.base_position[:2]).max() < 0.01
    assert np.abs(t.q[7:] - q0[7:]).max() < 0.03
    assert t.contacts.all()
    assert t.foot_forces[:, 2].sum() == pytest.approx(sim.mj_model.body_mass.sum() * G, rel=0.01)
    # hard rubber feet: the sphere centres stand one radius above the ground, within a millimetre
    np.testing.assert_allclose(t.foot_positions[:, 2], sim.model.foot_radius, atol=1e-3)


def test_stance_feedforward_removes_the_servo_sag(go1):
    """At a soft kp the stand sags; τ_ff from pinocchio (gravity minus the feet's equal share of the
    weight) holds it."""
    q0 = Simulation.for_robot("go1").model.q_stand
    errors = {}
    for label, tau in (("without", None), ("with", _stance_torques(go1, q0))):
        sim = Simulation.for_robot("go1")
        _stand(sim, kp=20.0, kd=1.0, tau=tau)
        sim.step(2.0)
        errors[label] = np.abs(sim.measure().joint_positions - q0[7:]).max()
    assert errors["without"] > 0.05
    assert errors["with"] < errors["without"] / 4


def test_motor_torque_is_the_clipped_pd_law(go1):
    sim = Simulation.for_robot("go1")
    n = sim.n_joints
    rng = np.random.default_rng(2)
    q_des = sim.model.q_stand[7:] + rng.uniform(-0.3, 0.3, n)
    dq_des = rng.uniform(-1, 1, n)
    kp, kd, tau = rng.uniform(10, 200, n), rng.uniform(0.5, 5, n), rng.uniform(-3, 3, n)
    sim.command(MotorCommand(q_des, dq_des, kp, kd, tau))
    sim.step(sim.h)  # one physics step: the torques of the step are those of its starting state
    sim2 = Simulation.for_robot("go1")
    q, dq = sim2.measure().joint_positions, sim2.measure().joint_velocities
    effort = go1.model.effortLimit[go1.idx_v]
    want = np.clip(kp * (q_des - q) + kd * (dq_des - dq) + tau, -effort, effort)
    np.testing.assert_allclose(sim.measure().joint_torques, want, rtol=1e-9, atol=1e-9)
    assert (np.abs(want) == effort).any()  # the clip was exercised


def test_identical_inputs_give_identical_outputs_bit_for_bit():
    def run():
        sim = Simulation.for_robot("go1", terrain="bumps",
                                   noise=SensorNoise(gyro_std=0.01, accel_std=0.1, joint_position_std=1e-3, seed=4),
                                   pushes=[Push(0.3, (0.0, 40.0, 0.0), 0.1)])
        out = []
        n = sim.n_joints
        for k in range(300):
            q = sim.model.q_stand[7:] + 0.2 * np.sin(0.05 * k + np.arange(n))
            sim.command(MotorCommand(q, np.zeros(n), np.full(n, 80.0), np.full(n, 2.0), np.zeros(n)))
            sim.step(0.002)
            m = sim.measure()
            out.append(np.concatenate([m.joint_positions, m.joint_velocities, m.imu_quat_xyzw,
                                       m.imu_gyro, m.imu_accel, m.contacts, sim.truth().q]))
        return np.array(out), sim

    a, sim = run()
    b, _ = run()
    assert a.tobytes() == b.tobytes()
    # and a reset replays the same run
    sim.reset()
    assert sim.time == 0.0 and np.array_equal(sim.truth().q, sim.model.q_stand)


def test_imu_reads_specific_force_and_gyro_in_base_axes():
    # At rest on flat ground: +g along the base z axis.
    sim = Simulation.for_robot("go1")
    _stand(sim)
    sim.step(1.0)
    m = sim.measure()
    np.testing.assert_allclose(m.imu_accel, [0, 0, G], atol=0.05)
    np.testing.assert_allclose(m.imu_quat_xyzw, sim.truth().base_quat_xyzw)

    # Tilted, in free fall high above the ground: the whole robot falls together, zero specific force.
    q = sim.model.q_stand.copy()
    q[2] = 50.0
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.4, -0.3, 1.0)).coeffs()
    v = np.zeros(sim.mj_model.nv)
    v[0:3] = (0.5, -0.2, 0.1)
    sim.reset(q, v)
    sim.step(0.1)
    np.testing.assert_allclose(sim.measure().imu_accel, 0.0, atol=1e-9)
    R = pin.Quaternion(q[3:7]).matrix()  # reset's v is pinocchio's: base linear velocity in base axes
    np.testing.assert_allclose(sim.truth().base_linear_velocity, R @ v[0:3] + np.array([0.0, 0.0, -G * 0.1]), atol=1e-9)

    # Spinning too: the base origin circles the centre of mass, and the accelerometer reads
    # R₀ᵀ(p̈ − g) over the last physics step (p̈ = Δv/h of the base origin, R₀ at the step's start).
    # The gyro is the base's angular velocity in base axes, as MuJoCo's own gyro sensor has it.
    v[3:6] = (0.3, -0.7, 1.2)
    sim.reset(q, v)
    sim.step(0.1)
    t0 = sim.truth()
    sim.step(sim.h)
    m, t = sim.measure(), sim.truth()
    R0 = pin.Quaternion(t0.base_quat_xyzw).matrix()
    p_dd = (t.base_linear_velocity - t0.base_linear_velocity) / sim.h
    specific = R0.T @ (p_dd - np.array([0.0, 0.0, -G]))
    assert np.linalg.norm(specific) > 0.01
    np.testing.assert_allclose(m.imu_accel, specific, atol=1e-5)
    np.testing.assert_allclose(m.imu_gyro, t.base_angular_velocity_base)
    R = pin.Quaternion(t.base_quat_xyzw).matrix()
    np.testing.assert_allclose(t.base_angular_velocity, R @ t.base_angular_velocity_base)
    mujoco.mj_forward(sim.mj_model, sim.mj_data)
    gyro = sim.mj_data.sensordata[sim._sensor(mujoco.mjtSensor.mjSENS_GYRO, "imu"):][:3]
    np.testing.assert_allclose(m.imu_gyro, gyro, atol=1e-12)
    np.testing.assert_allclose(t.v[0:3], R.T @ t.base_linear_velocity)  # pinocchio: base linear velocity in base axes

    # Standing still on a 10° slope, tilted with it: g in base axes is Rᵀ(0, 0, g).
    sim = Simulation.for_robot("go1", terrain="slope:0.1763")
    _stand(sim)
    sim.step(1.5)
    m, t = sim.measure(), sim.truth()
    R = pin.Quaternion(t.base_quat_xyzw).matrix()
    np.testing.assert_allclose(m.imu_accel, R.T @ [0, 0, G], atol=0.05)
    assert abs(t.rpy[1]) > 0.05  # it did tilt with the slope


def test_joints_map_by_name(go1):
    sim = Simulation.for_robot("go1")
    q0 = sim.model.q_stand.copy()
    q0[2] += 1.0  # in the air for ~0.45 s (the feet start 0.77 m up): nothing resists the legs
    sim.reset(q0)
    k = go1.joint_names.index("RR_calf_joint")
    target = q0[7:].copy()
    target[k] = -1.2
    sim.hold(target, kp=50.0, kd=1.0)
    sim.step(0.3)
    m, t = sim.measure(), sim.truth()
    assert m.joint_positions[k] == pytest.approx(-1.2, abs=0.05)
    others = np.delete(np.arange(go1.n_joints), k)
    assert np.abs(m.joint_positions[others] - q0[7:][others]).max() < 0.05
    # the robot's own kinematics of the measured joints put the feet where MuJoCo has them
    data = go1.model.createData()
    pin.framesForwardKinematics(go1.model, data, t.q)
    for i, foot in enumerate(go1.feet):
        np.testing.assert_allclose(t.foot_positions[i], data.oMf[go1.frame_id(foot)].translation, atol=1e-9)


def test_a_lifted_foot_reads_no_contact(go1):
    sim = Simulation.for_robot("go1")
    _stand(sim)
    sim.step(0.5)
    assert sim.measure().contacts.all()
    q = sim.model.q_stand[7:].copy()
    k = go1.joint_names.index("FL_calf_joint")
    q[k] -= 0.6
    sim.hold(q, kp=300.0, kd=5.0)
    sim.step(0.3)
    m, t = sim.measure(), sim.truth()
    assert not m.contacts[0] and t.foot_forces[0].tolist() == [0.0, 0.0, 0.0]
    assert t.foot_positions[0, 2] > sim.model.foot_radius + 0.01
    assert m.contacts.tolist() == (np.linalg.norm(t.foot_forces, axis=1) > sim.contact_threshold).tolist()
    assert t.foot_forces[:, 2].sum() == pytest.approx(sim.mj_model.body_mass.sum() * G, rel=0.05)


def test_a_push_moves_the_trunk():
    def lateral(pushes):
        sim = Simulation.for_robot("go1", pushes=pushes)
        _stand(sim, kp=100.0, kd=2.0)
        sim.step(0.5)
        y0 = sim.truth().base_position[1]
        ys, vys = [], []
        for _ in range(100):
            sim.step(0.005)
            t = sim.truth()
            ys.append(t.base_position[1] - y0)
            vys.append(t.base_linear_velocity[1])
        return np.array(ys), np.array(vys)

    ys0, vys0 = lateral([])
    assert np.abs(ys0).max() < 1e-3 and np.abs(vys0).max() < 0.01
    ys, vys = lateral([Push(0.55, (0.0, 80.0, 0.0), 0.1)])
    assert np.abs(ys[:8]).max() < 1e-3             # nothing before the push starts (0.55 s)
    assert ys.max() > 0.02 and vys.max() > 0.2     # pushed along +y
    ys, _ = lateral([Push(0.55, (0.0, -80.0, 0.0), 0.1)])
    assert ys.min() < -0.02


def test_steps_are_whole_physics_steps_and_do_not_drift():
    sim = Simulation.for_robot("go1")
    for _ in range(1000):
        sim.step(0.002)
    n = round(2.0 / sim.h)
    assert sim.time == pytest.approx(2.0, abs=1e-12) and sim._steps == n
    for _ in range(3):
        sim.step(0.0013)
    assert sim._steps == n + round(3 * 0.0013 / sim.h)


def test_noise_is_off_by_default_and_has_the_set_spread():
    sim = Simulation.for_robot("go1")
    _stand(sim)
    sim.step(0.5)
    a, b = sim.measure(), sim.measure()
    assert np.array_equal(a.imu_gyro, b.imu_gyro) and np.array_equal(a.joint_positions, b.joint_positions)
    noisy = Simulation.for_robot("go1", noise=SensorNoise(gyro_std=0.02, gyro_bias=(0.01, 0.0, -0.01),
                                                          joint_position_std=0.001, seed=9))
    _stand(noisy)
    noisy.step(0.5)
    truth = noisy.truth()
    gyros = np.array([noisy.measure().imu_gyro for _ in range(4000)]) - truth.base_angular_velocity_base
    assert gyros.std(axis=0) == pytest.approx([0.02] * 3, rel=0.1)
    np.testing.assert_allclose(gyros.mean(axis=0), [0.01, 0.0, -0.01], atol=0.002)
    joints = np.array([noisy.measure().joint_positions for _ in range(2000)]) - truth.q[7:]
    assert joints.std() == pytest.approx(0.001, rel=0.1)


def test_bad_commands_and_resets_are_refused():
    sim = Simulation.for_robot("go1")
    n = sim.n_joints
    with pytest.raises(ValueError, match="shape"):
        sim.command(MotorCommand(np.zeros(n - 1), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)))
    with pytest.raises(ValueError, match="finite"):
        sim.command(MotorCommand(np.full(n, np.nan), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)))
    with pytest.raises(ValueError, match="≥ 0"):
        sim.command(MotorCommand(np.zeros(n), np.zeros(n), -np.ones(n), np.zeros(n), np.zeros(n)))
    with pytest.raises(ValueError, match="configuration"):
        sim.reset(np.zeros(5))
    with pytest.raises(ValueError, match="dt"):
        sim.step(-1.0)
    with pytest.raises(ValueError, match="five numbers"):
        Push.parse("1,2,3")
    with pytest.raises(ValueError, match="duration"):
        Push.parse("1,0,0,0,0")


def test_the_readme_python_example_runs():
    import re
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    reference = (root / "docs" / "reference.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", reference, flags=re.S)
              if b.startswith("# the simulator in Python")]
    assert len(blocks) == 1
    out = subprocess.run([sys.executable, "-c", blocks[0]], capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": f"{root / 'service'}:{root / 'clients'}", "PATH": ""})
    assert out.returncode == 0, out.stderr
    assert "[ True  True  True  True]" in out.stdout  # still standing on all four feet after the push
