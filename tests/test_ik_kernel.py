"""The compiled step of the Jacobian methods (robot_ik.ik.kernel) against the same rules
in Python: the DLS and pinv rules (robot_ik.ik.dls, robot_ik.ik.pinv) and the joint
clamping (loop.clamp_normal on JᵀJ, loop.clamp_step on J)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from numba.core import types
from test_ik_loop import ARM7, BRANCHED

from robot_ik import Robot
from robot_ik.ik import IKSolver, PoseTask, PositionTask, build_problem, dls, kernel, pinv, solve
from robot_ik.ik.dls import DLSRule
from robot_ik.ik.loop import LinearRule, clamp_normal, clamp_step
from robot_ik.ik.pinv import PinvRule

RULES: list[tuple[str, LinearRule]] = [
    ("dls adaptive", DLSRule()),
    ("dls damped", DLSRule(damping=1e-3)),
    ("dls fixed", DLSRule(damping=1e-2, adaptive=False)),
    ("dls wide region", DLSRule(epsilon=0.5, lambda_max=0.1)),
    ("pinv", PinvRule()),
]


def python_step(
    J: np.ndarray,
    e: np.ndarray,
    theta: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    rule: LinearRule,
    rank: int,
) -> np.ndarray:
    """The clamped step in Python: the rule on ``JᵀJ`` (tall) or ``J``, then clamping."""
    m, n = J.shape
    v = -e
    if m > n:
        A, b = J.T @ J, J.T @ v
        x = rule.normal(A, b, deficient=rank < n)
        dq = np.zeros(n) if x is None else x
    else:
        dq = rule.solve(J, v)
    if np.all(theta + dq >= lower) and np.all(theta + dq <= upper):
        return dq
    lo, hi = lower - theta, upper - theta
    if m > n:
        return clamp_normal(
            A, b, dq, lo, hi, lambda A_, b_: rule.normal(A_, b_, deficient=rank < A_.shape[0])
        )
    return clamp_step(J, v, dq, lo, hi, rule.solve)


def compiled_step(
    J: np.ndarray,
    e: np.ndarray,
    theta: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    rule: LinearRule,
    rank: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's unbounded step and next iterate for the same problem (all active)."""
    n = J.shape[1]
    code, damping, adaptive, eps2, lambda_max = rule.kernel_params()
    state = np.zeros(kernel.PARAMS + 3 * n)
    state[: kernel.PARAMS] = [code, damping, adaptive, eps2, lambda_max, rank, 1.0, 1.0]
    state[kernel.PARAMS : kernel.PARAMS + n] = lower
    state[kernel.PARAMS + n : kernel.PARAMS + 2 * n] = upper
    index = np.stack([np.arange(n), np.arange(n)]).astype(np.int64)
    out = theta.copy()
    assert kernel.advance(J, e, theta, index, state, math.inf, out)
    return state[kernel.PARAMS + 2 * n :].copy(), out


# (rule, m, n, rank bound); pinv is left out on a singular JᵀJ (the 9 × 7 with rank 6):
# any solution plus a null-space motion solves it, LU picks one by rounding.
CASES = [
    (name, rule, m, n, rank)
    for name, rule in RULES
    for m, n, rank in [(9, 6, 6), (9, 7, 6), (40, 12, 40), (3, 7, 3)]
    if not (name == "pinv" and rank < n)
]


@pytest.mark.parametrize(
    ("name", "rule", "m", "n", "rank"), CASES, ids=[f"{c[0]}-{c[2]}x{c[3]}" for c in CASES]
)
def test_compiled_step_equals_the_python_rules(
    name: str, rule: LinearRule, m: int, n: int, rank: int
) -> None:
    """Tall (with and without a rank bound below ``n``) and wide Jacobians, near-singular
    ones among them, with limits that some steps cross: the same clamped step and the
    same clipped iterate."""
    rng = np.random.default_rng(m * 100 + n)
    crossed = 0
    for trial in range(40):
        J = rng.normal(size=(m, n))
        if rank < n:  # a rank bound that holds: the last column repeats the first
            J[:, -1] = J[:, 0]
        if trial % 5 == 0:  # near singular: two columns almost equal
            J[:, 1] = J[:, 2] + 1e-7 * rng.normal(size=m)
        e = rng.normal(size=m) * 0.3
        theta = rng.uniform(-1.0, 1.0, n)
        lower = theta - rng.uniform(0.0, 0.5, n)
        upper = theta + rng.uniform(0.0, 0.5, n)
        want = python_step(J, e, theta, lower, upper, rule, rank)
        got, nxt = compiled_step(J, e, theta, lower, upper, rule, rank)
        scale = max(1.0, float(np.abs(want).max()))
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7 * scale)
        np.testing.assert_allclose(nxt, np.clip(theta + want, lower, upper), atol=1e-7 * scale)
        crossed += bool(np.any(theta + want <= lower) or np.any(theta + want >= upper))
    assert crossed >= 5  # the clamping was exercised


@pytest.mark.parametrize("method", [dls, pinv])
def test_the_step_of_a_problem_on_some_dofs_equals_the_python_rules(method: object) -> None:
    """A frame that only some dofs move (the kernel gathers the active columns of the
    full-width J): the solver's step, called and as the loop's advance, is the Python
    rules' step on the active columns, and the advance moves only the active joints."""
    robot = Robot.from_xml_string(BRANCHED)
    rng = np.random.default_rng(6)
    for _ in range(10):
        q = robot.random_q(rng)
        p, quat = robot.frame_pose(robot.random_q(rng), "hand")
        problem = build_problem(robot, [PoseTask("hand", p, quat)], q0=q)
        assert not problem.all_active
        step = method.make_step(problem)  # type: ignore[attr-defined]
        problem.evaluate_errors(q)
        problem.evaluate_jacobian()
        stack = problem.primary
        theta = q[problem.active_dofs]
        want = python_step(
            stack.Ja, stack.e, theta, problem.lower, problem.upper, step.rule, stack.rank
        )
        np.testing.assert_allclose(step(stack.Ja, stack.e, q), want, rtol=1e-6, atol=1e-9)
        nxt = step.advance(q, math.inf)
        moved = np.flatnonzero(nxt != q)
        assert set(moved.tolist()) <= set(problem.active_dofs.tolist())
        np.testing.assert_allclose(
            nxt[problem.active_dofs], np.clip(theta + want, problem.lower, problem.upper),
            atol=1e-9,
        )  # fmt: skip


def test_a_non_finite_error_gives_no_step() -> None:
    """NaN in the error: the kernel says the step is not finite (the loop then stops)."""
    J = np.eye(3)
    e = np.array([0.1, math.nan, 0.0])
    state = np.zeros(kernel.PARAMS + 9)
    state[kernel.P_ALL_ACTIVE] = 1.0
    state[kernel.PARAMS : kernel.PARAMS + 3] = -1.0
    state[kernel.PARAMS + 3 : kernel.PARAMS + 6] = 1.0
    index = np.stack([np.arange(3), np.arange(3)]).astype(np.int64)
    assert not kernel.advance(J, e, np.zeros(3), index, state, 0.5, np.zeros(3))


def test_the_step_bound_and_the_limits_hold() -> None:
    """A large step is scaled to ``max_step`` before the integration, whose result is
    clipped into the limits."""
    J = np.eye(2)
    e = np.array([-3.0, -4.0])  # the step (3, 4), ‖·‖ = 5
    state = np.zeros(kernel.PARAMS + 6)
    state[kernel.P_ALL_ACTIVE] = 1.0
    state[kernel.P_RANK] = 2.0
    state[kernel.PARAMS : kernel.PARAMS + 2] = -10.0
    state[kernel.PARAMS + 2 : kernel.PARAMS + 4] = [10.0, 0.1]
    index = np.stack([np.arange(2), np.arange(2)]).astype(np.int64)
    out = np.zeros(2)
    assert kernel.advance(J, e, np.zeros(2), index, state, 0.5, out)
    np.testing.assert_allclose(state[kernel.PARAMS + 4 :], [0.3, 0.4], rtol=1e-12)
    np.testing.assert_allclose(out, [0.3, 0.1], rtol=1e-12)


def _array_layouts(dispatcher: object) -> set[tuple[str, str]]:
    """The (dtype, layout) of every array argument the dispatcher was compiled for."""
    found = set()
    for sig in dispatcher.signatures:  # type: ignore[attr-defined]
        for t in sig:
            if isinstance(t, types.Array):
                found.add((str(t.dtype), t.layout))
    return found


def test_the_kernels_run_on_c_contiguous_float64_arrays_only() -> None:
    """Every buffer the package hands the kernels is float64 (int64 indices) and
    C-contiguous, so the compiled code on disk is all that ever runs: a strided view
    would compile another version in the middle of a tracking loop."""
    arm = Robot.from_xml_string(ARM7, name="arm7")
    rng = np.random.default_rng(2)
    q = arm.random_q(rng)
    p, quat = arm.frame_pose(arm.random_q(rng), "tool")
    solver = IKSolver(arm, {"tool": (p, quat)}, pos_tol=1e-6, rot_tol=1e-6)
    solver.set_targets({"tool": (p, quat)})
    assert solver.solve(q).iterations > 0
    solve(arm, [PoseTask("tool", p, quat, omega=0.3)], q0=q, method="pinv")
    solve(arm, [PositionTask("tool", p)], q0=q)  # wide: 3 rows, 7 dofs
    for f in (kernel.advance, kernel.pose_axes_error, kernel.pose_axes_jacobian):
        layouts = _array_layouts(f)
        assert layouts, f
        assert all(layout == "C" for _, layout in layouts), (f, layouts)
        assert {dtype for dtype, _ in layouts} <= {"float64", "int64"}, (f, layouts)


@pytest.mark.parametrize("name", ["g1", "toddlerbot", "so101"])
def test_point_jacobians_equal_mujocos_mj_jac(name: str) -> None:
    """One compiled call for many points gives mj_jac's Jacobian of each (every body,
    points off their origins, a random pose)."""
    robot = Robot.load(name)
    m, d = robot.model, robot.data
    rng = np.random.default_rng(7)
    robot.set_q(
        robot.clip_to_limits(robot.integrate(robot.q_neutral, rng.uniform(-1, 1, robot.nv)))
    )
    bodies = np.arange(m.nbody, dtype=np.int64)
    points = d.xpos + rng.normal(0.0, 0.1, (m.nbody, 3))
    out = np.full((m.nbody, 3, robot.nv), np.nan)
    rootid = np.asarray(m.body_rootid, dtype=np.int64)
    kernel.point_jacobians(d.cdof, d.subtree_com, rootid, robot.dof_chains, bodies, points, out)
    ref = np.zeros((3, robot.nv))
    for b in range(m.nbody):
        mujoco.mj_jac(m, d, ref, None, points[b], b)
        np.testing.assert_allclose(out[b], ref, rtol=0, atol=1e-12, err_msg=f"body {b}")
