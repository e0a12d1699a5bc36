"""Self-collision avoidance: the distance task's Jacobian and the stop at the margin."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import task_jacobian_fd

from robot_ik import Robot
from robot_ik.errors import InputError, UnknownNameError
from robot_ik.ik import PositionTask, build_problem, kernel, solve_problem
from robot_ik.ik.collision import CollisionAvoidanceTask, default_pairs, pairs_between

# Two capsules: a fixed post and an arm on a hinge that swings the arm into the post.
TWO_CAPSULES = """
<mujoco>
  <worldbody>
    <body name="post" pos="0.3 0 0">
      <geom name="post" type="capsule" size="0.03" fromto="0 0 -0.2 0 0 0.2"/>
    </body>
    <body name="arm">
      <joint name="swing" type="hinge" axis="0 0 1" range="-3 3"/>
      <joint name="lift" type="hinge" axis="0 1 0" range="-1 1"/>
      <geom name="arm" type="capsule" size="0.02" fromto="0 0 0 0.5 0 0"/>
      <site name="tip" pos="0.5 0 0"/>
    </body>
  </worldbody>
</mujoco>
"""


def _robot() -> Robot:
    return Robot.from_xml_string(TWO_CAPSULES, name="capsules")


def _geom(robot: Robot, name: str) -> int:
    return int(robot.model.geom(name).id)


@pytest.mark.parametrize("q", [[0.35, 0.1], [-0.4, -0.2], [0.3, 0.0]])
def test_distance_jacobian_matches_finite_differences(q: list[float]) -> None:
    robot = _robot()
    pair = (_geom(robot, "arm"), _geom(robot, "post"))
    task = CollisionAvoidanceTask([pair], margin=0.5, weight=2.0, max_active=1)
    q0 = np.array(q)
    e0, J = task.compute_error(robot, q0), task.compute_jacobian(robot, q0)
    assert e0[0] > 0  # inside the margin: the row is active
    fd = task_jacobian_fd(task, robot, q0)
    np.testing.assert_allclose(J[0], fd[0], atol=1e-5, rtol=1e-4)


def test_rows_are_zero_outside_the_margin() -> None:
    robot = _robot()
    pair = (_geom(robot, "arm"), _geom(robot, "post"))
    task = CollisionAvoidanceTask([pair], margin=0.01)
    q = np.array([2.0, 0.0])  # arm swung far away from the post
    assert not task.compute_error(robot, q).any()
    assert not task.compute_jacobian(robot, q).any()


def test_a_target_inside_the_post_stops_at_the_margin() -> None:
    robot = _robot()
    pair = (_geom(robot, "arm"), _geom(robot, "post"))
    margin = 0.01
    avoid = CollisionAvoidanceTask([pair], margin=margin)
    reach = PositionTask("tip", [0.5, 0.0, 0.0])
    # The goal swings the tip from -y through the post to +y over 80 tracking frames.
    goals = [[0.5 * np.cos(a), 0.5 * np.sin(a), 0.0] for a in np.linspace(-0.4, 0.6, 80)]

    def track(tasks: list[object]) -> list[float]:
        prob = build_problem(robot, tasks, q0=[-0.4, 0.0])  # type: ignore[arg-type]
        q, dists = np.array([-0.4, 0.0]), []
        for g in goals:  # warm-started frames, as the retargeter runs them
            reach.set_target(g)
            prob.q0 = q
            q = solve_problem(prob, method="dls", max_iter=3).q
            robot.forward(q)
            dists.append(float(avoid.distances(robot)[0][0]))
        return dists

    with_task = track([reach, avoid])
    assert min(with_task) > 0.0, "the arm passed into the post"
    assert 0.5 * margin < with_task[-1] <= margin + 1e-6  # held at the margin
    assert min(track([reach])) < -0.02  # without the task it goes through


def test_default_pairs_skip_parent_child_and_same_limb() -> None:
    robot = Robot.load("op3")
    pairs = default_pairs(robot)
    m = robot.model
    assert pairs
    names = {(m.body(m.geom_bodyid[a]).name, m.body(m.geom_bodyid[b]).name) for a, b in pairs}
    for a, b in names:
        assert a != b
        assert m.body(a).parentid[0] != m.body(b).id and m.body(b).parentid[0] != m.body(a).id
    # An arm against the trunk and one leg against the other are among them.
    flat = {frozenset(p) for p in names}
    assert any("body_link" in p and "r_el_link" in p for p in flat)
    assert any("l_ank_roll_link" in p and "r_ank_roll_link" in p for p in flat)


def test_pairs_by_body_name_and_bad_input() -> None:
    robot = _robot()
    assert pairs_between(robot, [(["arm"], ["post"])]) == [
        (
            min(_geom(robot, "arm"), _geom(robot, "post")),
            max(_geom(robot, "arm"), _geom(robot, "post")),
        )
    ]
    with pytest.raises(UnknownNameError, match="unknown body 'elbow'"):
        pairs_between(robot, [(["elbow"], ["post"])])
    with pytest.raises(InputError, match="at least one geom pair"):
        CollisionAvoidanceTask([])
    with pytest.raises(InputError, match="margin must be > 0"):
        CollisionAvoidanceTask([(0, 1)], margin=0.0)


def test_rows_take_the_column_factors_of_their_group() -> None:
    robot = _robot()
    pair = (_geom(robot, "arm"), _geom(robot, "post"))
    q = np.array([0.35, 0.1])
    free = CollisionAvoidanceTask([pair], margin=0.5, max_active=1, groups=[1])
    J = free.compute_jacobian(robot, q).copy()
    free.column_scale = np.array([[0.0, 0.0], [0.5, 1.0]])  # group 1: half on the swing
    np.testing.assert_allclose(free.compute_jacobian(robot, q), J * [0.5, 1.0])
    free.column_scale = np.array([[1.0, 1.0], [0.0, 0.0]])
    assert not free.compute_jacobian(robot, q).any()
    with pytest.raises(InputError, match="groups must be 1 integers >= 0"):
        CollisionAvoidanceTask([pair], groups=[-1])
    with pytest.raises(InputError, match="groups must be 1 integers"):
        CollisionAvoidanceTask([pair], groups=[0, 1])


@pytest.mark.parametrize("q", [[0.12, 0.0], [0.155, 0.0], [0.14, 0.1]])
def test_penetrating_rows_match_finite_differences(q: list[float]) -> None:
    """In contact the row steepens over the first 5 mm of depth: its Jacobian still
    matches finite differences, on both sides of that depth."""
    robot = _robot()
    pair = (_geom(robot, "arm"), _geom(robot, "post"))
    task = CollisionAvoidanceTask([pair], margin=0.02, max_active=1, penetration_gain=20.0)
    q0 = np.array(q)
    robot.forward(q0)
    assert task.distances(robot)[0][0] < 0.0  # in contact
    J = task.compute_jacobian(robot, q0)
    fd = task_jacobian_fd(task, robot, q0, h=1e-7)
    np.testing.assert_allclose(J[0], fd[0], atol=1e-4, rtol=1e-4)
    with pytest.raises(InputError, match="penetration_gain must be >= 1"):
        CollisionAvoidanceTask([pair], penetration_gain=0.5)


@pytest.mark.parametrize("name", ["g1", "toddlerbot", "op3"])
def test_the_box_test_never_skips_a_pair_inside_its_margin(name: str) -> None:
    """kernel.boxes_apart skips a distance query only where the pair is truly a margin
    apart: over random poses, every pair it calls apart has mj_geomDistance >= margin
    (and it does skip pairs, or it would buy nothing)."""
    robot = Robot.load(name)
    m, d = robot.model, robot.data
    pairs = np.array(default_pairs(robot), dtype=np.int64)
    margins = np.full(len(pairs), 0.05)
    rng = np.random.default_rng(11)
    ft, skipped = np.zeros(6), 0
    for _ in range(20):
        q = robot.clip_to_limits(robot.integrate(robot.q_neutral, rng.uniform(-1.5, 1.5, robot.nv)))
        robot.set_q(q)
        out = np.zeros(len(pairs), dtype=np.bool_)
        cand = np.arange(len(pairs), dtype=np.int64)
        kernel.boxes_apart(d.geom_xpos, d.geom_xmat, m.geom_aabb, pairs, cand, margins, out)
        for i in np.flatnonzero(out):
            dist = mujoco.mj_geomDistance(m, d, int(pairs[i, 0]), int(pairs[i, 1]), 1.0, ft)
            assert dist >= margins[i] - 1e-9, (name, pairs[i], dist)
        skipped += int(out.sum())
    assert skipped > 0
