"""The loop's fast writers (``error_writer`` / ``jacobian_writer``, compiled where they
can be) give the rows of the plain task methods (``write_error`` / ``write_jacobian``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_ik_tasks import ARM6, FLOATING

from robot_ik import Robot
from robot_ik.ik import OrientationTask, PoseTask, PositionTask
from robot_ik.ik.tasks import Task

QUAT = (0.8, 0.2, -0.4, 0.4)  # normalized by the tasks


def _tasks(frame: str) -> list[Task]:
    return [
        PositionTask(frame, [0.1, -0.2, 0.3], weight=1.7),
        PositionTask(frame, [0.1, -0.2, 0.3], weight=0.4, offset=(0.02, 0.01, -0.03)),
        OrientationTask(frame, QUAT, form="axes", weight=2.2),
        OrientationTask(frame, QUAT, form="log", weight=0.6),
        PoseTask(frame, [0.0, 0.1, 0.2], QUAT, omega=0.3, orientation="axes", weight=1.4),
    ]


@pytest.mark.parametrize(("xml", "frame"), [(ARM6, "tool"), (ARM6, "b4"), (FLOATING, "hand")])
@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_fast_writers_equal_the_task_methods(xml: str, frame: str, seed: int) -> None:
    robot = Robot.from_xml_string(xml)
    q = robot.random_q(np.random.default_rng(seed))
    robot.set_q(q)
    for task in _tasks(frame):
        e_ref, J_ref = np.zeros(task.dim), np.zeros((task.dim, robot.nv))
        out_ref = task.write_error(robot, e_ref)
        task.write_jacobian(robot, J_ref)
        e, J = np.full(task.dim, np.nan), np.full((task.dim, robot.nv), np.nan)
        out = task.error_writer(robot, e)()
        task.jacobian_writer(robot, J)()
        np.testing.assert_allclose(e, e_ref, rtol=0, atol=1e-12, err_msg=repr(task))
        np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12, err_msg=repr(task))
        np.testing.assert_allclose(out, out_ref, rtol=0, atol=1e-9, err_msg=repr(task))


def test_fast_writers_read_new_goals_and_weights() -> None:
    """A writer is made once per solve set-up; set_target and weight act through it."""
    robot = Robot.from_xml_string(ARM6)
    robot.set_q(robot.random_q(np.random.default_rng(4)))
    task = OrientationTask("tool", QUAT, form="axes")
    e = np.zeros(6)
    write = task.error_writer(robot, e)
    task.set_target((1.0, 0.0, 0.0, 0.0))
    task.weight = 3.0
    write()
    e_ref = np.zeros(6)
    task.write_error(robot, e_ref)
    np.testing.assert_allclose(e, e_ref, atol=1e-12)
