"""Build an IK problem: the stacked tasks, constraints, limits and start, ready to solve.

:func:`build_problem` validates everything once (frames, targets, ``q0``) and returns an
:class:`IKProblem` that a user can inspect (``evaluate``, ``cost``, ``active_dofs``) and
that every solver method works on. Solving is separate (:mod:`robot_ik.ik.solve`).

The stacked error of the primary tasks is ``e = [e_1; e_2; ...]`` with Jacobian
``J = [J_1; J_2; ...]`` restricted to the *active* dofs, the dofs that move a task's
frame (or that a posture task weighs); the other dofs keep their start value.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import partial
from itertools import pairwise

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
from robot_ik.ik.constraints import LinearConstraint
from robot_ik.ik.tasks import PoseTask, PositionTask, Task
from robot_ik.robot import Robot

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int_]

TasksLike = Sequence[Task] | Mapping[str, object] | Task

__all__ = [
    "IKProblem",
    "TaskStack",
    "TasksLike",
    "active_index",
    "build_problem",
    "is_pose_goal",
    "tasks_from",
]


def is_pose_goal(goal: object) -> bool:
    """Whether a mapping's goal is ``(position (3,), quaternion (4,))`` (else a position)."""
    return (
        isinstance(goal, tuple | list)
        and len(goal) == 2
        and _size(goal[0]) == 3
        and _size(goal[1]) == 4
    )


def _size(x: object) -> int:
    return x.size if type(x) is np.ndarray else int(np.size(x))  # type: ignore[arg-type]


def tasks_from(tasks: TasksLike) -> tuple[Task, ...]:
    """Normalize ``tasks``: a task, a list of tasks, or ``{frame: position}`` /
    ``{frame: (position, quaternion_wxyz)}``.

    Raises:
        InputError: for anything else, or an empty list.
    """
    if isinstance(tasks, Task):
        return (tasks,)
    if isinstance(tasks, Mapping):
        out: list[Task] = []
        for frame, goal in tasks.items():
            if is_pose_goal(goal):
                out.append(PoseTask(str(frame), goal[0], goal[1]))  # type: ignore[index]
            else:
                out.append(PositionTask(str(frame), goal))  # type: ignore[arg-type]
        tasks = out
    seq = tuple(tasks)
    if not seq:
        raise InputError("no tasks given; give a list of tasks or {frame: position}")
    for t in seq:
        if not isinstance(t, Task):
            raise InputError(
                f"{t!r} is not a task; give Task objects, {{frame: position}} or "
                "{frame: (position, quaternion_wxyz)}"
            )
    return seq


class TaskStack:
    """The stacked error ``e = [e_1; e_2; ...]`` (m,) and Jacobian ``J = [J_1; J_2; ...]``
    (m, nv) of a list of tasks, in buffers owned here; each task writes its rows.

    Attributes:
        tasks: the tasks, in row order.
        e: stacked weighted error (m,).
        J: stacked weighted Jacobian, full width (m, nv).
        Ja: its active columns (m, na): ``J`` itself when every dof is active.
        rank: an upper bound on the rank of ``J``.
    """

    def __init__(self, robot: Robot, tasks: tuple[Task, ...], active: IntArray) -> None:
        for t in tasks:
            t.bind(robot)  # validates frames / sizes
        dims = [t.dim for t in tasks]
        m = sum(dims)
        self.robot = robot
        self.tasks = tasks
        #: An upper bound on the rank of ``J`` (the tasks' :attr:`~Task.rank` summed).
        self.rank = sum(t.rank for t in tasks)
        self.e = np.zeros(m)
        self.J = np.zeros((m, robot.nv))
        self.all_active = len(active) == robot.nv
        self.active = active
        # The active columns: all of J, a view of a contiguous range, or a gathered copy.
        cols = active_index(active)
        self._gather = not self.all_active and not isinstance(cols, slice)
        if self.all_active:
            self.Ja = self.J
        elif isinstance(cols, slice):
            self.Ja = self.J[:, cols]
        else:
            self.Ja = np.zeros((m, len(active)))
        rows = np.cumsum([0, *dims]).tolist()
        spans = list(pairwise(rows))
        self._errors = [
            t.error_writer(robot, self.e[a:b]) for t, (a, b) in zip(tasks, spans, strict=True)
        ]
        self._jacobians = [
            t.jacobian_writer(robot, self.J[a:b]) for t, (a, b) in zip(tasks, spans, strict=True)
        ]
        #: Fill the error rows from the current kinematics; returns the largest position
        #: error [m] and orientation error [rad] over the tasks.
        self.write_errors: Callable[[], tuple[float, float]] = (
            self._errors[0] if len(tasks) == 1 else self._write_all_errors
        )
        #: Every task's Jacobian rows (after :attr:`write_errors` and ``mj_comPos``),
        #: and their active columns.
        self.write_jacobians: Callable[[], None] = (
            self._jacobians[0]
            if len(tasks) == 1 and not self._gather
            else self._write_all_jacobians
        )

    def _write_all_errors(self) -> tuple[float, float]:
        pe = re = 0.0
        for write in self._errors:
            p, r = write()
            if p > pe:
                pe = p
            if r > re:
                re = r
        return pe, re

    def _write_all_jacobians(self) -> None:
        for write in self._jacobians:
            write()
        if self._gather:
            self.J.take(self.active, axis=1, out=self.Ja)


class IKProblem:
    """A built IK problem. Make one with :func:`build_problem`.

    Attributes:
        robot: the robot.
        tasks: primary tasks (weighted, stacked).
        secondary: tasks solved in the null space of the primary ones (``nullspace``).
        constraints: linear equalities / inequalities over the scalar joints.
        q0: start configuration (nq,), clipped into the limits.
        active_dofs: dof indices the solvers move (sorted).
        lower, upper: limits of the active dofs (−inf/+inf where unlimited) [rad or m].
        limited: whether each active dof has a finite limit.
        scalar: whether every joint is a hinge or slide (then ``q`` and ``dq`` coincide).
        primary: the stacked primary tasks (:class:`TaskStack`).
        secondary_stack: the stacked secondary tasks, or ``None``.
        seed_tables: sampled configurations of the global strategy per frame set
            (:mod:`robot_ik.ik.restarts`), built on first use and kept with the problem.
    """

    def __init__(
        self,
        robot: Robot,
        tasks: tuple[Task, ...],
        *,
        q0: FloatArray,
        secondary: tuple[Task, ...] = (),
        constraints: tuple[LinearConstraint, ...] = (),
    ) -> None:
        self.robot = robot
        self.tasks = tasks
        self.secondary = secondary
        self.constraints = constraints
        self.q0 = q0
        self.active_dofs: IntArray = _active_dofs(robot, tasks + secondary, constraints)
        self.na = len(self.active_dofs)
        self.all_active = self.na == robot.nv
        self.scalar = robot.nq == robot.nv and all(
            jt.type in ("hinge", "slide") for jt in robot.joints
        )
        self.lower = robot.dof_lower[self.active_dofs].copy()
        self.upper = robot.dof_upper[self.active_dofs].copy()
        self.limited = np.isfinite(self.lower) | np.isfinite(self.upper)
        self.primary = TaskStack(robot, tasks, self.active_dofs)
        self.secondary_stack = TaskStack(robot, secondary, self.active_dofs) if secondary else None
        self.frame_tasks = any(t.frame is not None for t in tasks)
        self.seed_tables: dict[tuple[str, ...], tuple[FloatArray, FloatArray, FloatArray]] = {}
        #: ``(q, e, J)`` buffers that the loop fills with the start of each solve that
        #: takes a step (the start, the error and the full Jacobian there), or ``None``
        #: (:meth:`keep_start_rows`).
        self.start_rows: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._dq_full = np.zeros(robot.nv)
        self._theta_full = np.zeros(robot.nv)
        self._index = active_index(self.active_dofs)  # a slice where the dofs are a range
        self._qindex: list[int] = self.active_dofs.tolist()  # scalar robots: qpos = dof
        self._lo: list[float] = self.lower.tolist()
        self._hi: list[float] = self.upper.tolist()
        kinematics = partial(mujoco.mj_kinematics, robot.model, robot.data)
        com = partial(mujoco.mj_comPos, robot.model, robot.data)
        qpos, write_errors, write_jacobians = (
            robot.data.qpos,
            self.primary.write_errors,
            self.primary.write_jacobians,
        )

        def errors_at(q: FloatArray) -> tuple[float, float]:
            qpos[:] = q
            kinematics()
            return write_errors()

        def jacobian() -> None:
            com()
            write_jacobians()

        #: :meth:`evaluate_errors` and :meth:`evaluate_jacobian` as closures over the
        #: buffers (what the solvers' loop calls).
        self.errors_at: Callable[[FloatArray], tuple[float, float]] = errors_at
        self.jacobian_here: Callable[[], None] = jacobian

    def keep_start_rows(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Have every later solve keep its start ``q`` (nq,), the primary error (m,) and
        the full Jacobian (m, nv) there in :attr:`start_rows` (a caller that solves
        again from the same start reuses them instead of evaluating them twice); returns
        the buffers. A solve that ends at its start keeps nothing (``q`` stays the last
        one kept)."""
        if self.start_rows is None:
            self.start_rows = (
                np.full(self.robot.nq, np.nan),
                np.zeros_like(self.primary.e),
                np.zeros_like(self.primary.J),
            )
        return self.start_rows

    # ------------------------------------------------------------ inspection
    @property
    def dim(self) -> int:
        """Rows of the stacked primary error."""
        return int(self.primary.e.shape[0])

    def evaluate(self, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Stacked primary error (m,) and Jacobian (m, nv) at ``q`` (copies)."""
        self.evaluate_errors(self.robot.check_q(q))
        self.evaluate_jacobian()
        return self.primary.e.copy(), self.primary.J.copy()

    def cost(self, q: ArrayLike) -> float:
        """``‖e(q)‖²`` of the primary tasks."""
        e, _ = self.evaluate(q)
        return float(e @ e)

    def errors(self, q: ArrayLike) -> tuple[float, float]:
        """Largest position error [m] and orientation error [rad] over the tasks at ``q``."""
        return self.evaluate_errors(self.robot.check_q(q))

    def within_limits(self, q: ArrayLike, *, tol: float = 1e-9) -> bool:
        """Whether ``q`` is inside the joint limits."""
        return self.robot.within_limits(q, tol=tol)

    def __repr__(self) -> str:
        names = ", ".join(
            type(t).__name__ + (f"({t.frame})" if t.frame else "") for t in self.tasks
        )
        return (
            f"IKProblem(robot={self.robot.name!r}, tasks=[{names}], rows={self.dim}, "
            f"active_dofs={self.active_dofs.tolist()}, constraints={len(self.constraints)})"
        )

    # ------------------------------------------------- the solvers' operations
    def evaluate_errors(self, q: FloatArray) -> tuple[float, float]:
        """Kinematics at a validated ``q`` (nq,) and the primary error rows
        (``primary.e``); returns the largest position [m] and orientation [rad] error."""
        return self.errors_at(q)

    def evaluate_jacobian(self) -> None:
        """The primary Jacobian (``primary.J``, ``primary.Ja``) at the ``q`` of the last
        :meth:`evaluate_errors`."""
        self.jacobian_here()

    def evaluate_secondary(self) -> None:
        """The secondary stack's error and Jacobian at the ``q`` of the last
        :meth:`evaluate_jacobian` (nothing without secondary tasks)."""
        if self.secondary_stack is not None:
            self.secondary_stack.write_errors()
            self.secondary_stack.write_jacobians()

    def integrate(self, q: FloatArray, dq: FloatArray) -> FloatArray:
        """``clip(q ⊕ dq)`` (a new array) for a step ``dq`` over the active dofs."""
        if not self.scalar:
            out = q.copy()
            full = self._dq_full
            full[:] = 0.0
            full[self.active_dofs] = dq
            mujoco.mj_integratePos(self.robot.model, out, full, 1.0)
        else:  # plain Python on a handful of floats: cheaper than four numpy calls
            ql: list[float] = q.tolist()
            for i, d, lo, hi in zip(self._qindex, dq.tolist(), self._lo, self._hi, strict=True):
                y = ql[i] + d
                ql[i] = lo if y < lo else (hi if y > hi else y)
            return np.array(ql)
        np.maximum(out, self.robot.lower, out=out)
        np.minimum(out, self.robot.upper, out=out)
        return out

    def active_values(self, q: FloatArray) -> FloatArray:
        """Values of the active dofs at ``q`` (scalar joints; 0 for the rotational dofs
        of ball and free joints) [rad or m]."""
        if self.scalar:
            return q[self._index].copy()
        r = self.robot
        pos = self._theta_full
        pos[:] = 0.0
        pos[r.scalar_dofs] = q[r.scalar_qpos]
        return pos[self.active_dofs]


def active_index(dofs: IntArray) -> slice | IntArray:
    """``slice(a, b)`` when the sorted indices ``dofs`` are the range ``a..b-1`` (a view
    then indexes them, no gather), else ``dofs`` itself."""
    a = int(dofs[0]) if len(dofs) else 0
    if dofs.tolist() == list(range(a, a + len(dofs))):
        return slice(a, a + len(dofs))
    return dofs


def _active_dofs(
    robot: Robot, tasks: tuple[Task, ...], constraints: tuple[LinearConstraint, ...]
) -> IntArray:
    """The dofs that move a task or a constraint (sorted), or raise if there are none."""
    dofs: set[int] = set()
    for t in tasks:
        dofs |= t.dofs(robot)
    for c in constraints:
        dofs |= {int(i) for i in np.flatnonzero(c.vector(robot))}
    if not dofs:
        raise InputError(
            f"no joint of robot {robot.name!r} moves the task frames "
            f"{[t.frame for t in tasks]}; nothing to solve"
        )
    return np.array(sorted(dofs), dtype=int)


def build_problem(
    robot: Robot,
    tasks: TasksLike,
    *,
    q0: ArrayLike | None = None,
    secondary: TasksLike | None = None,
    constraints: Sequence[LinearConstraint] = (),
) -> IKProblem:
    """Validate and assemble an IK problem.

    Args:
        robot: the robot.
        tasks: task objects, or ``{frame: position}`` / ``{frame: (position, quat_wxyz)}``.
        q0: start configuration (nq,); default the robot's ``q_neutral``. Clipped into the
            joint limits.
        secondary: tasks for the second priority level (``nullspace`` method).
        constraints: :class:`~robot_ik.ik.constraints.LinearConstraint` objects.

    Raises:
        InputError: bad tasks, targets or ``q0``.
        UnknownNameError: a task names a frame the robot does not have (lists frames).
    """
    ts = tasks_from(tasks)
    sec = tasks_from(secondary) if secondary else ()
    q = robot.q_neutral if q0 is None else robot.clip_to_limits(robot.check_q(q0, name="q0"))
    cons = tuple(constraints)
    for c in cons:
        if not isinstance(c, LinearConstraint):
            raise InputError(f"{c!r} is not a LinearConstraint; use LinearEquality/Inequality")
    return IKProblem(robot, ts, q0=q, secondary=sec, constraints=cons)
