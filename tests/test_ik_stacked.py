"""The stacked position task: the rows of its member position tasks, to 1e-12."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import task_jacobian_fd
from hypothesis import given, settings
from hypothesis import strategies as st
from test_ik_tasks import ARM6, FLOATING

from robot_ik import Robot
from robot_ik.errors import InputError
from robot_ik.ik import PositionTask, build_problem
from robot_ik.ik.tasks import StackedPositionTask

# (model, [(frame, offset or None, weight)]): sites and bodies, on and off their origin.
CASES = {
    "arm6": (
        ARM6,
        [
            ("tool", None, 1.0),
            ("tool", (0.01, -0.02, 0.03), 2.5),
            ("b4", None, 0.7),
            ("b3", (0.0, 0.05, -0.01), 1.0),
        ],
    ),
    "floating": (
        FLOATING,
        [("hand", (0.02, 0.0, 0.01), 3.0), ("foot", None, 1.0), ("lower", None, 0.4)],
    ),
}


def _members(robot: Robot, spec: list, rng: np.random.Generator) -> list[PositionTask]:
    return [
        PositionTask(frame, rng.uniform(-0.5, 0.5, 3), weight=w, offset=off)
        for frame, off, w in spec
    ]


def _stacked_rows(robot: Robot, tasks: list[PositionTask], q: np.ndarray):
    rows = [t._evaluate(robot, q) for t in tasks]
    return np.concatenate([e for e, _ in rows]), np.vstack([J for _, J in rows])


@pytest.mark.parametrize("case", sorted(CASES))
@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_stacked_rows_equal_the_members_rows(case: str, seed: int) -> None:
    xml, spec = CASES[case]
    robot = Robot.from_xml_string(xml)
    rng = np.random.default_rng(seed)
    tasks = _members(robot, spec, rng)
    stacked = StackedPositionTask(tasks)
    q = robot.random_q(rng)
    e, J = stacked._evaluate(robot, q)
    e_ref, J_ref = _stacked_rows(robot, tasks, q)
    np.testing.assert_allclose(e, e_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", sorted(CASES))
def test_stacked_jacobian_matches_finite_differences(case: str) -> None:
    xml, spec = CASES[case]
    robot = Robot.from_xml_string(xml)
    rng = np.random.default_rng(3)
    stacked = StackedPositionTask(_members(robot, spec, rng))
    q = robot.random_q(rng)
    np.testing.assert_allclose(
        stacked.compute_jacobian(robot, q), task_jacobian_fd(stacked, robot, q), atol=1e-6
    )


def test_members_goals_and_weights_move_the_stacked_rows_live() -> None:
    """set_target and a new weight on a member show in the next evaluation of a built
    problem (the writers are made once), and the largest position error is reported."""
    robot = Robot.from_xml_string(ARM6)
    rng = np.random.default_rng(8)
    tasks = _members(robot, CASES["arm6"][1], rng)
    stacked = StackedPositionTask(tasks)
    problem = build_problem(robot, [stacked])
    q = robot.random_q(rng)
    tasks[2].set_target([0.1, 0.2, 0.3])
    tasks[1].weight = 4.0
    pe, _ = problem.errors(q)
    problem.evaluate_jacobian()
    e_ref, J_ref = _stacked_rows(robot, tasks, q)
    np.testing.assert_allclose(problem.primary.e, e_ref, atol=1e-12)
    np.testing.assert_allclose(problem.primary.J, J_ref, atol=1e-12)
    worst = max(float(np.linalg.norm(t.compute_error(robot, q))) / t.weight for t in tasks)
    assert pe == pytest.approx(worst, abs=1e-12)


def test_set_targets_moves_every_member_goal_and_refuses_bad_input() -> None:
    """set_targets is each member's set_target at once; a wrong shape or a NaN is an
    InputError that leaves the goals as they were."""
    robot = Robot.from_xml_string(ARM6)
    rng = np.random.default_rng(5)
    tasks = _members(robot, CASES["arm6"][1], rng)
    stacked = StackedPositionTask(tasks)
    goals = rng.uniform(-0.5, 0.5, (len(tasks), 3))
    stacked.set_targets(goals)
    for t, g in zip(tasks, goals, strict=True):
        np.testing.assert_array_equal(t.target, g)
    q = robot.random_q(rng)
    np.testing.assert_array_equal(
        stacked.compute_error(robot, q), _stacked_rows(robot, tasks, q)[0]
    )
    with pytest.raises(InputError, match="shape"):
        stacked.set_targets(goals[:-1])
    bad = goals.copy()
    bad[2, 1] = np.nan
    with pytest.raises(InputError, match="position target 2 contains nan"):
        stacked.set_targets(bad)
    np.testing.assert_array_equal(tasks[2].target, goals[2])


def test_a_copy_shares_goals_with_its_own_members() -> None:
    robot = Robot.from_xml_string(ARM6)
    tasks = _members(robot, CASES["arm6"][1], np.random.default_rng(1))
    clone = copy.deepcopy(StackedPositionTask(tasks))
    clone.tasks[0].set_target([0.3, 0.0, 0.2])
    q = robot.q_neutral
    np.testing.assert_allclose(
        clone.compute_error(robot, q), _stacked_rows(robot, list(clone.tasks), q)[0]
    )
    assert not np.allclose(tasks[0].target, [0.3, 0.0, 0.2])


def test_bad_members_and_weights_are_refused() -> None:
    with pytest.raises(InputError, match="PositionTask"):
        StackedPositionTask([])
    robot = Robot.from_xml_string(ARM6)
    tasks = _members(robot, CASES["arm6"][1], np.random.default_rng(2))
    with pytest.raises(InputError, match="PositionTask"):
        StackedPositionTask([*tasks, "tool"])  # type: ignore[list-item]
    with pytest.raises(InputError, match="members' weights"):
        StackedPositionTask(tasks).weight = 2.0
