"""A biped's whole-body tracking step: soles, centre of mass, trunk, posture, on the core's IKSolver.

Per control tick one warm-started QP step (the closed-loop IK law, as :mod:`.tracking` does for point
feet): every task asks for Δx* = [x_d(t+dt) − x_d(t)] + K·dt·[x_d(t) − x(q)], so it is given the
target x_d(t), the feedforward x_d(t+dt) − x_d(t) and the gain K·dt (capped at 1). The tasks:

- each sole: the foot frame's pose (position and the sole flat at its heading), weight
  ``stance_weight`` on the ground and ``swing_weight`` in the air;
- the centre of mass, in three dimensions (the pendulum's plan and its height), ``com_weight``;
- the base (the trunk): its orientation upright at the heading of the feet, ``trunk_weight``, and
  its position with a small ``base_position_weight`` (the CoM places the body);
- a posture pull toward the standing pose (arms and waist at rest, redundancy resolved), ``posture_weight``;

subject to the joint position limits and velocity limits over the tick, solved by the same
builder and backend as every solve. A QP that fails is reported and the configuration kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..limits import JointPositionLimit, JointVelocityLimit
from ..problem import IKOptions
from ..robot import Robot
from ..solver import IKSolver
from ..tasks import BasePoseTask, ComTask, FramePoseTask, PostureTask, Task
from .tracking import StepInfo


@dataclass
class BipedTrackingOptions:
    gain: float = 250.0              # K (1/s); K·dt is capped at 1
    stance_weight: float = 100.0     # a sole on the ground (1/m, 1/rad)
    swing_weight: float = 30.0       # a sole in the air
    com_weight: float = 30.0
    trunk_weight: float = 3.0        # the base's orientation
    base_position_weight: float = 0.03
    posture_weight: float = 3e-3
    waist_weight: float = 0.3        # the posture's weight on a waist or torso joint (the trunk upright on the pelvis)
    arm_weight: float = 3e-3         # the posture's weight on the other joints off the legs (arms, head)
    damping: float = 1e-8
    velocity_scale: float = 1.0      # share of the URDF velocity limits allowed
    backend: str = "daqp"


class BipedIK:
    """The tasks of the module docstring on one :class:`IKSolver`; feet in ``robot.feet`` order."""

    def __init__(self, robot: Robot, options: BipedTrackingOptions | None = None,
                 upper_body: tuple[np.ndarray, float] | None = None):
        """``upper_body`` = (mask of the upper body's joints, weight): a second posture target on those
        joints (the arm swing's, :mod:`.arm_swing`), moved with :meth:`set_upper_body`."""
        self.robot = robot
        self.options = o = options or BipedTrackingOptions()
        self.soles = [FramePoseTask(f, pin.SE3.Identity(), o.stance_weight) for f in robot.feet]
        self.com = ComTask(np.zeros(3), o.com_weight)
        w = np.array([o.base_position_weight] * 3 + [o.trunk_weight] * 3)
        self.base = BasePoseTask(robot.base_frame, pin.SE3.Identity(), w)
        names = robot.joint_names
        legs = np.zeros(robot.n_joints, dtype=bool)
        for f in robot.feet:
            legs[robot.legs[f]] = True
        waist = np.array([any(k in n for k in ("waist", "torso")) for n in names])
        w_posture = np.where(legs, o.posture_weight, np.where(waist, o.waist_weight, o.arm_weight))
        self.posture = PostureTask(robot, robot.q_stand, w_posture)
        self._stance = [True] * len(self.soles)
        tasks: list[Task] = [*self.soles, self.com, self.base, self.posture]
        self.upper: PostureTask | None = None
        if upper_body is not None:
            mask, weight = upper_body
            self._upper_mask = np.asarray(mask, dtype=bool)
            if weight > 0.0:
                self.upper = PostureTask(robot, robot.q_stand, np.where(self._upper_mask, weight, 0.0))
                tasks.append(self.upper)
            else:   # the posture's own reference moves (its weights stay)
                self.upper = self.posture
            self._upper_rest = self.upper.ref.copy()
        self.velocity = JointVelocityLimit(robot, 0.002, o.velocity_scale)
        self.solver = IKSolver(robot, tasks, [JointPositionLimit(robot), self.velocity],
                               damping=o.damping, backend=o.backend)

    def _weights(self, stance: list[bool]) -> None:
        o = self.options
        for i, (task, s) in enumerate(zip(self.soles, stance)):
            if s != self._stance[i]:
                task.weight = o.stance_weight if s else o.swing_weight
                self._stance[i] = s

    @staticmethod
    def _twist(a: pin.SE3, b: pin.SE3) -> np.ndarray:
        """[p_b − p_a; log₃(R_b R_aᵀ)]: the change from pose a to pose b (world axes)."""
        return np.concatenate([b.translation - a.translation, pin.log3(b.rotation.dot(a.rotation.T))])

    def _set(self, soles: list[pin.SE3], com: np.ndarray, base: pin.SE3, soles_next: list[pin.SE3] | None,
             com_next: np.ndarray | None, base_next: pin.SE3 | None, gain: float) -> None:
        for i, task in enumerate(self.soles):
            task.target = soles[i]
            task.feedforward = None if soles_next is None else self._twist(soles[i], soles_next[i])
            task.gain = gain
        self.com.target = np.asarray(com, dtype=float)
        self.com.feedforward = None if com_next is None else np.asarray(com_next, dtype=float) - com
        self.com.gain = gain
        self.base.target = base
        self.base.feedforward = None if base_next is None else self._twist(base, base_next)
        self.base.gain = gain

    def set_upper_body(self, offsets: np.ndarray) -> None:
        """The upper body's posture target: the standing pose moved by ``offsets`` (its joints, rad)."""
        if self.upper is not None:
            ref = self.upper.ref
            ref[:] = self._upper_rest
            ref[self._upper_mask] += offsets

    def step(self, q: np.ndarray, dt: float, soles: list[pin.SE3], soles_next: list[pin.SE3], com: np.ndarray,
             com_next: np.ndarray, base: pin.SE3, base_next: pin.SE3,
             stance: list[bool]) -> tuple[np.ndarray, StepInfo]:
        """q at the next tick, tracking the targets from t (``soles``, ``com``, ``base``) to t + dt (``*_next``)."""
        t0 = time.perf_counter()
        kdt = min(self.options.gain * dt, 1.0)
        self._weights(stance)
        self._set(soles, com, base, soles_next, com_next, base_next, kdt)
        step = self.solver.step(q, dt)
        info = StepInfo(bounded=step.solver_called, failed=step.failed, message=step.message)
        info.solve_time_s = time.perf_counter() - t0
        return step.q, info

    def settle(self, q: np.ndarray, soles: list[pin.SE3], com: np.ndarray, base: pin.SE3,
               tolerance: float = 1e-9, max_iterations: int = 100) -> np.ndarray:
        """The configuration on these targets: a solve without the velocity limit, from ``q``."""
        self._weights([True] * len(self.soles))
        self._set(soles, com, base, None, None, None, 1.0)
        s = self.solver
        s.remove_limit(self.velocity)
        try:
            result = s.solve(q, IKOptions(tolerance=tolerance, max_iterations=max_iterations,
                                          backend=s.backend, damping=s.damping))
            # then on until the posture pull (not a tracked task: the solve stops without it) is still
            # too: otherwise the first control ticks swing the arms at several rad/s to finish it
            q = result.q
            for _ in range(max_iterations * 10):
                step = s.step(q)
                q = step.q
                if step.failed or float(np.abs(step.dq).max()) < tolerance:
                    break
        finally:
            s.add_limit(self.velocity)
        return q
