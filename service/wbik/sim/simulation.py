"""A legged robot in MuJoCo, driven like a real one: motor commands in, measurements out.

::

    sim = Simulation.for_robot("go1", terrain="bumps")
    sim.reset()                                   # standing on the terrain, motors holding the pose
    sim.command(MotorCommand(q, dq, kp, kd, tau)) # per joint, robot.joint_names order
    sim.step(0.002)                               # physics advances 2 ms (2 steps of 1 ms)
    m = sim.measure()                             # wbik.core.measurement.Measurement
    t = sim.truth()                               # ground truth: base pose and twist, contacts, feet

Conventions (the core's, :mod:`wbik.core.measurement`):

* configurations are pinocchio's: q = (base x y z, quaternion x y z w, joints in
  ``robot.joint_names`` order); velocities v = (base linear velocity in base axes, angular
  velocity in base axes, joint velocities). MuJoCo's own order (its free joint's quaternion is
  w x y z, its linear velocity in world axes) never leaks out; joints map by name;
* a command holds until the next one; the motors run inside MuJoCo at every physics step as
  τ = clip(kp·(q_des − q) + kd·(q̇_des − q̇) + τ_ff, ±effort) (see :mod:`wbik.sim.params`);
* the IMU sits at the base origin in base axes: ``imu_quat_xyzw`` is world ← base, ``imu_gyro``
  the base's angular velocity in base axes, ``imu_accel`` the specific force R_baseᵀ(p̈ − g) over
  the last physics step (≈ (0, 0, +9.81) at rest on flat ground);
* ``contacts`` are per foot (``robot.feet`` order): the ground's normal force on the foot sphere
  (its touch sensor, over the last physics step) above ``contact_threshold`` newtons;
* the same inputs give the same outputs bit for bit (no wall clock, no threads; noise from a
  generator seeded at each reset).

A Simulation owns its MjModel (commands write the motor gains into it); build another for another
run. ``mj_model`` and ``mj_data`` are there for viewers and experiments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from wbik.core.measurement import Measurement
from wbik.core.motor import MotorCommand
from wbik.core.walking.terrain import Terrain, terrain_from_spec

from .model import SimModel, touch_site
from .noise import SensorNoise
from .params import PhysicsParams
from .push import Push


@dataclass
class SimTruth:
    """The simulator's ground truth at ``time``. Arrays are copies.

    ``q``/``v`` are in pinocchio's conventions (see the module docstring); ``base_linear_velocity``
    and ``base_angular_velocity`` are in world axes, ``base_angular_velocity_base`` in base axes;
    ``rpy`` is (roll, pitch, yaw) with R = Rz(yaw)·Ry(pitch)·Rx(roll). Per foot (``robot.feet``
    order): ``contacts``, ``foot_forces`` (the ground's force on the foot, world axes, N) and
    ``foot_positions`` (the foot frame: the centre of the foot sphere, world).
    """

    time: float
    q: np.ndarray
    v: np.ndarray
    base_position: np.ndarray
    base_quat_xyzw: np.ndarray
    base_linear_velocity: np.ndarray
    base_angular_velocity: np.ndarray
    base_angular_velocity_base: np.ndarray
    rpy: np.ndarray
    contacts: np.ndarray
    foot_forces: np.ndarray
    foot_positions: np.ndarray
    joint_torques: np.ndarray


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]])


def _rpy(R: np.ndarray) -> np.ndarray:
    return np.array([math.atan2(R[2, 1], R[2, 2]), math.asin(max(-1.0, min(1.0, -R[2, 0]))),
                     math.atan2(R[1, 0], R[0, 0])])


class Simulation:
    """See the module docstring. ``model`` from :func:`wbik.sim.mjcf.robot_model` or
    :func:`wbik.sim.menagerie.menagerie_model`."""

    def __init__(self, model: SimModel, *, noise: SensorNoise | None = None, contact_threshold: float = 5.0,
                 ground_truth_base: bool = False, pushes: list[Push] | tuple[Push, ...] = ()):
        self.model = model
        self.noise = noise or SensorNoise()
        self.contact_threshold = float(contact_threshold)
        self.ground_truth_base = ground_truth_base
        self.pushes: list[Push] = list(pushes)
        m = self.mj_model = model.compile()
        self.mj_data = mujoco.MjData(m)
        self.h = float(m.opt.timestep)
        name2id = mujoco.mj_name2id
        J = mujoco.mjtObj
        base = name2id(m, J.mjOBJ_BODY, model.base_body)
        if base < 0 or m.body_jntnum[base] != 1 or m.jnt_type[m.body_jntadr[base]] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"model {model.name!r}: base body {model.base_body!r} needs a free joint")
        self._base_body = base
        self._base_q = int(m.jnt_qposadr[m.body_jntadr[base]])
        self._base_v = int(m.jnt_dofadr[m.body_jntadr[base]])
        jids = []
        for name in model.joint_names:
            j = name2id(m, J.mjOBJ_JOINT, name)
            if j < 0:
                raise ValueError(f"model {model.name!r} has no joint {name!r}")
            jids.append(j)
        self._qadr = np.array([m.jnt_qposadr[j] for j in jids])
        self._vadr = np.array([m.jnt_dofadr[j] for j in jids])
        act_of_joint = {
            int(m.actuator_trnid[a, 0]): a for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
        missing = [n for n, j in zip(model.joint_names, jids) if j not in act_of_joint]
        if missing:
            raise ValueError(f"model {model.name!r}: no actuator on joints {missing}")
        self._act = np.array([act_of_joint[j] for j in jids])
        # a foot touches the ground with one geom (a sphere) or several (a sole's box, a model's foot capsules)
        groups = [(g,) if isinstance(g, str) else tuple(g) for g in model.foot_geoms]
        geom_ids = [[name2id(m, J.mjOBJ_GEOM, g) for g in grp] for grp in groups]
        self._foot_sites = np.array([name2id(m, J.mjOBJ_SITE, s) for s in model.foot_sites])
        if any(g < 0 for grp in geom_ids for g in grp) or (self._foot_sites < 0).any():
            raise ValueError(f"model {model.name!r}: foot geoms {model.foot_geoms} or sites {model.foot_sites} missing")
        self._n_feet = len(groups)
        self._foot_of_geom = {int(g): k for k, grp in enumerate(geom_ids) for g in grp}
        self._accel_adr = self._sensor(mujoco.mjtSensor.mjSENS_ACCELEROMETER, model.imu_site)
        self._touch_adr = np.array([self._sensor(mujoco.mjtSensor.mjSENS_TOUCH,
                                                 touch_site(s)) for s in model.foot_sites])
        self._ctrl_range = m.actuator_ctrlrange[self._act].copy()
        self._ctrl_limited = m.actuator_ctrllimited[self._act].astype(bool)
        self.n_joints = len(jids)
        self.reset()

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def for_robot(cls, robot: str = "go1", terrain: str | Terrain | None = "flat",
                  params: PhysicsParams | None = None, **kwargs) -> Simulation:
        """A simulation of a named robot (``wbik.core.robot.load_robot``) on a terrain spec or object."""
        from wbik.core.robot import load_robot

        from .mjcf import robot_model

        t = terrain_from_spec(terrain) if terrain is None or isinstance(terrain, str) else terrain
        return cls(robot_model(load_robot(robot), t, params), **kwargs)

    def _sensor(self, kind, site_name: str) -> int:
        m = self.mj_model
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site_name)
        for s in range(m.nsensor):
            if m.sensor_type[s] == kind and m.sensor_objid[s] == site:
                return int(m.sensor_adr[s])
        raise ValueError(f"model {self.model.name!r}: no {kind.name} sensor on site {site_name!r}")

    @property
    def time(self) -> float:
        """Simulation time (s), a whole number of physics steps."""
        return self._steps * self.h

    @property
    def terrain(self) -> Terrain:
        return self.model.terrain

    # -- state -------------------------------------------------------------------------------
    def reset(self, q: np.ndarray | None = None, v: np.ndarray | None = None) -> None:
        """Time 0 at configuration ``q`` (pinocchio order; default: standing on the terrain) with velocity
        ``v`` (default zero); the motors hold ``q`` with the default gains until the first command;
        scheduled pushes are kept; the noise generator is reseeded."""
        m, d = self.mj_model, self.mj_data
        mujoco.mj_resetData(m, d)
        q = np.array(self.model.q_stand if q is None else q, dtype=float)
        expected = 7 + self.n_joints
        if q.shape != (expected,) or not np.all(np.isfinite(q)):
            raise ValueError(f"reset needs a finite configuration of {expected} values (base xyz, quat xyzw, "
                             f"joints), got shape {q.shape}")
        quat = q[3:7] / np.linalg.norm(q[3:7])
        b = self._base_q
        d.qpos[b:b + 3] = q[0:3]
        d.qpos[b + 3:b + 7] = (quat[3], quat[0], quat[1], quat[2])
        d.qpos[self._qadr] = q[7:]
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (6 + self.n_joints,) or not np.all(np.isfinite(v)):
                raise ValueError(f"reset needs a finite velocity of {6 + self.n_joints} values, got shape {v.shape}")
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, d.qpos[b + 3:b + 7])
            d.qvel[self._base_v:self._base_v + 3] = R.reshape(3, 3) @ v[0:3]   # MuJoCo: linear in world axes
            d.qvel[self._base_v + 3:self._base_v + 6] = v[3:6]                  # angular in body axes
            d.qvel[self._vadr] = v[6:]
        self._steps = 0
        self._target = 0.0
        self._rng = np.random.default_rng(self.noise.seed)
        self.hold(q[7:])
        mujoco.mj_forward(m, d)

    def hold(self, joints: np.ndarray, kp: float | None = None, kd: float | None = None) -> None:
        """Command the motors to hold ``joints`` (default gains unless given), no feedforward."""
        p = self.model.params
        self.command(MotorCommand.position_only(joints, np.zeros(self.n_joints), p.default_kp if kp is None else kp,
                                                p.default_kd if kd is None else kd))

    def command(self, cmd: MotorCommand) -> None:
        """Set the motors' (q, q̇, kp, kd, τ); it holds until the next command.

        With the PD motors: kp, kd go into the actuators' bias terms and ctrl = kp·q + kd·q̇ + τ.
        With a model's own position servos (``motors == "servo"``) only q is used (clipped to the
        servos' ctrl range); their stiffness and damping are the model's.
        """
        n = self.n_joints
        try:
            block = np.array((cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau), dtype=float)   # one copy, one check
        except ValueError:
            block = None
        if block is None or block.shape != (5, n):
            wrong = [(name, np.shape(a)) for name, a in zip(("q", "dq", "kp", "kd", "tau"),
                                                            (cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau))
                     if np.shape(a) != (n,)]
            if not wrong:  # the shapes are right but a value is not a number
                raise ValueError("motor command holds values that are not numbers")
            raise ValueError(f"motor command {wrong[0][0]} has shape {wrong[0][1]}, expected ({n},)")
        if not np.isfinite(block).all():
            bad = [name for name, row in zip(("q", "dq", "kp", "kd", "tau"), block) if not np.isfinite(row).all()]
            raise ValueError(f"motor command {bad[0]} is not finite")
        q, dq, kp, kd, tau = block
        if kp.min() < 0 or kd.min() < 0:
            raise ValueError("motor gains kp, kd must be ≥ 0")
        m, d, act = self.mj_model, self.mj_data, self._act
        if self.model.motors == "servo":
            d.ctrl[act] = np.where(self._ctrl_limited, np.clip(q, self._ctrl_range[:, 0], self._ctrl_range[:, 1]), q)
            return
        m.actuator_biasprm[act, 1] = -kp
        m.actuator_biasprm[act, 2] = -kd
        d.ctrl[act] = kp * q + kd * dq + tau

    def add_push(self, push: Push) -> None:
        self.pushes.append(push)

    def step(self, dt: float) -> None:
        """Advance the physics by ``dt`` seconds (rounded to whole physics steps; the rounding
        error does not accumulate: after steps of dt₁ … dtₖ the time is round(Σdt / h)·h)."""
        if not dt >= 0 or not math.isfinite(dt):
            raise ValueError(f"step needs dt ≥ 0, got {dt!r}")
        self._target += dt
        end = int(round(self._target / self.h))
        m, d = self.mj_model, self.mj_data
        if not self.pushes:
            if end > self._steps:
                mujoco.mj_step(m, d, end - self._steps)
                self._steps = end
            return
        while self._steps < end:
            k = self._steps
            force = np.zeros(3)
            nxt = end
            for p in self.pushes:
                a, b = self._step_index(p.time), self._step_index(p.time + p.duration)
                if a <= k < b:
                    force += p.force_array
                for edge in (a, b):
                    if k < edge < nxt:
                        nxt = edge
            d.xfrc_applied[self._base_body, 0:3] = force
            mujoco.mj_step(m, d, nxt - k)
            self._steps = nxt
        d.xfrc_applied[self._base_body, 0:3] = 0.0

    def _step_index(self, t: float) -> int:
        """The first physics step starting at or after time t."""
        return int(math.ceil(t / self.h - 1e-9))

    # -- readings ----------------------------------------------------------------------------
    def foot_forces(self, world: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The ground's force on each foot sphere (world axes, N), shape (n_feet, 3), and its
        normal part (the sum over the foot's contacts of the force along each contact normal),
        from the contacts of the last physics step. ``world=False`` skips the vectors (zeros)."""
        m, d = self.mj_model, self.mj_data
        out = np.zeros((self._n_feet, 3))
        normal = np.zeros(self._n_feet)
        ncon = d.ncon
        if ncon == 0:
            return out, normal
        con = d.contact                      # one struct-of-arrays view (each access of d.contact builds a new one)
        geoms, efc, frames = con.geom, con.efc_address, con.frame
        feet = self._foot_of_geom
        f6 = np.zeros(6)
        for i in range(ncon):
            g0, g1 = int(geoms[i, 0]), int(geoms[i, 1])
            k = feet.get(g1)
            sign = 1.0
            if k is None:
                k = feet.get(g0)
                sign = -1.0
            if k is None or efc[i] < 0:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            normal[k] += f6[0]
            if world:
                out[k] += sign * (frames[i].reshape(3, 3).T @ f6[:3])   # the force of geom0 on geom1, in world axes
        return out, normal

    def _base_pose(self):
        d, b = self.mj_data, self._base_q
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, d.qpos[b + 3:b + 7])
        return d.qpos[b:b + 3].copy(), _xyzw(d.qpos[b + 3:b + 7]), R.reshape(3, 3)

    def measure(self) -> Measurement:
        """What the robot's sensors read now (see the module docstring for the conventions)."""
        d, nz = self.mj_data, self.noise
        vb = self._base_v
        joints = d.qpos[self._qadr].copy()
        joint_v = d.qvel[self._vadr].copy()
        gyro = d.qvel[vb + 3:vb + 6].copy()
        accel = d.sensordata[self._accel_adr:self._accel_adr + 3].copy()
        pos, quat, _ = self._base_pose()
        imu_quat = quat
        if nz.any:
            rng, n = self._rng, self.n_joints
            joints += nz.joint_position_std * rng.standard_normal(n)
            joint_v += nz.joint_velocity_std * rng.standard_normal(n)
            gyro += nz.gyro_std * rng.standard_normal(3) + np.asarray(nz.gyro_bias)
            accel += nz.accel_std * rng.standard_normal(3) + np.asarray(nz.accel_bias)
            if nz.attitude_std > 0:
                delta = nz.attitude_std * rng.standard_normal(3)
                dq = np.zeros(4)
                mujoco.mju_axisAngle2Quat(dq, delta / max(np.linalg.norm(delta), 1e-300), float(np.linalg.norm(delta)))
                wxyz = np.zeros(4)
                mujoco.mju_mulQuat(wxyz, d.qpos[self._base_q + 3:self._base_q + 7], dq)
                imu_quat = _xyzw(wxyz)
        normal = d.sensordata[self._touch_adr]   # the touch sensors: each foot's normal contact force
        m = Measurement(
            time=self.time, joint_positions=joints, joint_velocities=joint_v,
            joint_torques=d.actuator_force[self._act].copy(),
            imu_quat_xyzw=imu_quat, imu_gyro=gyro, imu_accel=accel, contacts=normal > self.contact_threshold,
        )
        if self.ground_truth_base:
            m.base_position, m.base_quat_xyzw = pos, quat
            m.base_linear_velocity = d.qvel[vb:vb + 3].copy()
            m.base_angular_velocity = d.qvel[vb + 3:vb + 6].copy()
        return m

    def truth(self) -> SimTruth:
        """The simulator's ground truth now (see :class:`SimTruth`)."""
        d, vb = self.mj_data, self._base_v
        # body and site poses of the current qpos (mj_step leaves those of the step's start)
        mujoco.mj_kinematics(self.mj_model, d)
        pos, quat, R = self._base_pose()
        v_world = d.qvel[vb:vb + 3].copy()
        w_base = d.qvel[vb + 3:vb + 6].copy()
        joints = d.qpos[self._qadr].copy()
        q = np.concatenate([pos, quat, joints])
        v = np.concatenate([R.T @ v_world, w_base, d.qvel[self._vadr]])
        forces, normal = self.foot_forces()
        feet = d.site_xpos[self._foot_sites].copy()
        return SimTruth(
            time=self.time, q=q, v=v, base_position=pos, base_quat_xyzw=quat, base_linear_velocity=v_world,
            base_angular_velocity=R @ w_base, base_angular_velocity_base=w_base, rpy=_rpy(R),
            contacts=normal > self.contact_threshold, foot_forces=forces, foot_positions=feet,
            joint_torques=d.actuator_force[self._act].copy(),
        )
