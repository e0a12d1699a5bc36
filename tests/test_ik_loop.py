"""The one local loop (robot_ik.ik.loop) through every API, for every task type; the
validation of the start, limits respected, ``set_target`` consistent with a fresh task."""

from __future__ import annotations

import copy
import math
import pickle
import threading

import mujoco
import numpy as np
import pytest
from conftest import task_jacobian_fd
from hypothesis import given, settings
from hypothesis import strategies as st
from test_ik_tasks import ARM6

from robot_ik import Robot
from robot_ik.errors import InputError
from robot_ik.ik import (
    IKSolver,
    OrientationTask,
    PoseTask,
    PositionTask,
    PostureTask,
    Task,
    build_problem,
    solve,
    solve_problem,
)

# A 7-dof spatial arm (z, y, z, y, z, y, z hinges): redundant, so the 9 × 7 two-axis
# pose Jacobian has rank ≤ 6 and its JᵀJ is singular by construction.
ARM7 = """
<mujoco model="arm7">
  <compiler angle="radian"/>
  <default>
    <joint type="hinge" limited="true" range="-2.8 2.8"/><geom type="capsule" size="0.02"/>
  </default>
  <worldbody>
    <body name="l1" pos="0 0 0.1">
      <joint name="q1" axis="0 0 1"/><geom fromto="0 0 0 0 0 0.1"/>
      <body name="l2" pos="0 0 0.1">
        <joint name="q2" axis="0 1 0" range="-1.9 1.9"/><geom fromto="0 0 0 0 0 0.2"/>
        <body name="l3" pos="0 0 0.2">
          <joint name="q3" axis="0 0 1"/><geom fromto="0 0 0 0 0 0.1"/>
          <body name="l4" pos="0 0 0.1">
            <joint name="q4" axis="0 1 0" range="-2.2 0.2"/><geom fromto="0 0 0 0 0 0.2"/>
            <body name="l5" pos="0 0 0.2">
              <joint name="q5" axis="0 0 1"/><geom fromto="0 0 0 0 0 0.1"/>
              <body name="l6" pos="0 0 0.1">
                <joint name="q6" axis="0 1 0"/><geom fromto="0 0 0 0 0 0.08"/>
                <body name="l7" pos="0 0 0.08">
                  <joint name="q7" axis="0 0 1"/><geom fromto="0 0 0 0.03 0 0.03"/>
                  <site name="tool" pos="0.03 0 0.05" quat="0.9238795 0 0.3826834 0"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

# Two branches on one root joint: the "hand" site is moved by dofs 0, 2, 3 only (a gather
# of non-contiguous columns), the "finger" site by dofs 0 and 1 (a contiguous range that is
# not every dof).
BRANCHED = """
<mujoco model="branched">
  <compiler angle="radian"/>
  <default>
    <joint type="hinge" limited="true" range="-2.0 2.0"/><geom type="capsule" size="0.02"/>
  </default>
  <worldbody>
    <body name="root" pos="0 0 0.1">
      <joint name="r" axis="0 0 1"/><geom fromto="0 0 0 0 0 0.1"/>
      <body name="a" pos="0.05 0 0.1">
        <joint name="a1" axis="0 1 0"/><geom fromto="0 0 0 0.2 0 0"/>
        <site name="finger" pos="0.2 0 0"/>
      </body>
      <body name="b" pos="-0.05 0 0.1">
        <joint name="b1" axis="1 0 0"/><geom fromto="0 0 0 0 0 0.2"/>
        <body name="b2" pos="0 0 0.2">
          <joint name="b2" axis="0 1 0"/><geom fromto="0 0 0 0.15 0 0"/>
          <site name="hand" pos="0.15 0 0" quat="0.7071068 0 0 0.7071068"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


_ARM6 = Robot.from_xml_string(ARM6)


@pytest.fixture(scope="module")
def arm6() -> Robot:
    return _ARM6


@pytest.fixture(scope="module")
def arm7() -> Robot:
    return Robot.from_xml_string(ARM7)


@pytest.fixture(scope="module")
def branched() -> Robot:
    return Robot.from_xml_string(BRANCHED)


def _goal_near(
    robot: Robot, frame: str, q: np.ndarray, rng: np.random.Generator, spread: float
) -> tuple[np.ndarray, np.ndarray]:
    """Frame pose at a configuration within ``spread`` [rad] per joint of ``q``."""
    qt = robot.clip_to_limits(q + rng.uniform(-spread, spread, robot.nq))
    return robot.frame_pose(qt, frame)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class TwoMethodPose(Task):
    """A pose task written here from scratch with only the two task methods: the
    two-axis error of Zhao & Badler 1994, weighted like ``PoseTask`` with ``omega``."""

    has_position = True
    has_orientation = True

    def __init__(self, frame: str, p: np.ndarray, quat: np.ndarray, omega: float = 0.5) -> None:
        self.frame = frame
        self.p = np.array(p, dtype=float)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float) / np.linalg.norm(quat))
        self.R = R.reshape(3, 3)
        self.wp, self.wr = math.sqrt(omega), math.sqrt(1.0 - omega)

    @property
    def dim(self) -> int:
        return 9

    def write_error(self, robot: Robot, e: np.ndarray) -> tuple[float, float]:
        pos, rot = robot.current_position_rotation(self.frame)
        e[:3] = self.wp * (pos - self.p)
        e[3:6] = self.wr * (rot[:, 0] - self.R[:, 0])
        e[6:9] = self.wr * (rot[:, 1] - self.R[:, 1])
        c = 0.5 * (float(np.trace(rot @ self.R.T)) - 1.0)
        return float(np.linalg.norm(pos - self.p)), math.acos(min(1.0, max(-1.0, c)))

    def write_jacobian(self, robot: Robot, J: np.ndarray) -> None:
        jp, jr = np.zeros((3, robot.nv)), np.zeros((3, robot.nv))
        robot.frame_view(self.frame or "").jacobian(jp, jr)
        _, rot = robot.current_position_rotation(self.frame or "")
        J[:3] = self.wp * jp
        J[3:6] = -self.wr * _skew(rot[:, 0]) @ jr
        J[6:9] = -self.wr * _skew(rot[:, 1]) @ jr


@pytest.mark.parametrize(
    ("model", "frame"), [("arm6", "tool"), ("arm7", "tool"), ("branched", "hand")]
)
def test_a_task_of_two_methods_takes_the_same_loop_as_a_built_in_one(
    model: str, frame: str, request: pytest.FixtureRequest
) -> None:
    """A task type the package does not know, with only ``write_error`` and
    ``write_jacobian``, gets the same iterates as ``PoseTask`` (all dofs active, a
    redundant arm, and a frame that only some dofs move)."""
    robot: Robot = request.getfixturevalue(model)
    rng = np.random.default_rng(4)
    n_conv = 0
    for _ in range(10):
        q0 = robot.random_q(rng)
        p, quat = _goal_near(robot, frame, q0, rng, 0.4)
        kw = {"q0": q0, "pos_tol": 1e-6, "rot_tol": 1e-6, "max_iter": 30}
        mine = solve(robot, [TwoMethodPose(frame, p, quat, omega=0.3)], **kw)
        theirs = solve(robot, [PoseTask(frame, p, quat, omega=0.3)], **kw)
        assert mine.iterations == theirs.iterations
        assert mine.converged == theirs.converged
        np.testing.assert_allclose(mine.q, theirs.q, atol=1e-9)
        assert mine.position_error == pytest.approx(theirs.position_error, rel=1e-6, abs=1e-12)
        n_conv += mine.converged
    assert n_conv >= 8


def test_custom_task_jacobian_matches_finite_differences(arm7: Robot) -> None:
    rng = np.random.default_rng(8)
    q = arm7.random_q(rng, margin=0.3)
    task = TwoMethodPose("tool", [0.2, 0.1, 0.3], [0.9, 0.1, 0.3, 0.2])
    J = task.compute_jacobian(arm7, q)
    np.testing.assert_allclose(J, task_jacobian_fd(task, arm7, q), atol=1e-6)


def test_weight_changed_after_a_solve_is_used_by_the_next_solve(arm6: Robot) -> None:
    """Regression: ``task.weight = 2`` after the first solve was silently ignored (the
    cached loop had captured the old weight)."""
    a = PositionTask("tool", [0.9, 0.4, 0.2])  # out of reach: the weights trade off
    b = PositionTask("b4", [-0.3, -0.2, 0.05])
    q0 = arm6.q_neutral + 0.1
    solve(arm6, [a, b], q0=q0, max_iter=40)
    a.weight = 4.0
    again = solve(arm6, [a, b], q0=q0, max_iter=40)
    fresh = solve(
        arm6,
        [PositionTask("tool", [0.9, 0.4, 0.2], weight=4.0), PositionTask("b4", [-0.3, -0.2, 0.05])],
        q0=q0,
        max_iter=40,
    )
    np.testing.assert_array_equal(again.q, fresh.q)
    assert again.cost == fresh.cost
    with pytest.raises(InputError, match="weight must be a finite number >= 0"):
        a.weight = -1.0


def test_omega_changed_after_a_solve_is_used_by_the_next_solve(arm6: Robot) -> None:
    """Regression: like ``weight``, ``PoseTask.omega`` set after a solve was ignored."""
    p, quat = arm6.frame_pose(arm6.q_neutral + 0.3, "tool")
    task = PoseTask("tool", p + 0.5, quat)  # out of reach: omega trades position for angle
    tasks = [task]
    first = solve(arm6, tasks, max_iter=30)
    task.omega = 0.9
    again = solve(arm6, tasks, max_iter=30)
    fresh = solve(arm6, [PoseTask("tool", p + 0.5, quat, omega=0.9)], max_iter=30)
    np.testing.assert_array_equal(again.q, fresh.q)
    assert not np.allclose(first.q, again.q)
    with pytest.raises(InputError, match=r"omega must be in \[0, 1\]"):
        task.omega = 1.5


def test_two_threads_on_two_robots_get_the_serial_answers() -> None:
    """No state is shared between robots: two threads solving through the mapping call
    on two robots at once give bit for bit what the same solves give one after another."""
    robots = [Robot.from_xml_string(ARM6), Robot.from_xml_string(ARM7)]
    cases = []
    for k, robot in enumerate(robots):
        rng = np.random.default_rng(20 + k)
        qs, goals = [], []
        for _ in range(150):
            q = robot.random_q(rng)
            qs.append(q)
            goals.append(_goal_near(robot, "tool", q, rng, 0.3))
        cases.append((robot, qs, goals))

    def run(robot: Robot, qs: list, goals: list, out: list) -> None:
        for q, (p, quat) in zip(qs, goals, strict=True):
            r = solve(robot, {"tool": (p, quat)}, q0=q, pos_tol=1e-3, rot_tol=math.radians(1))
            out.append((np.array(r.q), r.iterations, r.converged))

    serial: list[list] = [[], []]
    for (robot, qs, goals), out in zip(cases, serial, strict=True):
        run(robot.copy(), qs, goals, out)
    threaded: list[list] = [[], []]
    start = threading.Barrier(2)

    def worker(i: int) -> None:
        start.wait(timeout=60)
        run(*cases[i], threaded[i])

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not any(t.is_alive() for t in threads)
    for s_out, t_out in zip(serial, threaded, strict=True):
        assert len(t_out) == len(s_out) == 150
        for (qa, ia, ca), (qb, ib, cb) in zip(s_out, t_out, strict=True):
            np.testing.assert_array_equal(qa, qb)
            assert (ia, ca) == (ib, cb)


def test_prepared_solver_is_re_targeted_and_matches_the_one_shot_call(arm6: Robot) -> None:
    rng = np.random.default_rng(6)
    q = arm6.random_q(rng, margin=0.3)
    p, quat = _goal_near(arm6, "tool", q, rng, 0.3)
    solver = IKSolver(arm6, {"tool": (p, quat)}, pos_tol=1e-3, rot_tol=math.radians(1))
    for _ in range(8):
        p, quat = _goal_near(arm6, "tool", q, rng, 0.3)
        solver.set_targets({"tool": (p, quat)})
        a = solver.solve(q)
        b = solve(arm6, {"tool": (p, quat)}, q0=q, pos_tol=1e-3, rot_tol=math.radians(1))
        assert a.converged and b.converged
        assert a.iterations == b.iterations
        np.testing.assert_array_equal(a.q, b.q)
        assert not a.q.flags.writeable
        q = np.array(a.q)
    with pytest.raises(InputError, match=r"set_targets needs the goals the solver was built"):
        solver.set_targets({"b4": p})
    with pytest.raises(InputError, match=r"set_targets needs"):
        IKSolver(arm6, [PoseTask("tool", p, quat)]).set_targets({"tool": (p, quat)})


def test_posture_task_alone_goes_through_the_same_loop(arm6: Robot) -> None:
    target = arm6.q_neutral + 0.4
    res = solve(arm6, [PostureTask(target, gains=1.0)], q0=arm6.q_neutral, pos_tol=1e-6)
    assert res.converged
    np.testing.assert_allclose(res.q, arm6.clip_to_limits(target), atol=1e-5)


def test_tracking_start_is_validated_and_clipped(arm6: Robot) -> None:
    task = PoseTask("tool", *arm6.frame_pose(arm6.q_neutral + 0.2, "tool"))
    tasks = [task]
    solve(arm6, tasks)  # the next calls reuse this solver
    with pytest.raises(InputError, match=r"q0 contains nan at index 2 \(joint 'j3'\)"):
        solve(arm6, tasks, q0=[0.0, 0.0, math.nan, 0.0, 0.0, 0.0])
    with pytest.raises(InputError, match=r"q0 contains inf at index 0"):
        solve(arm6, tasks, q0=np.array([math.inf, 0.0, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(InputError, match=r"q0"):
        solve(arm6, tasks, q0=[0.0, 0.0, 0.0])
    # A start outside the limits is clipped into them, as build_problem does.
    outside = np.array([3.5, -3.0, 0.1, 0.2, 2.9, 0.0])
    a = solve(arm6, tasks, q0=outside, max_iter=1)
    b = solve_problem(build_problem(arm6, tasks, q0=outside), max_iter=1)
    assert arm6.within_limits(a.q)
    np.testing.assert_allclose(a.q, b.q, atol=1e-12)
    # A list start and a float32 start are accepted like an array.
    c = solve(arm6, tasks, q0=outside.tolist(), max_iter=1)
    np.testing.assert_allclose(c.q, a.q, atol=1e-12)
    d = solve(arm6, tasks, q0=outside.astype(np.float32), max_iter=1)
    assert arm6.within_limits(d.q)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    spread=st.floats(0.05, 1.5),
    method=st.sampled_from(["dls", "pinv"]),
)
def test_tracking_results_stay_inside_the_limits(seed: int, spread: float, method: str) -> None:
    robot = _ARM6
    rng = np.random.default_rng(seed)
    task = PoseTask("tool", [0, 0, 0], [1, 0, 0, 0])
    q = robot.random_q(rng)
    for _ in range(3):
        p, quat = _goal_near(robot, "tool", q, rng, spread)
        task.set_target(p, quat)
        res = solve(robot, [task], q0=q, method=method, max_iter=20)
        assert robot.within_limits(res.q, tol=0.0)
        assert np.isfinite(res.q).all()
        assert math.isfinite(res.position_error) and math.isfinite(res.orientation_error)
        q = np.array(res.q)


@settings(max_examples=50, deadline=None)
@given(
    quat=st.lists(st.floats(-10.0, 10.0), min_size=4, max_size=4).filter(
        lambda v: sum(x * x for x in v) > 1e-6
    ),
    pos=st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
)
def test_set_target_matches_a_fresh_task(quat: list[float], pos: list[float]) -> None:
    fresh = PoseTask("tool", pos, quat)
    task = PoseTask("tool", [0.3, 0.2, 0.1], [0.0, 1.0, 0.0, 0.0])
    task.set_target(np.array(pos), np.array(quat))
    np.testing.assert_allclose(task.position, fresh.position, atol=0)
    np.testing.assert_allclose(task.quaternion, fresh.quaternion, atol=1e-15)
    assert float(np.linalg.norm(task.quaternion)) == pytest.approx(1.0, abs=1e-12)
    # The goal rotation is the quaternion's matrix (rows) and its x and y axes.
    w, x, y, z = task.quaternion
    M = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    np.testing.assert_allclose(task.goal_matrix, M, atol=1e-12)
    np.testing.assert_allclose(task.goal_axes, M[:, :2].T.reshape(-1), atol=1e-12)


def test_bad_set_target_leaves_the_goal_unchanged() -> None:
    task = PoseTask("tool", [0.3, 0.2, 0.1], [0.0, 1.0, 0.0, 0.0])
    before = (task.position.copy(), task.quaternion.copy(), task.goal_matrix.copy())
    with pytest.raises(InputError, match=r"orientation target \[0.0, 0.0, 0.0, 0.0\] has zero"):
        task.set_target([1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InputError, match=r"orientation target contains nan at index 1"):
        task.set_target(np.array([1.0, 1.0, 1.0]), np.array([1.0, math.nan, 0.0, 0.0]))
    with pytest.raises(InputError, match=r"position target contains inf at index 0"):
        task.set_target(np.array([math.inf, 1.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(InputError, match=r"position target must have 3 numbers"):
        task.set_target([1.0, 1.0], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(task.position, before[0])
    np.testing.assert_array_equal(task.quaternion, before[1])
    np.testing.assert_array_equal(task.goal_matrix, before[2])
    # A merely huge (finite) quaternion is normalized, not refused.
    task.set_target([0.0, 0.0, 0.0], [1e200, 1e200, 0.0, 0.0])
    np.testing.assert_allclose(task.quaternion, [math.sqrt(0.5), math.sqrt(0.5), 0, 0])


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copied_tasks_keep_their_goal_views(how: str) -> None:
    """Regression: a task's position, matrix and quaternion are views of one buffer that
    set_target writes; a copy must keep them views of its own buffer."""
    task = PoseTask("tool", [0.3, 0.2, 0.1], [1.0, 0.0, 0.0, 0.0])
    ori = OrientationTask("tool", [1.0, 0.0, 0.0, 0.0])
    if how == "deepcopy":
        task2, ori2 = copy.deepcopy(task), copy.deepcopy(ori)
    else:
        task2, ori2 = pickle.loads(pickle.dumps(task)), pickle.loads(pickle.dumps(ori))
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    task2.set_target([0.1, 0.2, 0.3], quat)
    ori2.set_target(quat)
    np.testing.assert_array_equal(task2.position, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(task2.quaternion, quat)
    np.testing.assert_array_equal(ori2.target, quat)
    np.testing.assert_allclose(task2.goal_matrix, np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    np.testing.assert_allclose(ori2.goal_matrix, np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    np.testing.assert_array_equal(task.position, [0.3, 0.2, 0.1])  # the original untouched


@pytest.mark.parametrize(
    "make",
    [
        lambda p, q: PositionTask("tool", p, weight=1.7),
        lambda p, q: PositionTask("tool", p, offset=[0.02, -0.01, 0.03]),
        lambda p, q: PoseTask("tool", p, q, omega=0.3, weight=1.4),
        lambda p, q: PoseTask("tool", p, q, orientation="log"),
        lambda p, q: OrientationTask("tool", q, weight=0.6),
        lambda p, q: PostureTask(gains=0.3, weight=2.0),
    ],
)
def test_the_loop_writers_equal_the_two_task_methods(make: object, arm6: Robot) -> None:
    """What the loop calls (each task's writers bound to the stacked buffers) gives the
    error and Jacobian of the task's own methods."""
    rng = np.random.default_rng(9)
    q = arm6.random_q(rng, margin=0.2)
    p, quat = arm6.frame_pose(arm6.random_q(rng), "tool")
    task = make(p, quat)  # type: ignore[operator]
    e, J = build_problem(arm6, [task], q0=q).evaluate(q)
    np.testing.assert_allclose(e, task.compute_error(arm6, q), atol=1e-12)
    np.testing.assert_allclose(J, task.compute_jacobian(arm6, q), atol=1e-12)


def test_the_solver_cache_of_a_robot_is_bounded(arm6: Robot) -> None:
    from robot_ik.ik.solve import SOLVER_CACHE_SIZE

    robot = arm6.copy()
    for k in range(SOLVER_CACHE_SIZE + 8):
        solve(robot, [PositionTask("tool", [0.2, 0.1, 0.3 + 0.001 * k])], max_iter=2)
    assert len(robot.solver_cache) == SOLVER_CACHE_SIZE
    assert arm6.copy().solver_cache == {}  # a copy starts with its own, empty


def test_a_bad_goal_in_the_mapping_call_is_refused(arm6: Robot) -> None:
    solve(arm6, {"tool": ([0.2, 0.1, 0.3], [1.0, 0.0, 0.0, 0.0])})
    with pytest.raises(InputError, match=r"orientation target \[0.0, 0.0, 0.0, 0.0\] has zero"):
        solve(arm6, {"tool": ([0.2, 0.1, 0.3], [0.0, 0.0, 0.0, 0.0])})
    with pytest.raises(InputError, match=r"position target contains nan"):
        solve(arm6, {"tool": ([math.nan, 0.1, 0.3], [1.0, 0.0, 0.0, 0.0])})


def test_solver_without_a_start_starts_from_the_neutral_pose(arm6: Robot) -> None:
    """Whatever earlier solves (and their restarts) did, ``solve()`` starts at neutral."""
    goal = {"tool": arm6.frame_pose(arm6.q_neutral + 0.5, "tool")[0]}
    solver = IKSolver(arm6, goal, time_budget=2.0, max_iter=3, max_restarts=4)
    first = solver.solve()
    solver.solve(arm6.q_neutral - 1.0)  # may restart from other seeds
    again = solver.solve()
    np.testing.assert_array_equal(first.q, again.q)
    fresh = IKSolver(arm6, goal, time_budget=2.0, max_iter=3, max_restarts=4).solve()
    np.testing.assert_array_equal(first.q, fresh.q)


def test_set_targets_refuses_a_goal_of_another_kind_for_the_same_frame(arm6: Robot) -> None:
    """The prepared solver lets each task validate its goal; a position for a frame built
    with a pose (or the reverse) is still refused with the kinds it was built with, and a
    bad value of the right kind with the task's own message."""
    p, quat = [0.2, 0.1, 0.3], [1.0, 0.0, 0.0, 0.0]
    pose = IKSolver(arm6, {"tool": (p, quat)})
    with pytest.raises(InputError, match=r"set_targets needs the goals .*\('tool', True\)"):
        pose.set_targets({"tool": p})
    position = IKSolver(arm6, {"tool": p})
    with pytest.raises(InputError, match=r"set_targets needs the goals .*\('tool', False\)"):
        position.set_targets({"tool": (p, quat)})
    with pytest.raises(InputError, match=r"orientation target \[0.0, 0.0, 0.0, 0.0\] has zero"):
        pose.set_targets({"tool": (p, [0.0, 0.0, 0.0, 0.0])})
    with pytest.raises(InputError, match=r"position target contains nan"):
        position.set_targets({"tool": [math.nan, 0.1, 0.3]})


def test_rank_bounds_of_the_built_in_tasks(arm7: Robot) -> None:
    """The two-axis forms have more rows than independent ones; the bound is what the
    Jacobian's rank reaches at a generic configuration."""
    q = arm7.random_q(np.random.default_rng(3))
    for task, bound in (
        (PoseTask("tool", [0.2, 0.1, 0.3], [1, 0, 0, 0]), 6),
        (PoseTask("tool", [0.2, 0.1, 0.3], [1, 0, 0, 0], orientation="log"), 6),
        (OrientationTask("tool", [1, 0, 0, 0]), 3),
        (PositionTask("tool", [0.2, 0.1, 0.3]), 3),
    ):
        assert task.rank == bound
        assert np.linalg.matrix_rank(task.compute_jacobian(arm7, q)) == bound


def test_dls_step_on_a_jtj_singular_by_construction_equals_the_full_test(arm7: Robot) -> None:
    """The DLS rule told that ``JᵀJ`` is singular by construction (a pose on a 7-dof arm)
    skips the factorization that finds the tiny pivot, and gives the same step."""
    from robot_ik.ik.dls import DLSRule, dls_normal

    rng = np.random.default_rng(5)
    rule = DLSRule()
    for _ in range(20):
        q = arm7.random_q(rng)
        task = PoseTask("tool", *arm7.frame_pose(arm7.random_q(rng), "tool"))
        J, e = task.compute_jacobian(arm7, q), task.compute_error(arm7, q)
        A, b = J.T @ J, -(J.T @ e)
        full = dls_normal(A, b, 0.0, True, rule.eps2, rule.lambda_max)
        assert full is not None
        fast = rule.normal(A, b, deficient=True)
        assert fast is not None
        # The full test's λ is λ_max (1 - s/ε²) with s the square of a rounding-noise
        # pivot (up to ~1e-14), and the step's near-null component scales with 1/λ.
        np.testing.assert_allclose(fast, full, rtol=1e-7, atol=1e-12)
        np.testing.assert_array_equal(rule.normal(A, b), full)  # the default: the full test
