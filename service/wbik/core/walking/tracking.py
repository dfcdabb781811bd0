"""Closed-loop whole-body tracking: one warm-started IK step per control tick, through the core's solver.

The closed-loop IK law q̇ = J⁺(ẋ_d + K·e) (Siciliano et al., *Robotics: Modelling, Planning and
Control*, §3.7), discretised over the tick dt: every task (each foot's
position, the base's pose) asks for the change

    Δx*ᵢ = [x_d(t+dt) − x_d(t)] + K·dt·[x_d(t) − x(q)]          (feedforward + proportional)

(for orientations: log₃(R_d(t+dt)R_d(t)ᵀ) + K·dt·log₃(R_d(t)R(q)ᵀ)). That is a task with target
x_d(t), ``feedforward`` x_d(t+dt) − x_d(t) and ``gain`` K·dt (capped at 1), so the step is the
core's QP (:class:`~wbik.core.solver.IKSolver`, the same builder and backend as every solve):

    minimise   ½ Σᵢ wᵢ²‖Jᵢ Δq − Δx*ᵢ‖² + ½ w_p²‖Δq_j − (q_ref − q)_j‖² + ½ λ‖Δq‖²
    subject to q_min − q ≤ Δq_j ≤ q_max − q,   |Δq_j| ≤ v_max·dt

The unconstrained optimum is taken when it satisfies the bounds (it is then the QP's solution);
otherwise the backend (daqp) solves the box-constrained QP, so joints never cross their limits nor
exceed their velocity. A QP that fails is reported (``StepInfo.failed``) and the configuration is
kept: never a step that was not solved. With K·dt = 1 the step aims straight at x_d(t+dt).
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
from ..tasks import BasePoseTask, ComTask, FramePoseTask, FramePositionTask, PostureTask, Task
from ..tasks.frame_rows import FrameTargets, FrameTask


@dataclass
class TrackingOptions:
    gain: float = 250.0          # K (1/s); K·dt is capped at 1
    stance_weight: float = 30.0  # weight of a stance foot's position (1/m)
    swing_weight: float = 10.0   # weight of a swing (or directly commanded) foot
    base_position_weight: float = 1.0
    base_orientation_weight: float = 1.0
    posture_weight: float = 1e-3
    damping: float = 1e-8
    velocity_scale: float = 1.0  # fraction of the URDF velocity limits allowed
    backend: str = "daqp"
    # Flat feet (a biped's soles): foot pose tasks that keep each sole's standing orientation, and
    # the CoM's ground projection pulled over the middle of the stance feet. None: for robots with
    # other than four feet (point feet need neither).
    flat_feet: bool | None = None
    foot_orientation_weight: float = 1.0
    com_weight: float = 10.0


@dataclass
class StepInfo:
    bounded: bool = False         # a bound was active: the QP backend solved the step
    failed: bool = False          # the QP had no solution: the configuration was kept
    message: str = ""             # why it failed
    solve_time_s: float = 0.0


class TrackingIK:
    """The tracking tasks (one per foot, the base, a posture pull) and limits on one :class:`IKSolver`."""

    def __init__(self, robot: Robot, options: TrackingOptions | None = None):
        self.robot = robot
        self.options = o = options or TrackingOptions()
        self.foot_ids = [robot.frame_id(f) for f in robot.feet]
        stand = robot.q_stand
        self.flat = o.flat_feet if o.flat_feet is not None else len(robot.feet) != 4
        self.soles: list[FramePoseTask] = []      # flat feet: position and the sole's standing orientation
        self.points: list[FramePositionTask] = []  # point feet: position only
        if self.flat:
            data = robot.model.createData()
            pin.framesForwardKinematics(robot.model, data, stand)
            self.sole_rotations = [data.oMf[f].rotation.copy() for f in self.foot_ids]
            self.soles = [FramePoseTask(f, pin.SE3.Identity(), self._foot_weight(o.stance_weight)) for f in robot.feet]
        else:
            self.points = [FramePositionTask(f, np.zeros(3), o.stance_weight) for f in robot.feet]
        self.feet: list[FrameTask] = [*self.soles, *self.points]  # one task per foot, robot.feet order
        self._point_targets = FrameTargets(self.points)  # the point feet's rows, written at once
        self._stance = [True] * len(self.feet)
        w_base = np.array([o.base_position_weight] * 3 + [o.base_orientation_weight] * 3)
        self.base = BasePoseTask(robot.base_frame, pin.SE3.Identity(), w_base)
        self.posture = PostureTask(robot, stand, o.posture_weight)
        tasks: list[Task] = [*self.feet, self.base, self.posture]
        self.com: ComTask | None = None
        if self.flat:
            self.com = ComTask(np.zeros(2), o.com_weight, axes=(0, 1))
            tasks.insert(len(self.feet) + 1, self.com)
        self.velocity = JointVelocityLimit(robot, 0.002, o.velocity_scale)
        self.solver = IKSolver(robot, tasks, [JointPositionLimit(robot), self.velocity],
                               damping=o.damping, backend=o.backend)

    def _foot_weight(self, w: float) -> float | np.ndarray:
        return np.array([w] * 3 + [w * self.options.foot_orientation_weight] * 3) if self.flat else w

    def _set_targets(self, feet: np.ndarray, feedforward: np.ndarray | None, gain: float) -> None:
        """Foot targets (positions; a sole keeps its standing orientation), their feedforward, the gain;
        the CoM over the middle of the feet."""
        for i, sole in enumerate(self.soles):
            sole.target = pin.SE3(self.sole_rotations[i], np.asarray(feet[i], dtype=float))
            sole.feedforward = None if feedforward is None else np.concatenate([feedforward[i], np.zeros(3)])
        if self.points:
            self._point_targets.set(feet, feedforward, gain)
        for task in self.soles:
            task.gain = gain
        if self.com is not None:
            self.com.target = np.asarray(feet, dtype=float)[:, :2].mean(axis=0)
            self.com.gain = gain

    def _set_weights(self, stance: list[bool]) -> None:
        o = self.options
        for i, (task, s) in enumerate(zip(self.feet, stance)):
            if s != self._stance[i]:
                task.weight = self._foot_weight(o.stance_weight if s else o.swing_weight)
                self._stance[i] = s

    def step(self, q: np.ndarray, dt: float, feet_prev: np.ndarray, feet_next: np.ndarray, base_prev: pin.SE3,
             base_next: pin.SE3, stance: list[bool]) -> tuple[np.ndarray, StepInfo]:
        """q at the next tick, tracking foot positions (n_feet × 3 arrays) and base poses from t to t+dt."""
        t0 = time.perf_counter()
        kdt = min(self.options.gain * dt, 1.0)
        self._set_weights(stance)
        self._set_targets(feet_prev, np.asarray(feet_next, dtype=float) - feet_prev, kdt)
        b = self.base
        b.target = base_prev
        b.feedforward = np.concatenate([base_next.translation - base_prev.translation,
                                        pin.log3(base_next.rotation.dot(base_prev.rotation.T))])
        b.gain = kdt
        step = self.solver.step(q, dt)
        info = StepInfo(bounded=step.solver_called, failed=step.failed, message=step.message)
        info.solve_time_s = time.perf_counter() - t0
        return step.q, info

    def settle(self, q: np.ndarray, feet: np.ndarray, base: pin.SE3,
               tolerance: float = 1e-9, max_iterations: int = 50) -> np.ndarray:
        """The configuration that puts the feet on ``feet`` and the base on ``base``: a solve without
        the velocity limit (the robot is placed, not moved), from ``q``."""
        self._set_targets(feet, None, 1.0)
        self._set_weights([True] * len(self.feet))
        self.base.target, self.base.feedforward, self.base.gain = base, None, 1.0
        s = self.solver
        s.remove_limit(self.velocity)
        try:
            result = s.solve(q, IKOptions(tolerance=tolerance, max_iterations=max_iterations,
                                          backend=s.backend, damping=s.damping))
        finally:
            s.add_limit(self.velocity)
        return result.q
