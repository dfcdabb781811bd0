"""``placo``: one step of placo's own KinematicsSolver on the same tasks and limits (the reference).

placo builds its own pinocchio model from the same URDF (meshes stripped, so nothing but
kinematics is loaded) and always adds a free flyer; for a fixed-base robot the base is masked. Each
call copies q into placo's robot, rebuilds the task list (placo's solver is cheap to set up, the
robot wrapper is loaded once per robot) and returns placo's tangent step, reordered to this
robot's joints by name. Weights: our cost ½‖W(JΔq − e)‖² becomes placo's soft weight W² (the
mean over rows for per-row weights). Box limits map to placo's joint (and velocity) limits, a
:class:`~wbik.core.limits.ComSupportPolygonLimit` to its CoM polygon constraint.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..limits import ComSupportPolygonLimit, JointPositionLimit, JointVelocityLimit
from ..tasks import BasePoseTask, ComTask, FrameOrientationTask, FramePoseTask, FramePositionTask, PostureTask
from .base import Method, clip_step

if TYPE_CHECKING:
    from ..builder import QPBuilder
    from ..robot import Robot
    from ..solver import IKSolver
    from ..tasks import Task

_STRIP = re.compile(r"<visual\b.*?</visual>|<collision\b.*?</collision>", re.S)


def _wrapper(robot: Robot) -> tuple[Any, np.ndarray, np.ndarray]:
    """(placo.RobotWrapper, q index map, v index map) for ``robot``."""
    import placo  # imported lazily: only this method needs it

    if robot.urdf_xml is not None:
        xml = robot.urdf_xml
    elif robot.urdf_path is not None:
        xml = Path(robot.urdf_path).read_text()
    else:
        raise ValueError(f"placo method: robot {robot.name!r} has no URDF")
    xml = _STRIP.sub("", xml)
    with tempfile.NamedTemporaryFile("w", suffix=".urdf", prefix=f"wbik_{robot.name}_", delete=False) as tmp:
        tmp.write(xml)
    try:
        wrapper = placo.RobotWrapper(tmp.name, placo.Flags.ignore_collisions)
    finally:
        Path(tmp.name).unlink(missing_ok=True)
    iq = np.array([wrapper.get_joint_offset(n) for n in robot.joint_names], dtype=int)
    iv = np.array([wrapper.get_joint_v_offset(n) for n in robot.joint_names], dtype=int)
    return wrapper, iq, iv


def _weight(task: Task) -> float:
    w = np.asarray(task.weight, dtype=float)
    return float(np.mean(w * w))


class PlacoMethod(Method):
    """Δq from ``placo.KinematicsSolver.solve`` at the same configuration, tasks and joint limits.
    The method object keeps placo's robot wrapper, loaded at its first step, for its robot."""

    name = "placo"

    def __init__(self) -> None:
        self._loaded: tuple[Robot, Any, np.ndarray, np.ndarray] | None = None  # robot, wrapper, q and v maps

    def step(self, solver: IKSolver, builder: QPBuilder) -> np.ndarray:
        import placo

        config, tasks, limits = solver.config, solver.tasks, solver.limits
        robot = config.robot
        if self._loaded is None or self._loaded[0] is not robot:
            self._loaded = (robot, *_wrapper(robot))
        _, wrapper, iq, iv = self._loaded
        q = wrapper.state.q.copy()
        if robot.floating:
            q[:7] = config.q[:7]
        else:
            q[:7] = [0, 0, 0, 0, 0, 0, 1]
        q[iq] = config.q[robot.idx_q]
        wrapper.state.q = q
        wrapper.update_kinematics()
        ks = placo.KinematicsSolver(wrapper)
        if not robot.floating:
            ks.mask_fbase(True)
        for k, task in enumerate(tasks):
            priority = "hard" if task.hard else "soft"
            if isinstance(task, PostureTask):
                t = ks.add_joints_task()
                t.set_joints({n: float(v) for n, v in zip(robot.joint_names, task.ref)})
            elif isinstance(task, (FramePoseTask, BasePoseTask)):
                T = task.target.homogeneous
                t = ks.add_frame_task(task.frame, T)
                t.configure(f"t{k}", priority, _weight(task), _weight(task))
                continue
            elif isinstance(task, FramePositionTask):
                t = ks.add_position_task(task.frame, task.target)
            elif isinstance(task, FrameOrientationTask):
                t = ks.add_orientation_task(task.frame, task.target)
            elif isinstance(task, ComTask):
                if task.axes != (0, 1, 2):
                    raise ValueError("placo method: only 3-D CoM tasks are mapped")
                t = ks.add_com_task(task.target)
            else:
                raise ValueError(f"placo method: no placo counterpart for {type(task).__name__}")
            t.configure(f"t{k}", priority, _weight(task))
        ks.enable_joint_limits(any(isinstance(lim, JointPositionLimit) for lim in limits))
        vel = [lim for lim in limits if isinstance(lim, JointVelocityLimit)]
        if vel:
            ks.enable_velocity_limits(True)
            ks.dt = min(lim.dt * lim.scale for lim in vel)
        for lim in limits:
            if isinstance(lim, ComSupportPolygonLimit):
                ks.add_com_polygon_constraint([np.asarray(v) for v in lim.vertices], lim.margin)
        qd = np.asarray(ks.solve(False))
        dq = np.zeros(robot.nv)
        if robot.floating:
            dq[:6] = qd[:6]
        dq[robot.idx_v] = qd[iv]
        lb, ub = solver.bounds()
        return clip_step(dq, lb, ub)
