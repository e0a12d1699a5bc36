"""IK solvers: convergence, limits, singularities, bad input, constraints, priorities."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from conftest import require_file
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_ik_tasks import ARM6, FLOATING, PLANAR3, REDUNDANT5

import robot_ik
from robot_ik import Robot
from robot_ik.errors import InputError, UnknownNameError
from robot_ik.ik import (
    METHODS,
    IKResult,
    LinearEquality,
    LinearInequality,
    PoseTask,
    PositionTask,
    PostureTask,
    build_problem,
    prepare_solve,
    solve,
    solve_problem,
)
from robot_ik.ik import dls as dls_mod
from robot_ik.ik.nullspace import nullspace_step, priority_step

ITER = {"ccd": 300}


def _reachable_pose(
    robot: Robot, frame: str, rng: np.random.Generator, q: np.ndarray, spread: float
):
    """A pose of ``frame`` at a configuration within ``spread`` [rad] of ``q``."""
    dq = rng.uniform(-spread, spread, robot.nv)
    if robot.has_floating_base:
        dq[:6] *= 0.2
    qt = robot.clip_to_limits(robot.integrate(q, dq))
    return robot.frame_pose(qt, frame)


@pytest.fixture(scope="module")
def arm6() -> Robot:
    return Robot.from_xml_string(ARM6)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_reaches_reachable_positions(method: str, arm6: Robot) -> None:
    rng = np.random.default_rng(11)
    for _ in range(4):
        q0 = arm6.random_q(rng, margin=0.5)
        p, _ = _reachable_pose(arm6, "tool", rng, q0, 0.3)
        res = solve(arm6, {"tool": p}, q0=q0, method=method, max_iter=ITER.get(method, 100))
        assert res.converged, res
        assert res.position_error <= 1e-4
        np.testing.assert_allclose(arm6.frame_pose(res.q, "tool")[0], p, atol=1e-4)
        assert arm6.within_limits(res.q)
        assert res.method == method


@pytest.mark.parametrize("method", [m for m in METHODS if m != "ccd"])
@pytest.mark.parametrize("orientation", ["axes", "log"])
def test_every_jacobian_method_reaches_reachable_poses(
    method: str, orientation: Literal["axes", "log"], arm6: Robot
) -> None:
    rng = np.random.default_rng(12)
    for _ in range(3):
        q0 = arm6.random_q(rng, margin=0.5)
        p, quat = _reachable_pose(arm6, "tool", rng, q0, 0.3)
        task = PoseTask("tool", p, quat, orientation=orientation)
        res = solve(arm6, [task], q0=q0, method=method)
        assert res.converged, res
        assert res.position_error <= 1e-4 and res.orientation_error <= 1e-3


def test_ccd_reaches_a_pose_on_a_six_dof_arm(arm6: Robot) -> None:
    rng = np.random.default_rng(13)
    q0 = arm6.random_q(rng, margin=0.5)
    p, quat = _reachable_pose(arm6, "tool", rng, q0, 0.1)
    res = solve(
        arm6, {"tool": (p, quat)}, q0=q0, method="ccd", max_iter=2000, pos_tol=1e-3, rot_tol=1e-2
    )
    assert res.converged, res


def _bundled(name: str) -> Robot:
    return Robot.load(name)


def _deepest_frame(robot: Robot) -> str:
    """The frame with the most dofs above it (the tool of an arm)."""
    return max(robot.frame_names, key=lambda f: (len(robot.frame_dofs(f)), f))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", ["so101", "koch"])
def test_every_method_on_bundled_arms(name: str, method: str) -> None:
    robot = _bundled(name)
    frame = "gripper" if "gripper" in robot.frame_names else _deepest_frame(robot)
    rng = np.random.default_rng(5)
    for _ in range(2):
        q0 = robot.random_q(rng, margin=0.3)
        p, _ = _reachable_pose(robot, frame, rng, q0, 0.2)
        res = solve(robot, {frame: p}, q0=q0, method=method, max_iter=ITER.get(method, 100))
        assert res.converged, res
        assert robot.within_limits(res.q)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_on_the_makers_so101(method: str, robots_dir: Path) -> None:
    xml = require_file(robots_dir / "so101" / "so101_new_calib.xml")
    robot = Robot.from_mjcf(xml)
    rng = np.random.default_rng(6)
    q0 = robot.random_q(rng, margin=0.3)
    p, quat = _reachable_pose(robot, "gripperframe", rng, q0, 0.2)
    goal = {"gripperframe": p} if method == "ccd" else {"gripperframe": (p, quat)}
    res = solve(robot, goal, q0=q0, method=method, max_iter=ITER.get(method, 100))
    assert res.converged, res
    assert robot.within_limits(res.q)


@pytest.mark.parametrize("method", [m for m in METHODS if m != "ccd"])
@pytest.mark.parametrize("source", ["bundled", "inline"])
def test_free_floating_base_and_ball_joints(method: str, source: str) -> None:
    """Both feet held, hands moved: op3 (free base, nq != nv) or the inline floating model."""
    if source == "bundled":
        robot = _bundled("op3")
        holds, moves = ["l_foot", "r_foot"], ["l_hand", "r_hand"]
        assert set(holds + moves) <= set(robot.frame_names)
    else:
        robot = Robot.from_xml_string(FLOATING)
        holds, moves = ["foot"], ["hand"]
    assert robot.nq != robot.nv
    rng = np.random.default_rng(8)
    q0 = robot.q_neutral
    dq = np.zeros(robot.nv)
    dq[:6] = rng.normal(scale=0.05, size=6)
    dq[6:] = rng.uniform(-0.3, 0.3, robot.nv - 6)
    qt = robot.clip_to_limits(robot.integrate(q0, dq))
    tasks: list[PoseTask | PositionTask] = [PoseTask(f, *robot.frame_pose(qt, f)) for f in holds]
    tasks += [PositionTask(f, robot.frame_pose(qt, f)[0]) for f in moves]
    res = solve(robot, tasks, q0=q0, method=method)
    assert res.converged, res
    assert robot.within_limits(res.q)
    for s in robot.quaternion_slices:
        assert np.linalg.norm(res.q[s]) == pytest.approx(1.0)


@pytest.mark.parametrize("method", METHODS)
@given(
    target=st.lists(st.floats(-1.2, 1.2), min_size=3, max_size=3),
    start=st.lists(st.floats(-4.0, 4.0), min_size=6, max_size=6),
    orient=st.booleans(),
)
@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_solution_is_inside_limits_and_finite(method, target, start, orient, arm6: Robot) -> None:
    """Any target (reachable or not) and any start (even outside the limits)."""
    goal = {"tool": (target, [0.5, 0.5, 0.5, 0.5])} if orient else {"tool": target}
    res = solve(arm6, goal, q0=start, method=method, max_iter=30)
    assert np.isfinite(res.q).all()
    assert arm6.within_limits(res.q)
    assert math.isfinite(res.position_error) and math.isfinite(res.orientation_error)
    assert math.isfinite(res.cost)


@pytest.mark.parametrize("method", ["dls", "pinv", "qp", "nullspace", "ccd"])
def test_stretched_arm_target_on_its_line(method: str) -> None:
    """At q = 0 the planar arm is straight along +x; the target lies on that line."""
    robot = Robot.from_xml_string(PLANAR3)
    q0 = np.zeros(3)
    target = [0.45, 0.0, 0.0]
    J = robot.jacobian(q0, "tip")[:3]
    assert np.linalg.matrix_rank(J, tol=1e-9) < 2  # singular: no motion along the line
    res = solve(robot, {"tip": target}, q0=q0, method=method, max_iter=ITER.get(method, 100))
    assert np.isfinite(res.q).all() and robot.within_limits(res.q)
    assert res.position_error <= 0.15 + 1e-9  # never worse than the start
    if method == "ccd":
        assert res.converged, res  # the straight-chain trick breaks the symmetry
    # Started off the singularity by a hair, the damped step stays bounded and converges.
    res2 = solve(robot, {"tip": target}, q0=[1e-4, -1e-4, 1e-4], method=method, max_iter=200)
    assert res2.converged, res2
    assert np.abs(res2.q).max() < 2.5


@pytest.mark.parametrize("method", METHODS)
def test_unreachable_target_reports_its_residual(method: str) -> None:
    robot = Robot.from_xml_string(PLANAR3)
    res = solve(robot, {"tip": [2.0, 0.0, 0.5]}, q0=[0.3, 0.2, 0.1], method=method, max_iter=100)
    assert not res.converged
    reach = 0.6
    assert res.position_error >= math.hypot(2.0, 0.5) - reach - 1e-9
    assert res.position_error < math.hypot(2.0, 0.5)  # it did move toward it
    assert np.isfinite(res.q).all() and robot.within_limits(res.q)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_target_or_start_is_refused(bad: float, arm6: Robot) -> None:
    with pytest.raises(InputError, match=r"position target contains (nan|inf) at index 2"):
        solve(arm6, {"tool": [0.1, 0.1, bad]})
    with pytest.raises(InputError, match=r"orientation target contains"):
        solve(arm6, {"tool": ([0.1, 0.1, 0.1], [1.0, bad, 0.0, 0.0])})
    with pytest.raises(InputError, match=r"q0 contains (nan|inf) at index 4 \(joint 'j5'\)"):
        solve(arm6, {"tool": [0.1, 0.1, 0.1]}, q0=[0, 0, 0, 0, bad, 0])


def test_bad_arguments_are_refused(arm6: Robot) -> None:
    with pytest.raises(
        InputError, match="unknown IK method 'newton'; methods: dls, pinv, nullspace"
    ):
        solve(arm6, {"tool": [0.1, 0.1, 0.1]}, method="newton")
    with pytest.raises(
        InputError, match="unknown option 'lambda' for method 'dls'; options: adaptive"
    ):
        solve(arm6, {"tool": [0.1, 0.1, 0.1]}, options={"lambda": 0.1})
    with pytest.raises(UnknownNameError, match=r"unknown frame 'hand'; frames: b1, b2"):
        solve(arm6, {"hand": [0.1, 0.1, 0.1]})
    with pytest.raises(InputError, match="no tasks given"):
        solve(arm6, [])
    with pytest.raises(InputError, match="pos_tol must be a finite number > 0"):
        solve(arm6, {"tool": [0.1, 0.1, 0.1]}, pos_tol=0.0)
    c = LinearEquality({"j2": 1.0}, 0.0)
    with pytest.raises(
        InputError,
        match="method 'dls' does not handle linear constraints; methods that do: optimize",
    ):
        solve(arm6, {"tool": [0.1, 0.1, 0.1]}, constraints=[c])


def test_result_is_a_frozen_value(arm6: Robot) -> None:
    res = solve(arm6, {"tool": [0.2, 0.1, 0.5]})
    assert isinstance(res, IKResult)
    with pytest.raises(AttributeError):
        res.converged = False  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        res.q[0] = 1.0


def test_pinv_handles_wide_square_and_tall_jacobians() -> None:
    from robot_ik.ik.pinv import pinv_step

    rng = np.random.default_rng(0)
    for m, n in [(3, 6), (6, 6), (9, 5)]:
        J = rng.normal(size=(m, n))
        v = rng.normal(size=m)
        np.testing.assert_allclose(pinv_step(J, v), np.linalg.pinv(J) @ v, atol=1e-10)


def test_adaptive_damping_is_off_far_from_singularities_and_bounds_the_step_near_them() -> None:
    rng = np.random.default_rng(1)
    J = rng.normal(size=(3, 5))
    v = rng.normal(size=3)
    np.testing.assert_allclose(dls_mod.dls_step(J, v), np.linalg.pinv(J) @ v, atol=1e-10)
    Js = J.copy()
    Js[2] = Js[0] * (1 + 1e-9)  # rank 2: singular
    dq = dls_mod.dls_step(Js, v)
    assert np.isfinite(dq).all()
    assert np.linalg.norm(dq) <= np.linalg.norm(v) / (2 * math.sqrt(1e-4)) + 1e-9
    # A fixed user λ is used as given.
    lam = 0.3
    expect = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(3), v)
    np.testing.assert_allclose(
        dls_mod.dls_step(J, v, damping=lam, adaptive=False), expect, atol=1e-12
    )


def test_null_space_term_leaves_the_end_effector_velocity_unchanged() -> None:
    rng = np.random.default_rng(2)
    J = rng.normal(size=(3, 7))
    v = rng.normal(size=3)
    z = rng.normal(size=7)
    dq = nullspace_step(J, v, z)
    dq0 = nullspace_step(J, v, np.zeros(7))
    Jp = np.linalg.pinv(J)
    np.testing.assert_allclose(dq0, Jp @ v, atol=1e-10)
    np.testing.assert_allclose(dq - dq0, (Jp @ J - np.eye(7)) @ z, atol=1e-10)
    np.testing.assert_allclose(J @ (dq - dq0), 0.0, atol=1e-10)  # J(J⁺J − I)z = 0


def _limit_load(robot: Robot, q: np.ndarray) -> float:
    mid = 0.5 * (robot.lower + robot.upper)
    half = 0.5 * (robot.upper - robot.lower)
    return float(np.max(np.abs((q - mid) / half)))


def test_null_space_bias_moves_joints_away_from_their_limits() -> None:
    robot = Robot.from_xml_string(REDUNDANT5)
    q0 = np.array([0.0, 1.4, -1.4, 1.4, -1.4])  # near the ±1.5 limits
    target = robot.frame_pose([0.1, 0.3, 0.2, 0.1, 0.0], "tip")[0]
    plain = solve(robot, {"tip": target}, q0=q0, method="nullspace", options={"gains": 0.0})
    biased = solve(
        robot, {"tip": target}, q0=q0, method="nullspace", options={"gains": 0.5}, max_iter=300
    )
    assert plain.converged and biased.converged
    assert _limit_load(robot, biased.q) < _limit_load(robot, plain.q) - 0.1
    # The bias to a user θ_c (natural pose) pulls toward it instead.
    natural = np.array([0.0, 0.5, 0.5, 0.5, 0.5])
    nat = solve(
        robot,
        {"tip": target},
        q0=q0,
        method="nullspace",
        options={"gains": 0.5, "center": natural},
        max_iter=300,
    )
    assert nat.converged
    assert np.linalg.norm(nat.q - natural) < np.linalg.norm(plain.q - natural)


def test_two_level_priority_keeps_the_primary_task_exact() -> None:
    robot = Robot.from_xml_string(REDUNDANT5)
    q0 = np.array([0.1, 0.3, 0.3, 0.3, 0.3])
    tip_goal = robot.frame_pose([0.2, 0.5, 0.4, -0.2, 0.1], "tip")[0]
    elbow_goal = np.array([0.3, 0.0, 0.1])  # not reachable together with the tip goal
    res = solve(
        robot,
        [PositionTask("tip", tip_goal)],
        secondary=[PositionTask("elbow", elbow_goal)],
        q0=q0,
        method="nullspace",
        max_iter=300,
    )
    assert res.converged
    assert res.position_error <= 1e-4
    elbow0 = np.linalg.norm(robot.frame_pose(q0, "elbow")[0] - elbow_goal)
    elbow = np.linalg.norm(robot.frame_pose(res.q, "elbow")[0] - elbow_goal)
    assert elbow < elbow0  # the secondary task improved where it could
    # The same two tasks weighted on one level give up the primary's exactness.
    flat = solve(robot, [PositionTask("tip", tip_goal), PositionTask("elbow", elbow_goal)], q0=q0)
    assert flat.position_error > 1e-3
    with pytest.raises(
        InputError, match="does not handle secondary tasks; methods that do: nullspace"
    ):
        solve(robot, [PositionTask("tip", tip_goal)], secondary=[PositionTask("elbow", elbow_goal)])


def test_priority_step_matches_the_textbook_formula() -> None:
    rng = np.random.default_rng(4)
    J1, J2 = rng.normal(size=(2, 6)), rng.normal(size=(3, 6))
    v1, v2 = rng.normal(size=2), rng.normal(size=3)
    P = np.eye(6) - np.linalg.pinv(J1) @ J1
    expect = np.linalg.pinv(J1) @ v1 + np.linalg.pinv(J2 @ P) @ (v2 - J2 @ np.linalg.pinv(J1) @ v1)
    np.testing.assert_allclose(priority_step(J1, v1, J2, v2, damping=0.0), expect, atol=1e-8)
    np.testing.assert_allclose(J1 @ priority_step(J1, v1, J2, v2, damping=0.0), v1, atol=1e-8)


def test_optimize_respects_couplings_and_inequalities(arm6: Robot) -> None:
    rng = np.random.default_rng(9)
    q0 = arm6.random_q(rng, margin=0.5)
    # A target reachable with j2 = j3 and j1 <= 0.2: made from such a configuration.
    qt = arm6.names_to_q({"j1": 0.1, "j2": 0.4, "j3": 0.4, "j4": -0.3, "j5": 0.2, "j6": 0.1})
    p = arm6.frame_pose(qt, "tool")[0]
    eq = LinearEquality({"j2": 1.0, "j3": -1.0}, 0.0)
    ineq = LinearInequality({"j1": 1.0}, 0.2)
    res = solve(arm6, {"tool": p}, q0=q0, method="optimize", constraints=[eq, ineq])
    assert res.converged, res
    assert eq.satisfied(arm6, res.q, tol=1e-6)
    assert ineq.satisfied(arm6, res.q, tol=1e-6)
    assert arm6.within_limits(res.q)
    # An inequality that excludes every solution: not converged, still feasible.
    block = LinearInequality({"j2": 1.0}, -2.5)
    res2 = solve(arm6, {"tool": p}, q0=q0, method="optimize", constraints=[block])
    assert block.satisfied(arm6, res2.q, tol=1e-6)


def test_qp_respects_velocity_limits_per_step(arm6: Robot) -> None:
    q0 = arm6.q_neutral + 0.3
    p = arm6.frame_pose(q0 + 0.5, "tool")[0]
    res = solve(
        arm6, {"tool": p}, q0=q0, method="qp", max_iter=1, options={"max_velocity": 0.2, "dt": 0.1}
    )
    assert np.abs(res.q - q0).max() <= 0.02 + 1e-9


def test_the_solver_object_and_the_method_run_take_the_same_iterates(arm6: Robot) -> None:
    """One loop: a prepared IKSolver, solve_problem and the method's own run agree."""
    from robot_ik.ik import IKSolver

    rng = np.random.default_rng(10)
    for task_kind in ("pose", "position"):
        for _ in range(5):
            q0 = arm6.random_q(rng)
            p, quat = _reachable_pose(arm6, "tool", rng, q0, 0.4)
            task = (
                PoseTask("tool", p, quat, omega=0.4, weight=1.3)
                if task_kind == "pose"
                else PositionTask("tool", p, weight=0.7)
            )
            problem = build_problem(arm6, [task], q0=q0)
            for name in ("dls", "pinv"):
                mod = dls_mod if name == "dls" else __import__("robot_ik.ik.pinv", fromlist=["x"])
                kw = {"max_iter": 50, "pos_tol": 1e-6, "rot_tol": 1e-6}
                a = IKSolver(arm6, [task], method=name, **kw).solve(q0)
                b = mod.run(problem, problem.q0, **kw)
                c = solve_problem(problem, method=name, **kw)
                assert a.iterations == b.iterations == c.iterations
                np.testing.assert_array_equal(a.q, c.q)
                np.testing.assert_allclose(a.q, b.q, atol=1e-9)
                assert a.converged == b.converged


def test_tracking_with_set_target_reuses_the_built_problem(arm6: Robot) -> None:
    """Regression: a cached problem must see the new goal after set_target."""
    rng = np.random.default_rng(12)
    task = PoseTask("tool", [0, 0, 0], [1, 0, 0, 0])
    q = arm6.random_q(rng, margin=0.5)
    for _ in range(5):
        p, quat = _reachable_pose(arm6, "tool", rng, q, 0.2)
        task.set_target(p, quat)
        res = solve(arm6, [task], q0=q)
        assert res.converged
        np.testing.assert_allclose(arm6.frame_pose(res.q, "tool")[0], p, atol=1e-4)
        q = res.q
    for _ in range(3):  # the mapping form reuses its tasks too
        p, _ = _reachable_pose(arm6, "tool", rng, q, 0.2)
        res = solve(arm6, {"tool": p}, q0=q)
        np.testing.assert_allclose(arm6.frame_pose(res.q, "tool")[0], p, atol=1e-4)
        q = res.q


@pytest.mark.parametrize("method", METHODS)
def test_a_prepared_solve_takes_the_iterates_of_solve_problem(method: str, arm6: Robot) -> None:
    """prepare_solve builds the method's step once; every later solve from a new start
    and for moved goals gives what solve_problem gives on the same problem."""
    rng = np.random.default_rng(5)
    task = PoseTask("tool", [0, 0, 0], [1, 0, 0, 0])
    q = arm6.random_q(rng, margin=0.5)
    problem = build_problem(arm6, [task], q0=q)
    kw = {"method": method, "pos_tol": 1e-5, "rot_tol": 1e-4, "max_iter": ITER.get(method, 40)}
    prepared = prepare_solve(problem, **kw)  # type: ignore[arg-type]
    for _ in range(4):
        p, quat = _reachable_pose(arm6, "tool", rng, q, 0.3)
        task.set_target(p, quat)
        problem.q0 = q
        fresh = solve_problem(problem, **kw)  # type: ignore[arg-type]
        again = prepared(q)
        np.testing.assert_array_equal(again.q, fresh.q)
        assert (again.iterations, again.converged) == (fresh.iterations, fresh.converged)
        q = again.q


def test_posture_task_pulls_toward_the_natural_pose(arm6: Robot) -> None:
    natural = arm6.names_to_q({"j2": 0.3, "j3": 0.6})
    res = solve(arm6, [PostureTask(natural, gains=1.0)], q0=arm6.q_neutral)
    np.testing.assert_allclose(res.q, natural, atol=1e-6)


def test_global_strategy_escapes_the_local_minima_of_one_start() -> None:
    robot = Robot.from_xml_string(ARM6)
    rng = np.random.default_rng(21)
    q0 = np.array([0.3, -0.3, 0.3, -0.3, 0.3, -0.3])
    single = restarted = 0
    for _ in range(12):
        qt = robot.random_q(rng)
        p, quat = robot.frame_pose(qt, "tool")
        a = solve(robot, {"tool": (p, quat)}, q0=q0)
        b = solve(robot, {"tool": (p, quat)}, q0=q0, time_budget=0.5, seed=1)
        single += a.converged
        restarted += b.converged
        assert robot.within_limits(b.q)
        if not a.converged and b.converged:
            assert b.restarts >= 1
    assert restarted == 12
    assert restarted > single


SLIDER = """
<mujoco model="slider">
  <compiler angle="radian"/>
  <worldbody>
    <body name="carriage">
      <joint name="rail" type="slide" axis="1 0 0" limited="true" range="-0.5 0.5"/>
      <geom type="box" size="0.05 0.05 0.05"/>
      <body name="arm" pos="0 0 0.05">
        <joint name="lift" type="slide" axis="0 0 1" limited="true" range="0 0.3"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.02"/>
        <body name="link" pos="0 0 0.2">
          <joint name="turn" type="hinge" axis="0 0 1" limited="true" range="-3 3"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
          <site name="tip" pos="0.2 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("method", METHODS)
def test_slide_joints(method: str) -> None:
    robot = Robot.from_xml_string(SLIDER)
    qt = robot.names_to_q({"rail": 0.3, "lift": 0.1, "turn": 1.0})
    p = robot.frame_pose(qt, "tip")[0]
    res = solve(robot, {"tip": p}, q0=np.zeros(3), method=method, max_iter=ITER.get(method, 100))
    assert res.converged, res
    assert robot.within_limits(res.q)


def test_ccd_moves_a_free_floating_base() -> None:
    robot = Robot.from_xml_string(FLOATING)
    q0 = robot.q_neutral
    goal = robot.frame_pose(q0, "hand")[0] + np.array([0.3, -0.2, 0.1])
    res = solve(robot, {"hand": goal}, q0=q0, method="ccd", max_iter=300)
    assert res.converged, res
    assert robot.within_limits(res.q)
    assert np.linalg.norm(res.q[3:7]) == pytest.approx(1.0)


def test_weights_trade_off_two_end_effectors() -> None:
    """Two frames that cannot both reach: the heavier task wins more of its goal."""
    robot = Robot.from_xml_string(REDUNDANT5)
    q0 = np.array([0.1, 0.3, 0.3, 0.3, 0.3])
    tip_goal = np.array([0.0, 0.0, 0.8])
    elbow_goal = np.array([0.3, 0.0, 0.2])

    def errors(w_tip: float) -> tuple[float, float]:
        tasks = [PositionTask("tip", tip_goal, weight=w_tip), PositionTask("elbow", elbow_goal)]
        res = solve(robot, tasks, q0=q0, max_iter=200)
        tip = np.linalg.norm(robot.frame_pose(res.q, "tip")[0] - tip_goal)
        elbow = np.linalg.norm(robot.frame_pose(res.q, "elbow")[0] - elbow_goal)
        return float(tip), float(elbow)

    tip_light, elbow_light = errors(0.3)
    tip_heavy, elbow_heavy = errors(3.0)
    assert tip_heavy < tip_light
    assert elbow_heavy > elbow_light


def test_top_level_names() -> None:
    assert robot_ik.solve is solve
    assert robot_ik.IKResult is IKResult


def _two_solves(problem, q0, *, method: str, max_iter: int, settle_tol: float, **kw):
    """The settle test as two solves: ``max_iter - 1`` iterations, then one more from
    their result; converged also when that one lowered the cost by at most
    ``settle_tol`` of it."""
    problem.q0 = q0
    first = solve_problem(problem, method=method, max_iter=max_iter - 1, **kw)
    if first.converged:
        return first.q, True
    problem.q0 = np.array(first.q)
    last = solve_problem(problem, method=method, max_iter=1, **kw)
    return last.q, bool(last.converged or first.cost - last.cost <= settle_tol * first.cost)


@pytest.mark.parametrize("method", ["dls", "pinv"])
@pytest.mark.parametrize("max_iter", [2, 3, 6])
def test_settle_step_matches_a_solve_and_one_more_iteration(
    method: str, max_iter: int, arm6: Robot
) -> None:
    """The folded settle step of the general loop gives the same pose and verdict as
    the two solves it replaces, on targets the arm can and cannot meet at once."""
    rng = np.random.default_rng(3)
    kw = {"pos_tol": 1e-4, "rot_tol": 1e-3}
    verdicts = set()
    for trial in range(12):
        q0 = arm6.random_q(rng)
        p, quat = _reachable_pose(arm6, "tool", rng, q0, 0.3)
        if trial % 2:
            p = p + rng.normal(scale=0.5 * trial / 10, size=3)  # more and more out of reach
        tasks = [
            PoseTask("tool", p, quat, omega=0.6, weight=1.0),
            PostureTask(arm6.q_neutral, gains=0.05, weight=1.0),
        ]
        problem = build_problem(arm6, tasks, q0=q0)
        q_ref, conv_ref = _two_solves(
            problem, q0, method=method, max_iter=max_iter, settle_tol=0.05, **kw
        )
        problem.q0 = q0
        got = solve_problem(
            problem, method=method, max_iter=max_iter, options={"settle_tol": 0.05}, **kw
        )
        np.testing.assert_allclose(got.q, q_ref, atol=1e-12)
        assert got.converged == conv_ref
        verdicts.add(conv_ref)
    assert verdicts == {True, False}  # both verdicts were exercised


def test_settle_step_counts_an_unreachable_optimum_as_converged() -> None:
    """An unreachable target: the solve stalls at its residual; with a settle step that
    stall is convergence (the relative cost decrease test), without it is not."""
    robot = Robot.from_xml_string(PLANAR3)
    problem = build_problem(robot, [PositionTask("tip", [2.0, 0.0, 0.5])], q0=[0.3, 0.2, 0.1])
    kw = {"method": "dls", "pos_tol": 1e-4, "rot_tol": 1e-3, "max_iter": 60}
    plain = solve_problem(problem, **kw)
    settled = solve_problem(problem, options={"settle_tol": 1e-3}, **kw)
    assert not plain.converged
    assert settled.converged
    assert settled.position_error >= math.hypot(2.0, 0.5) - 0.6 - 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_clamping_on_the_normal_equations_matches_clamping_on_the_jacobian(seed: int) -> None:
    """``clamp_normal`` on ``JᵀJ`` re-solves the same reduced problems as
    ``clamp_step`` on ``J``: the same clamped step, for DLS and pinv, on tall Jacobians
    whose step crosses several joints' limits."""
    from robot_ik.ik.loop import clamp_normal, clamp_step
    from robot_ik.ik.pinv import pinv_normal, pinv_step

    rng = np.random.default_rng(seed)
    J = rng.normal(size=(40, 12))
    v = rng.normal(size=40)
    dls_v = dls_mod.DLSRule().solve
    for solve_v, normal in (
        (dls_v, lambda A, b: dls_mod.dls_normal(A, b, 0.0, True, 1e-4, 1e-4)),
        (pinv_step, pinv_normal),
    ):
        dq = solve_v(J, v)
        lo = -np.abs(dq) * rng.uniform(0.2, 1.5, 12)  # some joints' room is too small
        hi = np.abs(dq) * rng.uniform(0.2, 1.5, 12)
        assert ((dq < lo) | (dq > hi)).sum() >= 2
        want = clamp_step(J, v, dq, lo, hi, solve_v)
        got = clamp_normal(J.T @ J, J.T @ v, dq, lo, hi, normal)
        np.testing.assert_allclose(got, want, atol=1e-10)
        assert np.all(got >= lo) and np.all(got <= hi)


def test_a_handed_over_result_equals_the_constructed_one_and_is_read_only() -> None:
    """``IKResult.handed_over`` keeps a loop's own array (made read-only) and copies one
    that is a view of something else, and equals the result built field by field."""
    own = np.array([0.1, -0.2, 0.3])
    got = IKResult.handed_over(own, True, 1e-4, 2e-3, 3, "dls", 0.5)
    built = IKResult(np.array([0.1, -0.2, 0.3]), True, 1e-4, 2e-3, 3, "dls", 0, 0.5)
    for name in ("converged", "position_error", "orientation_error", "iterations", "method"):
        assert getattr(got, name) == getattr(built, name), name
    assert (got.restarts, got.cost) == (built.restarts, built.cost)
    np.testing.assert_array_equal(got.q, built.q)
    assert got.q is own and not own.flags.writeable
    with pytest.raises(ValueError):
        got.q[0] = 1.0
    base = np.zeros(6)
    view = IKResult.handed_over(base[:3], False, 0.0, 0.0, 0, "dls", 0.0)
    base[0] = 7.0  # the caller's buffer changes; the result does not
    assert view.q[0] == 0.0 and not view.q.flags.writeable


def test_a_solve_keeps_its_start_rows_when_asked(arm6: Robot) -> None:
    """keep_start_rows: a solve that steps leaves its start and the rows there (what a
    re-solve from the same start reuses); one that ends at its start keeps nothing."""
    rng = np.random.default_rng(9)
    q0 = arm6.random_q(rng, margin=0.5)
    p, quat = _reachable_pose(arm6, "tool", rng, q0, 0.3)
    problem = build_problem(arm6, [PoseTask("tool", p, quat)], q0=q0)
    kept_q, kept_e, kept_J = problem.keep_start_rows()
    assert np.isnan(kept_q).all()
    res = solve_problem(problem, pos_tol=1e-6, rot_tol=1e-5)
    assert res.iterations > 0
    e, J = problem.evaluate(q0)
    np.testing.assert_array_equal(kept_q, q0)
    np.testing.assert_array_equal(kept_e, e)
    np.testing.assert_array_equal(kept_J, J)
    problem.q0 = res.q  # converged there: no step, nothing new kept
    kept_q[:] = -1.0
    assert solve_problem(problem, pos_tol=1e-3, rot_tol=1e-2).iterations == 0
    assert (kept_q == -1.0).all()
