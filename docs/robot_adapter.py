"""A robot adapter for wbik: a MuJoCo Go1 as the robot, its low-level motor law in Python.

Run it next to `wbik serve` (docs/robot-integration.md):  python docs/robot_adapter.py MODEL.xml [ENDPOINT] [SECONDS]
MODEL.xml: a Go1 whose actuators take a torque (ctrl = τ), an IMU gyro `imu_gyro` and accelerometer `imu_accel`
on the trunk origin; e.g. `wbik sim --robot go1 --dump-mjcf go1.xml` writes one.
"""

import math
import sys
import threading
import time

import mujoco
import numpy as np
import zenoh

from wbik.v1 import measurement_pb2, stream_pb2

from wbik_client import protocol


def main(xml_path: str, endpoint: str = "tcp/127.0.0.1:7447", seconds: float = math.inf) -> None:
    m = mujoco.MjModel.from_xml_path(xml_path)
    d = mujoco.MjData(m)
    m.actuator_biasprm[:] = 0.0  # the actuators are plain torque motors: ctrl is τ
    m.actuator_gainprm[:, 0] = 1.0
    joints = [m.actuator_trnid[a, 0] for a in range(m.nu)]
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
    qa, va = m.jnt_qposadr[joints], m.jnt_dofadr[joints]
    limit = m.actuator_forcerange[:, 1]
    gyro, accel = (m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, s)] for s in ("imu_gyro", "imu_accel"))
    d.qpos[2], d.qpos[qa] = 0.29, np.tile([0.0, 0.9, -1.8], 4)  # standing, as the service's Go1 stands
    session = zenoh.open(protocol.client_config([endpoint], None))
    pub = session.declare_publisher(protocol.measured("go1"))
    newest = {"q": d.qpos[qa].copy(), "dq": np.zeros(m.nu), "kp": np.full(m.nu, 20.0), "kd": np.full(m.nu, 0.5),
              "tau": np.zeros(m.nu)}
    lock = threading.Lock()

    def on_setpoints(sample: zenoh.Sample) -> None:  # the newest setpoints win; joints by name
        s = stream_pb2.JointSetpoints.FromString(sample.payload.to_bytes())
        index = {n: i for i, n in enumerate(s.joint_names)}
        at = [index[n] for n in names]
        with lock:
            newest["q"], newest["dq"] = np.array(s.positions)[at], np.array(s.velocities)[at]
            if s.kp:  # closed loop: the service's gains and feedforward; positions only: our own holding gains
                newest["kp"], newest["kd"], newest["tau"] = (np.array(v)[at] for v in (s.kp, s.kd, s.torques))

    sub = session.declare_subscriber(protocol.joints("go1"), on_setpoints)
    t0, k, period = time.monotonic(), 0, 0.002
    while k * period < seconds:
        with lock:
            c = dict(newest)
        for _ in range(round(period / m.opt.timestep)):  # the motor law runs at the physics rate
            tau = c["tau"] + c["kp"] * (c["q"] - d.qpos[qa]) + c["kd"] * (c["dq"] - d.qvel[va])
            d.ctrl[:] = np.clip(tau, -limit, limit)
            mujoco.mj_step(m, d)
        k += 1
        msg = measurement_pb2.RobotMeasurement(sequence=k, joint_names=names, joint_positions=d.qpos[qa],
                                               joint_velocities=d.qvel[va])
        msg.stamp.FromNanoseconds(int(d.time * 1e9))  # the robot's own clock
        w, x, y, z = d.qpos[3:7]
        o, g, a = msg.imu.orientation, msg.imu.angular_velocity, msg.imu.linear_acceleration
        o.x, o.y, o.z, o.w = x, y, z, w
        g.x, g.y, g.z = d.sensordata[gyro:gyro + 3]
        a.x, a.y, a.z = d.sensordata[accel:accel + 3]
        pub.put(msg.SerializeToString())
        time.sleep(max(0.0, t0 + k * period - time.monotonic()))
    sub.undeclare()
    session.close()
    print(f"robot stopped at t = {d.time:.2f} s, base at x = {d.qpos[0]:+.3f} m, z = {d.qpos[2]:.3f} m")


if __name__ == "__main__":
    main(sys.argv[1], *sys.argv[2:3], *(float(a) for a in sys.argv[3:4]))
