"""One entry point for every IK method, and the global strategy.

:class:`IKSolver` is the object for a hot loop: built once from ``(robot, tasks, method
settings)``, it owns the problem and its buffers; ``set_targets`` moves the goals and
``solve(q0)`` runs the chosen local method from ``q0`` and returns a frozen
:class:`~robot_ik.ik.result.IKResult`. ``solve(robot, tasks, *, q0=None, method="dls",
...)`` is the one-shot convenience on top of it: it keeps the solvers it builds in the
robot's ``solver_cache``, so a loop that calls it with the same frames (a mapping) or the
same task objects pays the build once.

With a ``time_budget`` a solve that does not converge restarts from diverse seeds
(:mod:`robot_ik.ik.restarts`) until the tolerances are met or the budget is spent:

1. the start ``q0`` itself;
2. the nearest entries of a table of sampled configurations, by the distance between
   their frame poses and the goal (built once per robot and frame set);
3. uniformly random configurations inside the limits (seeded: reproducible),

switching method on alternate restarts (``restart_methods``). The best iterate over every
attempt is returned. Local optimization finds minima that depend on the start; this is the
remedy.

Threads: a solver, like its robot, is used by one thread at a time; two threads solve
concurrently on two robots (``Robot.copy``), each with its own solvers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from operator import le
from types import MappingProxyType, ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
from robot_ik.ik import ccd, dls, kernel, nullspace, optimize, pinv, qp
from robot_ik.ik.constraints import LinearConstraint
from robot_ik.ik.loop import MAX_STEP, LocalOutcome, Loop
from robot_ik.ik.problem import IKProblem, TasksLike, build_problem, is_pose_goal, tasks_from
from robot_ik.ik.restarts import restart
from robot_ik.ik.result import IKResult
from robot_ik.ik.tasks import PoseTask, Task
from robot_ik.robot import Robot

FloatArray = NDArray[np.float64]
Local = Callable[..., LocalOutcome]

_F64 = np.dtype(np.float64)

#: The methods by name.
METHOD_MODULES: Mapping[str, ModuleType] = MappingProxyType(
    {"dls": dls, "pinv": pinv, "nullspace": nullspace, "ccd": ccd, "optimize": optimize, "qp": qp}
)
METHODS = tuple(METHOD_MODULES)
_CONSTRAINED = ("optimize",)
_PRIORITY = ("nullspace",)
# Solvers kept per robot by ``solve``; the oldest is dropped beyond this many.
SOLVER_CACHE_SIZE = 32

__all__ = [
    "METHODS",
    "METHOD_MODULES",
    "IKSolver",
    "SolveSettings",
    "method_module",
    "method_options",
    "prepare_solve",
    "solve",
    "solve_problem",
]


def method_module(name: str) -> ModuleType:
    """The module of the method ``name``.

    Raises:
        InputError: an unknown method (lists the methods).
    """
    mod = METHOD_MODULES.get(name)
    if mod is None:
        raise InputError(f"unknown IK method {name!r}; methods: {', '.join(METHODS)}")
    return mod


def method_options(name: str) -> frozenset[str]:
    """The names of the ``options`` a method takes (:func:`solve`).

    Raises:
        InputError: an unknown method (lists the methods).
    """
    return frozenset(method_module(name).OPTIONS)


def _positive(x: float, what: str) -> float:
    fx = float(x)
    if not (math.isfinite(fx) and fx > 0.0):
        raise InputError(f"{what} must be a finite number > 0, got {x!r}")
    return fx


@dataclass(frozen=True)
class SolveSettings:
    """How a problem is solved, validated once (see :func:`solve` for the meanings).

    Raises:
        InputError: an unknown method or option, a tolerance or budget that is not a
            finite number > 0, ``max_iter < 1`` or ``max_restarts < 0``.
    """

    method: str = "dls"
    pos_tol: float = 1e-4
    rot_tol: float = 1e-3
    max_iter: int = 100
    time_budget: float | None = None
    max_restarts: int | None = None
    restart_methods: tuple[str, ...] | None = None
    seed: int = 0
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        mod = method_module(self.method)
        for k in self.options:
            if k not in mod.OPTIONS:
                raise InputError(
                    f"unknown option {k!r} for method {self.method!r}; options: "
                    f"{', '.join(sorted(mod.OPTIONS)) or '(none)'}"
                )
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))
        object.__setattr__(self, "pos_tol", _positive(self.pos_tol, "pos_tol"))
        object.__setattr__(self, "rot_tol", _positive(self.rot_tol, "rot_tol"))
        if int(self.max_iter) < 1:
            raise InputError(f"max_iter must be >= 1, got {self.max_iter!r}")
        object.__setattr__(self, "max_iter", int(self.max_iter))
        if self.time_budget is not None:
            object.__setattr__(self, "time_budget", _positive(self.time_budget, "time_budget"))
        if self.max_restarts is not None and int(self.max_restarts) < 0:
            raise InputError(f"max_restarts must be >= 0, got {self.max_restarts!r}")
        if self.restart_methods is not None:
            object.__setattr__(self, "restart_methods", tuple(self.restart_methods))
            for m in self.restart_methods:
                method_module(m)

    def check(self, problem: IKProblem) -> None:
        """Refuse a method that cannot handle the problem's constraints or levels."""
        if problem.constraints and self.method not in _CONSTRAINED:
            raise InputError(
                f"method {self.method!r} does not handle linear constraints; methods that "
                f"do: {', '.join(_CONSTRAINED)}"
            )
        if problem.secondary and self.method not in _PRIORITY:
            raise InputError(
                f"method {self.method!r} does not handle secondary tasks; methods that do: "
                f"{', '.join(_PRIORITY)}"
            )


def _local_method(problem: IKProblem, settings: SolveSettings) -> Local:
    """``local(q0, *, max_iter, pos_tol, rot_tol) -> LocalOutcome`` for the method, with
    its step objects built once for the problem (a :class:`~robot_ik.ik.loop.Loop`)."""
    opts = dict(settings.options)
    if settings.method not in ("dls", "pinv"):
        return partial(method_module(settings.method).run, problem, **opts)
    max_step = opts.pop("max_step", MAX_STEP)
    settle_tol = opts.pop("settle_tol", None)
    step = method_module(settings.method).make_step(problem, **opts)
    return Loop(problem, step, max_step=max_step, settle_tol=settle_tol).run


def _first_solve(problem: IKProblem, s: SolveSettings) -> Callable[[FloatArray], LocalOutcome]:
    """``once(q)``: the first local solve of every call, with the settings bound."""
    local = _local_method(problem, s)
    max_iter, pos_tol, rot_tol = s.max_iter, s.pos_tol, s.rot_tol
    if isinstance(local, partial):

        def once(q: FloatArray) -> LocalOutcome:
            return local(q, max_iter=max_iter, pos_tol=pos_tol, rot_tol=rot_tol)

        return once

    def run(q: FloatArray) -> LocalOutcome:  # positional: no keyword dictionary per call
        return local(q, max_iter, pos_tol, rot_tol)

    return run


class IKSolver:
    """A prepared IK solve: the problem, its buffers and the method's step, built once.

    For a loop that solves the same tasks for goals that move::

        solver = IKSolver(robot, {"gripper": (p, quat)}, pos_tol=1e-3)
        for p, quat in stream:
            solver.set_targets({"gripper": (p, quat)})
            q = solver.solve(q).q

    Args:
        robot: the robot.
        tasks: task objects, or ``{frame: position}`` / ``{frame: (position, quat_wxyz)}``
            (then :meth:`set_targets` moves the goals; with task objects the caller
            moves them with each task's ``set_target``).
        secondary: tasks of the second priority level (``nullspace`` only).
        constraints: linear equalities / inequalities (``optimize`` only).
        settings: the method and its settings; or give them as keywords (``method``,
            ``pos_tol``, ... as in :func:`solve`).

    Raises:
        InputError: bad tasks, settings, or a method that does not handle the problem.
        UnknownNameError: a task names an unknown frame (the message lists the frames).
    """

    def __init__(
        self,
        robot: Robot,
        tasks: TasksLike,
        *,
        secondary: TasksLike | None = None,
        constraints: Sequence[LinearConstraint] = (),
        settings: SolveSettings | None = None,
        **keywords: Any,
    ) -> None:
        self.settings = settings if settings is not None else SolveSettings(**keywords)
        self.problem = build_problem(robot, tasks, secondary=secondary, constraints=constraints)
        self.settings.check(self.problem)
        self.robot = robot
        self._once = _first_solve(self.problem, self.settings)
        self._kinds = _goal_kinds(tasks) if isinstance(tasks, Mapping) else None
        self._frames = tuple(tasks) if isinstance(tasks, Mapping) else None
        # Per goal of a mapping: its task's set_target and whether it takes a pose.
        self._setters = (
            [(t.set_target, isinstance(t, PoseTask)) for t in self.problem.tasks]  # type: ignore[attr-defined]
            if self._frames is not None
            else []
        )
        self._scalar = not robot.quaternion_slices
        self._shape = (robot.nq,)
        self._neutral = self.problem.q0  # built without a start: the neutral pose
        self._limits: tuple[list[float], list[float]] = (robot.lower.tolist(), robot.upper.tolist())

    def set_targets(self, goals: Mapping[str, object]) -> None:
        """Move the goals of a solver built from a mapping: the same frames, in the same
        order, each a position (3,) [m] or ``(position, quaternion_wxyz)`` as built.

        Raises:
            InputError: other frames or goal kinds than the solver was built with, or a
                bad goal (nothing is moved then... except the goals before the bad one).
        """
        if self._frames is not None and tuple(goals) == self._frames:
            # The frames match; a goal of the wrong kind makes its task's set_target
            # raise, and then the kinds are compared for the message.
            try:
                self._move_goals(goals)
                return
            except (InputError, TypeError, ValueError, IndexError, KeyError):
                if _goal_kinds(goals) == self._kinds:
                    raise
        raise InputError(
            f"set_targets needs the goals the solver was built with: "
            f"{list(self._kinds or ())}; got {list(_goal_kinds(goals))}"
        )

    def _move_goals(self, goals: Mapping[str, object]) -> None:
        """:meth:`set_targets` for goals whose frames are known to match (each task
        validates its goal)."""
        for (set_target, pose), goal in zip(self._setters, goals.values(), strict=True):
            if pose:
                set_target(goal[0], goal[1])  # type: ignore[index]
            else:
                set_target(goal)

    def start(self, q0: ArrayLike | None) -> FloatArray:
        """``q0`` validated and clipped into the limits (a new array; neutral if ``None``).

        Raises:
            InputError: wrong shape, or NaN / inf (naming the joint).
        """
        robot = self.robot
        if q0 is None:
            return robot.q_neutral
        if (
            self._scalar
            and type(q0) is np.ndarray
            and q0.dtype is _F64
            and q0.shape == self._shape
            and kernel.clip_into(q := q0.copy(), robot.lower, robot.upper)
        ):
            return q  # a float array of finite values: copied and clipped in one call
        q = np.array(q0, dtype=float)
        ql = q.tolist() if q.shape == (robot.nq,) else None
        # A sum of floats is finite only if every term is (or it merely overflowed,
        # which check_q then accepts).
        if ql is None or not math.isfinite(sum(ql)):
            robot.check_q(q0, name="q0")  # raises with the full message
        if not self._scalar:
            return robot.clip_to_limits(q)
        lo, hi = self._limits
        if all(map(le, lo, ql)) and all(map(le, ql, hi)):  # type: ignore[arg-type]
            return q
        np.maximum(q, robot.lower, out=q)
        np.minimum(q, robot.upper, out=q)
        return q

    def solve(self, q0: ArrayLike | None = None) -> IKResult:
        """Solve from ``q0`` (default: the robot's neutral pose) for the current goals.

        Returns:
            the best iterate found, inside the limits and finite.
        """
        q = self._neutral if q0 is None else self.start(q0)
        first = self._once(q)
        if first.converged or self.settings.time_budget is None:
            return _result(first, self.settings.method)
        return _global(self.problem, self.settings, first, q)


def _run(problem: IKProblem, s: SolveSettings, local: Local, q: FloatArray) -> IKResult:
    """One local solve from ``q``, then the global strategy if it did not converge and
    the settings give a time budget."""
    first = local(q, max_iter=s.max_iter, pos_tol=s.pos_tol, rot_tol=s.rot_tol)
    if first.converged or s.time_budget is None:
        return _result(first, s.method)
    return _global(problem, s, first, q)


def _global(problem: IKProblem, s: SolveSettings, first: LocalOutcome, q: FloatArray) -> IKResult:
    """The global strategy (:mod:`robot_ik.ik.restarts`) after an unconverged first
    solve ``first`` from ``q``, within the settings' time budget."""
    started = time.perf_counter()
    problem.q0 = q
    assert s.time_budget is not None  # the callers' condition
    return restart(
        problem,
        first,
        method=s.method,
        options=s.options,
        pos_tol=s.pos_tol,
        rot_tol=s.rot_tol,
        max_iter=s.max_iter,
        budget=s.time_budget,
        max_restarts=s.max_restarts,
        restart_methods=s.restart_methods,
        seed=s.seed,
        method_module=method_module,
        started=started,
    )


def _result(o: LocalOutcome, method: str) -> IKResult:
    # The loop's own array: handed over, not copied.
    return IKResult.handed_over(
        o.q, o.converged, o.position_error, o.orientation_error, o.iterations, method, o.cost
    )


def _goal_kinds(goals: Mapping[str, object]) -> tuple[tuple[str, bool], ...]:
    return tuple((str(k), is_pose_goal(v)) for k, v in goals.items())


def solve(
    robot: Robot,
    tasks: TasksLike,
    *,
    q0: ArrayLike | None = None,
    method: str = "dls",
    pos_tol: float = 1e-4,
    rot_tol: float = 1e-3,
    max_iter: int = 100,
    secondary: TasksLike | None = None,
    constraints: Sequence[LinearConstraint] = (),
    time_budget: float | None = None,
    max_restarts: int | None = None,
    restart_methods: Sequence[str] | None = None,
    seed: int = 0,
    options: Mapping[str, Any] | None = None,
) -> IKResult:
    """Solve inverse kinematics.

    Args:
        robot: the robot.
        tasks: task objects (:mod:`robot_ik.ik.tasks`), or ``{frame: position}`` /
            ``{frame: (position, quaternion_wxyz)}``.
        q0: start configuration (nq,); default the robot's neutral pose.
        method: one of ``dls``, ``pinv``, ``nullspace``, ``ccd``, ``optimize``, ``qp``.
        pos_tol: position tolerance [m] for ``converged``.
        rot_tol: orientation tolerance [rad] for ``converged``.
        max_iter: iteration cap of one local solve.
        secondary: tasks of the second priority level (``nullspace`` only).
        constraints: linear equalities / inequalities (``optimize`` only).
        time_budget: wall-clock budget [s] for the global strategy; ``None`` runs one
            local solve from ``q0`` (what a tracking loop wants: no jumps).
        max_restarts: cap on restarts within the budget (default: unlimited).
        restart_methods: methods to alternate on restarts (default ``(method, "dls")``
            plus ``"nullspace"`` for redundant chains).
        seed: seed of the random restarts.
        options: method options, e.g. ``{"damping": 1e-3, "adaptive": False}`` for
            ``dls``; unknown names are refused with the list of valid ones.

    Returns:
        the best iterate found, inside the limits and finite.

    Raises:
        InputError: bad tasks, targets, ``q0`` or options (the message lists valid values).
        UnknownNameError: a task names an unknown frame (the message lists the frames).
    """
    settings = _settings(
        method, pos_tol, rot_tol, max_iter, time_budget, max_restarts, restart_methods, seed
    )
    key = _cache_key(tasks, secondary, constraints, options, settings)
    cache = robot.solver_cache
    solver: IKSolver | None = None
    if key is not None:
        try:
            solver = cache.get(key)
        except TypeError:  # an unhashable option or task: not kept
            key = None
    if solver is None:
        solver = IKSolver(
            robot,
            tasks,
            secondary=secondary,
            constraints=constraints,
            settings=SolveSettings(*settings, options=options or {}),
        )
        if key is not None:
            if len(cache) >= SOLVER_CACHE_SIZE:
                del cache[next(iter(cache))]
            cache[key] = solver
    elif isinstance(tasks, Mapping):
        solver._move_goals(tasks)  # the key holds the frames and goal kinds
    return solver.solve(q0)


# The fields of SolveSettings before ``options``.
_Fields = tuple[str, float, float, int, float | None, int | None, tuple[str, ...] | None, int]


def _settings(
    method: str,
    pos_tol: float,
    rot_tol: float,
    max_iter: int,
    time_budget: float | None,
    max_restarts: int | None,
    restart_methods: Sequence[str] | None,
    seed: int,
) -> _Fields:
    """The fields of :class:`SolveSettings` but ``options``, in order (hashable)."""
    methods = None if restart_methods is None else tuple(restart_methods)
    return (method, pos_tol, rot_tol, max_iter, time_budget, max_restarts, methods, seed)


def _cache_key(
    tasks: TasksLike,
    secondary: TasksLike | None,
    constraints: Sequence[LinearConstraint],
    options: Mapping[str, Any] | None,
    settings: _Fields,
) -> Hashable | None:
    """The key of a reusable solver: the frames and goal kinds of a mapping, or the task
    objects themselves (by identity); ``None`` for what is not kept (constraints; the
    caller drops a key that turns out unhashable)."""
    if constraints:
        return None
    if isinstance(tasks, Mapping):
        what: Hashable = ("goals", tuple(tasks), tuple(map(is_pose_goal, tasks.values())))
    elif isinstance(tasks, Task):
        what = ("tasks", tasks)
    elif isinstance(tasks, list | tuple):
        what = ("tasks", *tasks)
    else:
        return None
    sec = () if secondary is None else tasks_from(secondary)
    opts = tuple(sorted(options.items())) if options else ()
    return (what, sec, opts, settings)


def solve_problem(
    problem: IKProblem,
    *,
    method: str = "dls",
    pos_tol: float = 1e-4,
    rot_tol: float = 1e-3,
    max_iter: int = 100,
    time_budget: float | None = None,
    max_restarts: int | None = None,
    restart_methods: Sequence[str] | None = None,
    seed: int = 0,
    options: Mapping[str, Any] | None = None,
) -> IKResult:
    """Solve a built :class:`IKProblem` from its ``q0`` (see :func:`solve` for the
    arguments)."""
    return prepare_solve(
        problem,
        method=method,
        pos_tol=pos_tol,
        rot_tol=rot_tol,
        max_iter=max_iter,
        time_budget=time_budget,
        max_restarts=max_restarts,
        restart_methods=restart_methods,
        seed=seed,
        options=options,
    )(problem.q0)


def prepare_solve(
    problem: IKProblem,
    *,
    method: str = "dls",
    pos_tol: float = 1e-4,
    rot_tol: float = 1e-3,
    max_iter: int = 100,
    time_budget: float | None = None,
    max_restarts: int | None = None,
    restart_methods: Sequence[str] | None = None,
    seed: int = 0,
    options: Mapping[str, Any] | None = None,
) -> Callable[[FloatArray], IKResult]:
    """:func:`solve_problem` with the settings checked and the method's step built once:
    ``solve(q0)`` solves the problem from a validated ``q0`` (nq,) inside the limits, for
    the tasks' current goals (for a caller that solves the same problem again and again,
    a retargeting loop).

    Raises:
        InputError: bad settings, or a method that does not handle the problem.
    """
    settings = SolveSettings(
        *_settings(
            method, pos_tol, rot_tol, max_iter, time_budget, max_restarts, restart_methods, seed
        ),
        options or {},
    )
    settings.check(problem)
    local = _local_method(problem, settings)

    def solve(q0: FloatArray) -> IKResult:
        return _run(problem, settings, local, q0)

    return solve
