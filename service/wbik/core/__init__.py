"""The IK core: robot models, kinematics, tasks, limits and the QP that ties them together.

Nothing in this package imports Zenoh, MCAP or protobuf; it works on numpy arrays and dataclasses.

    robot = load_robot("go1")
    solver = IKSolver(robot, [FramePositionTask("FL_foot", target), PostureTask(robot, robot.q_stand)])
    result = solver.solve(robot.q_stand)          # or solver.step(q) for one step
    dq = solve_ik(Configuration(robot, q), tasks)  # one step as a function (a solver kept per layout)
    result = solve(robot, problem)                # an IKProblem, as the service solves a request
"""

from .backends import DEFAULT_BACKEND, available_backends, make_backend
from .builder import QPBuilder
from .configuration import Configuration
from .dynamics import Feedforward
from .estimation import BaseEstimate, BaseEstimator
from .oneshot import solve, solve_ik
from .problem import IKOptions, IKProblem, IKResult, SolveStatus
from .qp import QP, QPError, kkt_residual
from .robot import Robot, load_robot, robot_names
from .solver import IKSolver, StepResult

__all__ = [
    "BaseEstimate",
    "BaseEstimator",
    "Configuration",
    "DEFAULT_BACKEND",
    "Feedforward",
    "IKOptions",
    "IKProblem",
    "IKResult",
    "IKSolver",
    "QP",
    "QPBuilder",
    "QPError",
    "Robot",
    "SolveStatus",
    "StepResult",
    "available_backends",
    "kkt_residual",
    "load_robot",
    "make_backend",
    "robot_names",
    "solve",
    "solve_ik",
]
