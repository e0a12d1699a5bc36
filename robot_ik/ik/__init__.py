"""Inverse kinematics on MuJoCo Jacobians.

Build a problem from tasks (:mod:`~robot_ik.ik.tasks`) and constraints
(:mod:`~robot_ik.ik.constraints`), then solve it with one of the methods
(``dls``, ``pinv``, ``nullspace``, ``ccd``, ``optimize``, ``qp``)::

    from robot_ik import Robot, solve
    robot = Robot.load("so101")
    res = solve(robot, {"gripper": [0.2, 0.0, 0.1]}, method="dls")
    res.q, res.converged, res.position_error

``build_problem`` gives the assembled problem for inspection; ``solve_problem`` solves it.
For a hot loop, :class:`IKSolver` is built once and re-targeted (``set_targets``); ``solve``
keeps such solvers in the robot for repeated calls.
"""

from robot_ik.ik.constraints import LinearConstraint, LinearEquality, LinearInequality
from robot_ik.ik.problem import IKProblem, TaskStack, build_problem
from robot_ik.ik.result import IKResult
from robot_ik.ik.solve import (
    METHODS,
    IKSolver,
    SolveSettings,
    method_options,
    prepare_solve,
    solve,
    solve_problem,
)
from robot_ik.ik.style import StylePrior, StyleTask
from robot_ik.ik.tasks import OrientationTask, PoseTask, PositionTask, PostureTask, Task

__all__ = [
    "METHODS",
    "IKProblem",
    "IKResult",
    "IKSolver",
    "LinearConstraint",
    "LinearEquality",
    "LinearInequality",
    "OrientationTask",
    "PoseTask",
    "PositionTask",
    "PostureTask",
    "SolveSettings",
    "StylePrior",
    "StyleTask",
    "Task",
    "TaskStack",
    "build_problem",
    "method_options",
    "prepare_solve",
    "solve",
    "solve_problem",
]
