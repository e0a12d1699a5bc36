"""IK tasks: each gives an error vector and its Jacobian.

A task is a small object with a clear contract:

* ``compute_error(robot, q)`` returns ``e(q)``, shape ``(dim,)``;
* ``compute_jacobian(robot, q)`` returns ``J(q) = ∂e/∂q``, shape ``(dim, nv)``, in the
  sense ``e(q ⊕ dq) ≈ e(q) + J(q) dq`` where ``⊕`` is :meth:`Robot.integrate`.

The error is "actual minus goal", so a Gauss-Newton step solves ``J dq = -e``; in the
notation of Buss 2004 the end-effector velocity asked for is ``V = -e``.

The tasks are:

* :class:`PositionTask`: ``e = p_e - p_g`` [m].
* :class:`OrientationTask`: either the two-axis form of Zhao & Badler 1994
  ``e = [r_x^e - r_x^g; r_y^e - r_y^g]`` (so ``‖e‖² = ‖r_x^g - r_x^e‖² + ‖r_y^g - r_y^e‖²``)
  or the rotation log map ``e = log(R_e R_gᵀ)`` [rad] in the world frame.
* :class:`PoseTask`: both, weighted by ``ω`` so that
  ``‖e‖² = ω‖p_g - p_e‖² + (1 - ω)(‖r_x^g - r_x^e‖² + ‖r_y^g - r_y^e‖²)``.
* :class:`PostureTask`: ``e_i = √α_i (θ_i - θ_natural,i)`` so that
  ``‖e‖² = Σ α_i (θ_natural,i - θ_i)²`` (the natural-pose objective).

Every task also has a ``weight`` (a scalar that multiplies its error and Jacobian rows)
for several end effectors at once. A task's goal can be changed in place with
``set_target`` (cheap, validated) so a tracking loop need not rebuild tasks; ``weight``
(and a pose task's ``omega``) can be changed too, and the next solve uses the new value.

A new task type is two methods (as in mink's ``Task``): :meth:`Task.write_error` and
:meth:`Task.write_jacobian` fill buffers that the solver owns, from the robot's current
kinematics. Every solver method runs them through the same loop, whatever the task.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from functools import partial
from math import sqrt
from typing import Any, Literal, TypeVar

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
from robot_ik.ik import kernel
from robot_ik.robot import Robot
from robot_ik.rotations import unit_quat_matrix_entries

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
OrientationForm = Literal["axes", "log"]
ORIENTATION_FORMS = ("axes", "log")

# A writer is bound to output buffers (error rows, full-width Jacobian rows); called, it
# fills both from the robot's current MjData and returns (position error [m],
# orientation error [rad]) (0.0 where the task has none). See :class:`WriterTask`.
Writer = Callable[[], tuple[float, float]]
# The two task methods bound to a robot and to the solver's buffers (Task.error_writer,
# Task.jacobian_writer).
ErrorWriter = Callable[[], tuple[float, float]]
JacobianWriter = Callable[[], None]

__all__ = [
    "ORIENTATION_FORMS",
    "ErrorWriter",
    "JacobianWriter",
    "OrientationTask",
    "PoseTask",
    "PositionTask",
    "PostureTask",
    "StackedPositionTask",
    "Task",
    "WriterTask",
    "check_weight",
    "so3_jacobian_inverse",
]


# ------------------------------------------------------------------ validation
def _finite_vector(x: ArrayLike, n: int, what: str) -> FloatArray:
    try:
        arr = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be {n} numbers, got {x!r}: {exc}") from None
    if arr.shape != (n,):
        raise InputError(f"{what} must have {n} numbers, got shape {np.shape(x)}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{what} contains {arr[i]} at index {i}; every value must be finite")
    return arr


def _unit_quaternion(x: ArrayLike, what: str) -> FloatArray:
    quat = _finite_vector(x, 4, what)
    if float(np.abs(quat).max()) > 1e150:  # the squares of a huge quaternion overflow
        quat = quat / float(np.abs(quat).max())
        return quat / float(np.linalg.norm(quat))
    n = float(np.linalg.norm(quat))
    if n < 1e-9:
        raise InputError(
            f"{what} {quat.tolist()} has zero norm; give a unit quaternion (w, x, y, z)"
        )
    return quat / n


def check_weight(w: float, what: str = "weight") -> float:
    """``w`` as a float, or raise :class:`InputError` unless it is finite and ≥ 0."""
    fw = float(w)
    if not math.isfinite(fw) or fw < 0.0:
        raise InputError(f"{what} must be a finite number >= 0, got {w!r}")
    return fw


def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def so3_jacobian_inverse(phi: FloatArray, sign: float) -> FloatArray:
    """Inverse left (``sign=-1``) or right (``sign=+1``) Jacobian of SO(3) at ``phi``.

    ``J⁻¹(φ) = I ∓ ½[φ]× + c(θ)[φ]×²`` with ``c = 1/θ² - cot(θ/2)/(2θ)`` (→ 1/12 as θ → 0),
    so ``log(exp(δ) exp(φ)) ≈ φ + J_l⁻¹(φ) δ`` and ``log(exp(φ) exp(δ)) ≈ φ + J_r⁻¹(φ) δ``.
    """
    th = float(np.linalg.norm(phi))
    S = _skew(phi)
    c = 1.0 / 12.0 if th < 1e-4 else 1.0 / (th * th) - 1.0 / (2.0 * th * math.tan(0.5 * th))
    return np.eye(3) + (0.5 * sign) * S + c * (S @ S)


_F64 = np.dtype(np.float64)


def _vector3_values(x: ArrayLike, what: str) -> list[float]:
    """A validated finite 3-vector as floats (cheap for a good float array)."""
    if type(x) is np.ndarray and x.shape == (3,) and x.dtype is _F64:
        v: list[float] = x.tolist()
        # A sum of floats is finite only if every term is (or it merely overflowed,
        # which the full check below then accepts).
        if math.isfinite(v[0] + v[1] + v[2]):
            return v
    return list(_finite_vector(x, 3, what).tolist())


def _goal_values(quat: ArrayLike, what: str) -> list[float]:
    """A goal orientation as 19 floats: the flat rotation matrix, its x and y axes, and
    the unit quaternion (w, x, y, z).

    Validated (finite, non-zero) and normalized; plain float arithmetic
    (:func:`robot_ik.rotations.unit_quat_matrix_entries`) since a tracking loop calls this
    once per tick.

    Raises:
        InputError: a quaternion that is not 4 finite numbers or has zero norm.
    """
    if type(quat) is np.ndarray and quat.shape == (4,) and quat.dtype is _F64:
        w, x, y, z = quat.tolist()
    else:
        w, x, y, z = _finite_vector(quat, 4, what).tolist()
    n2 = w * w + x * x + y * y + z * z
    if 1e-18 < n2 < math.inf:
        s = 1.0 / math.sqrt(n2)
        w *= s
        x *= s
        y *= s
        z *= s
    else:  # raises for a non-finite or zero quaternion; normalizes a merely huge one
        w, x, y, z = _unit_quaternion(np.array([w, x, y, z]), what).tolist()
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = unit_quat_matrix_entries(w, x, y, z)
    return [m0, m1, m2, m3, m4, m5, m6, m7, m8, m0, m3, m6, m1, m4, m7, w, x, y, z]


# What tasks keep between calls for one robot (never copied or pickled).
_SCRATCH_KEYS = frozenset({"_scratch", "_rows_state", "_writer_state"})

S = TypeVar("S")


# -------------------------------------------------------------------- the base
class Task(ABC):
    """Base class of IK tasks: two methods that write the error and its Jacobian.

    A subclass gives ``dim`` (the number of error rows), :meth:`write_error` and
    :meth:`write_jacobian`; the solvers own the buffers and call

    1. ``write_error(robot, e)`` after ``mj_kinematics`` at the iterate ``q``, then,
       only when a step follows,
    2. ``write_jacobian(robot, J)`` at the same ``q`` after ``mj_comPos``,

    so a task may reuse in (2) what it found in (1). Both are weighted by ``weight``.
    The public ``compute_error`` / ``compute_jacobian`` validate ``q``, run forward
    kinematics and call them.

    A task object takes part in one solve at a time (it may keep scratch buffers). Its
    goal (``set_target``), ``weight`` and ``omega`` may change between solves; its frame,
    form and offset are fixed at construction (solvers bind to them).

    Attributes:
        weight: scalar (≥ 0) multiplying the task's error and Jacobian rows; setting it
            takes effect at the next solve.
        frame: frame name the task acts on (``None`` for joint-space tasks).
    """

    _weight: float = 1.0
    frame: str | None = None

    @property
    def weight(self) -> float:
        """Row weight (≥ 0)."""
        return self._weight

    @weight.setter
    def weight(self, value: float) -> None:
        self._weight = check_weight(value)

    @property
    @abstractmethod
    def dim(self) -> int:
        """Number of error rows."""

    @property
    def rank(self) -> int:
        """An upper bound on the rank of the task's Jacobian (default ``dim``): a task
        with more rows than independent ones (the two-axis orientation error: 6 rows, 3
        rotational dofs) says so, and a solver knows that ``JᵀJ`` is singular when the
        bounds of the stacked tasks sum to fewer than the active dofs."""
        return self.dim

    @property
    def has_position(self) -> bool:
        """Whether the task constrains a position (counts in ``position_error``)."""
        return False

    @property
    def has_orientation(self) -> bool:
        """Whether the task constrains an orientation (counts in ``orientation_error``)."""
        return False

    def dofs(self, robot: Robot) -> set[int]:
        """The dofs that move the task's error (a solver moves only these)."""
        return set(robot.frame_dofs(self.frame)) if self.frame is not None else set()

    def scratch_for(self, robot: Robot, make: Callable[[], S]) -> S:
        """What the task's two writers share for ``robot``: ``make()``'s object (it has a
        ``robot`` attribute), made on first use and again for another robot; kept under a
        scratch key, so never copied or pickled with the task."""
        sc: Any = self.__dict__.get("_scratch")
        if sc is None or sc.robot is not robot:
            sc = make()
            self.__dict__["_scratch"] = sc
        return sc

    def bind(self, robot: Robot) -> None:
        """Check the task against ``robot`` (frame names, sizes); raise if it does not fit.

        Raises:
            UnknownNameError: the frame is not in the robot (the message lists frames).
        """
        if self.frame is not None:
            robot.frame(self.frame)

    @abstractmethod
    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        """Write the weighted error ``e(q)`` (dim,) from ``robot.data`` after
        ``mj_kinematics``; return the unweighted (position error [m], orientation error
        [rad]) for the result (0.0 where the task has none)."""

    @abstractmethod
    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        """Write the weighted Jacobian ``∂e/∂q`` (dim, nv) from ``robot.data`` after
        ``mj_kinematics`` and ``mj_comPos`` at the ``q`` of the last :meth:`write_error`."""

    def error_writer(self, robot: Robot, e: FloatArray) -> ErrorWriter:
        """:meth:`write_error` bound to ``robot`` and the buffer ``e``: what the solvers'
        loop calls. A task may return a faster closure that prepares its views once; it
        reads the goal and the weights live, so ``set_target`` and a new ``weight`` need
        no new writer."""
        return partial(self.write_error, robot, e)

    def jacobian_writer(self, robot: Robot, J: FloatArray) -> JacobianWriter:
        """:meth:`write_jacobian` bound to ``robot`` and the buffer ``J`` (see
        :meth:`error_writer`)."""
        return partial(self.write_jacobian, robot, J)

    def writer(self, robot: Robot, e: FloatArray, J: FloatArray) -> Writer:
        """A closure that fills ``e`` (dim,) and ``J`` (dim, nv) from ``robot.data`` after
        :meth:`Robot.set_q` (both task methods), returning their errors."""

        def write() -> tuple[float, float]:
            out = self.write_error(robot, e)
            self.write_jacobian(robot, J)
            return out

        return write

    def __getstate__(self) -> dict[str, object]:
        # Scratch buffers and what was kept for one robot are not part of the task.
        return {k: v for k, v in self.__dict__.items() if k not in _SCRATCH_KEYS}

    def _evaluate(self, robot: Robot, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        qq = robot.check_q(q)
        self.bind(robot)
        e = np.zeros(self.dim)
        J = np.zeros((self.dim, robot.nv))
        robot.set_q(qq)
        self.write_error(robot, e)
        self.write_jacobian(robot, J)
        return e, J

    def compute_error(self, robot: Robot, q: ArrayLike) -> FloatArray:
        """Error vector ``e(q)``, shape ``(dim,)`` (weighted)."""
        return self._evaluate(robot, q)[0]

    def compute_jacobian(self, robot: Robot, q: ArrayLike) -> FloatArray:
        """Jacobian ``∂e/∂q``, shape ``(dim, nv)`` (weighted), world-aligned."""
        return self._evaluate(robot, q)[1]

    def cost(self, robot: Robot, q: ArrayLike) -> float:
        """``‖e(q)‖²``."""
        e = self.compute_error(robot, q)
        return float(e @ e)


class WriterTask(Task):
    """A task whose error and Jacobian come out of one computation (a distance query, a
    latent-space minimization): a subclass gives :meth:`make_writer`, a closure that
    fills both at once, and this class splits it into the two task methods (the
    Jacobian is computed with the error and kept until :meth:`write_jacobian`)."""

    @abstractmethod
    def make_writer(self, robot: Robot, e: FloatArray, J: FloatArray) -> Writer:
        """A closure that fills ``e`` (dim,) and ``J`` (dim, nv) from ``robot.data``."""

    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        key = (robot, self.dim, self.weight)
        bound = self.__dict__.get("_writer_state")
        if bound is None or bound[0] != key:
            eb, Jb = np.zeros(self.dim), np.zeros((self.dim, robot.nv))
            bound = (key, eb, Jb, self.make_writer(robot, eb, Jb))
            self.__dict__["_writer_state"] = bound
        _, eb, _, write = bound
        mujoco.mj_comPos(robot.model, robot.data)  # the writer's Jacobian needs it
        out = write()
        e[:] = eb
        return out

    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        J[:] = self.__dict__["_writer_state"][2]


# Where the weighted two-axis orientation Jacobian K (6 × 3, rows r_x then r_y) takes
# its entries from vec(R_e): K = -[[r_x]×; [r_y]×], so K[3c + i, j] = sign · R[kk, c].
_NEG_SKEW = (((0, 1), 2, 1.0), ((0, 2), 1, -1.0), ((1, 0), 2, -1.0), ((1, 2), 0, 1.0),
             ((2, 0), 1, 1.0), ((2, 1), 0, -1.0))  # fmt: skip


def _axes_map() -> FloatArray:
    """``L`` (18, 9) with ``vec(K) = L vec(R)`` for the two-axis Jacobian factor ``K``."""
    L = np.zeros((18, 9))
    for c in (0, 1):
        for (i, j), kk, sign in _NEG_SKEW:
            L[(3 * c + i) * 3 + j, 3 * kk + c] = sign
    L.setflags(write=False)
    return L


_AXES_MAP = _axes_map()


class _Scratch:
    """Buffers a frame task reuses between calls (sized for one robot's ``nv``)."""

    __slots__ = ("K", "jr", "nv", "point")

    def __init__(self, nv: int) -> None:
        self.nv = nv
        self.K = np.zeros((6, 3))
        self.jr = np.zeros((3, nv))
        self.point = np.zeros(3)


def _scratch(task: Task, nv: int) -> _Scratch:
    s: _Scratch | None = task.__dict__.get("_scratch")
    if s is None or s.nv != nv:
        s = _Scratch(nv)
        task.__dict__["_scratch"] = s
    return s


def _position_error(
    robot: Robot, frame: str, target: FloatArray, offset: FloatArray | None, e: FloatArray, w: float
) -> float:
    """``e = w (p - p_g)`` for the frame's origin or a point ``offset`` on it; ``‖p - p_g‖``."""
    v = robot.frame_view(frame)
    if offset is None:
        np.subtract(v.position, target, out=e)
    else:
        np.dot(v.rotation.reshape(3, 3), offset, out=e)
        e += v.position
        e -= target
    x, y, z = e.tolist()  # float arithmetic: cheaper than a numpy call on 3 numbers
    if w != 1.0:
        np.multiply(e, w, out=e)
    return math.sqrt(x * x + y * y + z * z)


def _position_jacobian(
    robot: Robot, task: Task, offset: FloatArray | None, J: FloatArray, w: float
) -> None:
    """``J = w ∂p/∂q`` (3, nv): the frame's origin, or MuJoCo's ``mj_jac`` at the point."""
    v = robot.frame_view(task.frame or "")
    if offset is None:
        v.jacobian(J, None)
    else:
        point = _scratch(task, robot.nv).point
        np.dot(v.rotation.reshape(3, 3), offset, out=point)
        point += v.position
        mujoco.mj_jac(robot.model, robot.data, J, None, point, v.frame.body_id)
    if w != 1.0:
        np.multiply(J, w, out=J)


def _orientation_error(
    robot: Robot, frame: str, goal: FloatArray, form: OrientationForm, e: FloatArray, w: float
) -> float:
    """The weighted orientation error rows and the rotation angle [rad] to the goal.

    ``goal`` holds the goal matrix (flat, 9), its x and y axes (6) and the unit
    quaternion (4). ``"axes"``: ``e = [r_x - r_x^g; r_y - r_y^g]``; ``"log"``: ``e =
    log(R_e R_gᵀ)`` (the shortest rotation vector, ``|θ| ≤ π``).
    """
    v = robot.frame_view(frame)
    if form == "axes":
        np.subtract(v.axes, goal[9:15].reshape(2, 3), out=e.reshape(2, 3))
        c = 0.5 * (float(np.dot(v.rotation, goal[:9])) - 1.0)
        ang = math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))
    else:
        qe, qerr = np.empty(4), np.empty(4)
        mujoco.mju_mat2Quat(qe, v.rotation)
        qgc = np.empty(4)
        mujoco.mju_negQuat(qgc, goal[15:19])
        mujoco.mju_mulQuat(qerr, qe, qgc)
        mujoco.mju_quat2Vel(e, qerr, 1.0)
        x, y, z = e.tolist()
        ang = math.sqrt(x * x + y * y + z * z)
    if w != 1.0:
        np.multiply(e, w, out=e)
    return ang


def _orientation_jacobian(
    robot: Robot,
    task: Task,
    goal: FloatArray,
    form: OrientationForm,
    J: FloatArray,
    w: float,
    jacp: FloatArray | None = None,
) -> None:
    """The weighted orientation Jacobian rows (with ``jacp`` (3, nv), the frame's
    position Jacobian from the same MuJoCo call).

    ``"axes"``: ``d r/dt = ω × r = -[r]× ω``, so ``J = K J_ω`` with ``K = -[[r_x]×;
    [r_y]×]`` (Zhao & Badler 1994). ``"log"``: ``J = J_l⁻¹(e) J_ω`` with the inverse left
    Jacobian of SO(3).
    """
    v = robot.frame_view(task.frame or "")
    s = _scratch(task, robot.nv)
    v.jacobian(jacp, s.jr)
    if form == "axes":
        np.dot(_AXES_MAP, v.rotation, out=s.K.reshape(-1))
        if w != 1.0:
            np.multiply(s.K, w, out=s.K)
        np.dot(s.K, s.jr, out=J)
        return
    e = np.empty(3)
    _orientation_error(robot, task.frame or "", goal, "log", e, 1.0)
    np.dot(so3_jacobian_inverse(e, -1.0), s.jr, out=J)
    if w != 1.0:
        np.multiply(J, w, out=J)


class PositionTask(Task):
    """Bring the origin of ``frame`` (or a point on it) to ``target`` [m] (world frame).

    Args:
        frame: site or body name.
        target: goal position (3,) [m].
        weight: row weight (≥ 0).
        offset: a point on the frame, ``(x, y, z)`` [m] in the frame's axes, instead of
            its origin (a sole under an ankle body, no edited MJCF needed).
    """

    has_position = True

    def __init__(
        self,
        frame: str,
        target: ArrayLike,
        *,
        weight: float = 1.0,
        offset: ArrayLike | None = None,
    ) -> None:
        self.frame = str(frame)
        self.target = _finite_vector(target, 3, "position target")
        self.weight = check_weight(weight)
        self.offset = None if offset is None else _finite_vector(offset, 3, "point offset")

    @property
    def dim(self) -> int:
        return 3

    def set_target(self, target: ArrayLike) -> None:
        """Change the goal position [m] in place."""
        self.target[:] = _vector3_values(target, "position target")

    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        pe = _position_error(robot, self.frame or "", self.target, self.offset, e, self._weight)
        return pe, 0.0

    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        _position_jacobian(robot, self, self.offset, J, self._weight)

    def error_writer(self, robot: Robot, e: FloatArray) -> ErrorWriter:
        if self.offset is not None:
            return partial(self.write_error, robot, e)
        pos, target = robot.frame_view(self.frame or "").position, self.target
        sub, mul, sqrt = np.subtract, np.multiply, math.sqrt

        def write() -> tuple[float, float]:
            sub(pos, target, out=e)
            x, y, z = e.tolist()  # float arithmetic: cheaper than a numpy call on 3 numbers
            w = self._weight
            if w != 1.0:
                mul(e, w, out=e)
            return sqrt(x * x + y * y + z * z), 0.0

        return write


class StackedPositionTask(Task):
    """Several :class:`PositionTask` as one task: the same rows in the same order (each
    member's ``w (p - p_g)``), written with one gather of the points from
    ``data.xpos`` / ``data.xmat`` and the points' Jacobians in one compiled call
    (:func:`robot_ik.ik.kernel.point_jacobians`), instead of Python calls per task and
    evaluation (a whole-body retargeting problem tracks a dozen
    points).

    The members' goals become views of this task's goal buffer (``(n, 3)``), so each
    member's ``set_target`` moves its rows; their weights are read live. A member may
    still be used on its own (its error and Jacobian are unchanged).

    Args:
        tasks: the position tasks, at least one.

    Raises:
        InputError: no tasks, or an entry that is not a :class:`PositionTask`.
    """

    has_position = True

    def __init__(self, tasks: tuple[PositionTask, ...] | list[PositionTask]) -> None:
        self.tasks = tuple(tasks)
        if not self.tasks or not all(type(t) is PositionTask for t in self.tasks):
            raise InputError(
                f"StackedPositionTask takes one or more PositionTask objects, got {tasks!r}"
            )
        self._goals = np.array([t.target for t in self.tasks], dtype=float)
        self._share_goals()

    def _share_goals(self) -> None:
        for i, t in enumerate(self.tasks):
            t.target = self._goals[i]

    def __setstate__(self, state: dict[str, object]) -> None:
        # A copy or an unpickled task gets its members' goals back onto its own buffer.
        self.__dict__.update(state)
        self._share_goals()

    @property
    def dim(self) -> int:
        return 3 * len(self.tasks)

    def set_targets(self, targets: ArrayLike) -> None:
        """Change every member's goal position [m] at once: ``targets`` ``(K, 3)`` in
        member order (what each member's ``set_target`` would do, in one copy).

        Raises:
            InputError: another shape, or a value that is not finite.
        """
        arr = np.asarray(targets, dtype=np.float64)
        if arr.shape != self._goals.shape:
            raise InputError(
                f"position targets must have shape {self._goals.shape} (one row per "
                f"member), got {np.shape(targets)}"
            )
        if not math.isfinite(float(arr.sum())):  # the full check only when it may fail
            bad = np.argwhere(~np.isfinite(arr))
            if len(bad):
                i, j = bad[0].tolist()
                raise InputError(
                    f"position target {i} contains {arr[i, j]}; every value must be finite"
                )
        self._goals[:] = arr

    @property
    def weight(self) -> float:
        """Always 1: each member's own ``weight`` weighs its rows."""
        return 1.0

    @weight.setter
    def weight(self, value: float) -> None:
        if check_weight(value) != 1.0:
            raise InputError("a StackedPositionTask is weighed by its members' weights; set those")

    def dofs(self, robot: Robot) -> set[int]:
        return set().union(*(t.dofs(robot) for t in self.tasks))

    def bind(self, robot: Robot) -> None:
        for t in self.tasks:
            t.bind(robot)

    def _points(self, robot: Robot) -> tuple[IntArray, FloatArray]:
        """Each point as its body and a constant point in that body's frame [m]."""
        placed = [robot.point_on_body(t.frame or "", t.offset) for t in self.tasks]
        return np.array([b for b, _ in placed], dtype=np.int64), np.array([c for _, c in placed])

    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        return self.error_writer(robot, e)()

    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        self.jacobian_writer(robot, J)()

    def _scratch_for(self, robot: Robot) -> _StackScratch:
        return self.scratch_for(robot, lambda: _StackScratch(robot, *self._points(robot)))

    def error_writer(self, robot: Robot, e: FloatArray) -> ErrorWriter:
        sc = self._scratch_for(robot)
        d, bodies, C, P, goals, tasks = robot.data, sc.bodies, sc.C, sc.P, self._goals, self.tasks
        run = kernel.points_error

        def write() -> tuple[float, float]:
            ws = [t._weight for t in tasks]
            if ws != sc.weights:
                sc.set_weights(ws)
            return run(d.xpos, d.xmat, bodies, C, goals, sc.wrows, P, e), 0.0

        return write

    def jacobian_writer(self, robot: Robot, J: FloatArray) -> JacobianWriter:
        sc = self._scratch_for(robot)
        m, d, P, bodies = robot.model, robot.data, sc.P, sc.bodies
        rootid, chains = np.asarray(m.body_rootid, dtype=np.int64), robot.dof_chains
        J3 = J.reshape(len(bodies), 3, robot.nv)
        views = np.shares_memory(J3, J)
        if not views:  # a buffer that does not reshape in place: write through a copy
            J3 = np.zeros((len(bodies), 3, robot.nv))
        jacobians, mul = kernel.point_jacobians, np.multiply

        def write() -> None:  # every point's mj_jac in one compiled call
            jacobians(d.cdof, d.subtree_com, rootid, chains, bodies, P, J3)
            if not views:
                J[:] = J3.reshape(J.shape)
            if not sc.unit:
                mul(J, sc.wrows[:, None], out=J)

        return write


class _StackScratch:
    """What a stacked position task's writers share for one robot: each point's body
    and local point, the points of the last error, the weights on the rows."""

    def __init__(self, robot: Robot, bodies: IntArray, C: FloatArray) -> None:
        self.robot = robot
        self.bodies, self.C = bodies, C
        n = len(bodies)
        self.P = np.zeros((n, 3))
        self.weights: list[float] = []
        self.wrows = np.ones(3 * n)  # each point's weight on its three rows
        self.unit = True

    def set_weights(self, ws: list[float]) -> None:
        self.weights = ws
        self.wrows[:] = np.repeat(ws, 3)
        self.unit = all(w == 1.0 for w in ws)


class _GoalRotation:
    """The goal-rotation views of a task whose goal buffer ``_goal`` holds, from index
    ``_rotation_at``, the goal matrix (flat, 9) and its x and y axes (6)."""

    _goal: FloatArray
    _rotation_at = 0

    @property
    def goal_axes(self) -> FloatArray:
        """The goal's x and y axes (6,): ``[r_x^g; r_y^g]`` (a read-only view)."""
        a = self._rotation_at
        v = self._goal[a + 9 : a + 15]
        v.flags.writeable = False
        return v

    @property
    def goal_matrix(self) -> FloatArray:
        """The goal rotation matrix (3, 3) (a read-only view)."""
        a = self._rotation_at
        v = self._goal[a : a + 9].reshape(3, 3)
        v.flags.writeable = False
        return v


class OrientationTask(_GoalRotation, Task):
    """Bring the orientation of ``frame`` to ``target`` (unit quaternion w, x, y, z).

    Args:
        frame: site or body name.
        target: goal orientation, unit quaternion (w, x, y, z) in the world frame.
        form: ``"axes"``, the two-axis error of Zhao & Badler 1994 (6 rows) on the frame's x and y
            axes, or ``"log"``, the world-frame rotation vector ``log(R_e R_gᵀ)`` (3 rows,
            [rad]) with the exact Jacobian ``J_l⁻¹(e) J_ω``.
        weight: row weight (≥ 0).
    """

    has_orientation = True

    def __init__(
        self,
        frame: str,
        target: ArrayLike,
        *,
        form: OrientationForm = "axes",
        weight: float = 1.0,
    ) -> None:
        if form not in ORIENTATION_FORMS:
            raise InputError(
                f"unknown orientation form {form!r}; forms: {', '.join(ORIENTATION_FORMS)}"
            )
        self.frame = str(frame)
        self.form: OrientationForm = form
        # One buffer, written at once by set_target: the goal matrix (flat, 9), its x and
        # y axes (6), the unit quaternion (4); the writers read views of it.
        self._goal = np.array(_goal_values(target, "orientation target"))
        self.target = self._goal[15:]
        self.weight = check_weight(weight)

    def __setstate__(self, state: dict[str, object]) -> None:
        # A copy or an unpickled task gets the goal views back onto its own buffer.
        self.__dict__.update(state)
        self.target = self._goal[15:]

    @property
    def dim(self) -> int:
        return 6 if self.form == "axes" else 3

    @property
    def rank(self) -> int:
        return 3  # a rotation has three dofs, whatever the error's rows

    def set_target(self, target: ArrayLike) -> None:
        """Change the goal orientation (unit quaternion w, x, y, z) in place."""
        self._goal[:] = _goal_values(target, "orientation target")

    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        return 0.0, _orientation_error(robot, self.frame or "", self._goal, self.form, e,
                                       self._weight)  # fmt: skip

    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        _orientation_jacobian(robot, self, self._goal, self.form, J, self._weight)

    def error_writer(self, robot: Robot, e: FloatArray) -> ErrorWriter:
        if self.form != "axes":
            return partial(self.write_error, robot, e)
        rot, goal = robot.frame_view(self.frame or "").rotation, self._goal[:9]
        error = kernel.axes_error

        def write() -> tuple[float, float]:  # one compiled call on views
            return 0.0, error(rot, goal, self._weight, e)

        return write

    def jacobian_writer(self, robot: Robot, J: FloatArray) -> JacobianWriter:
        if self.form != "axes":
            return partial(self.write_jacobian, robot, J)
        v = robot.frame_view(self.frame or "")
        rot, Jr = v.rotation, np.zeros((3, robot.nv))
        weigh = kernel.axes_jacobian

        def write() -> None:
            v.jacobian(None, Jr)
            weigh(Jr, rot, self._weight, J)

        return write


class PoseTask(_GoalRotation, Task):
    """Position and orientation of one frame, weighted by ``omega``.

    ``‖e‖² = ω‖p_g - p_e‖² + (1 - ω) E_R`` where ``E_R`` is the two-axis error
    ``‖r_x^g - r_x^e‖² + ‖r_y^g - r_y^e‖²`` (``orientation="axes"``, Zhao & Badler's G(θ))
    or ``‖log(R_e R_gᵀ)‖²`` (``orientation="log"``).

    Args:
        frame: site or body name.
        position: goal position (3,) [m].
        quaternion: goal orientation, unit quaternion (w, x, y, z).
        omega: ω in [0, 1], the share of the position term.
        orientation: ``"axes"`` or ``"log"``.
        weight: row weight (≥ 0) of the whole task.
        offset: the position term on a point of the frame, ``(x, y, z)`` [m] in its axes.
    """

    has_position = True
    has_orientation = True
    _rotation_at = 3  # the goal buffer: position (3), then the rotation

    def __init__(
        self,
        frame: str,
        position: ArrayLike,
        quaternion: ArrayLike,
        *,
        omega: float = 0.5,
        orientation: OrientationForm = "axes",
        weight: float = 1.0,
        offset: ArrayLike | None = None,
    ) -> None:
        om = float(omega)
        if not (0.0 <= om <= 1.0):
            raise InputError(f"omega must be in [0, 1], got {omega!r}")
        if orientation not in ORIENTATION_FORMS:
            raise InputError(
                f"unknown orientation form {orientation!r}; forms: {', '.join(ORIENTATION_FORMS)}"
            )
        self.frame = str(frame)
        # One buffer, written at once by set_target: the position (3), the goal matrix
        # (flat, 9), its x and y axes (6), the unit quaternion (4); the writers and the
        # solvers read views of it.
        self._goal = np.array(
            _vector3_values(position, "position target")
            + _goal_values(quaternion, "orientation target")
        )
        self.position = self._goal[:3]
        self.quaternion = self._goal[18:]
        self.omega = om
        self.orientation: OrientationForm = orientation
        self.weight = check_weight(weight)
        self.offset = None if offset is None else _finite_vector(offset, 3, "point offset")

    def __setstate__(self, state: dict[str, object]) -> None:
        # A copy or an unpickled task gets the goal views back onto its own buffer.
        self.__dict__.update(state)
        self.position = self._goal[:3]
        self.quaternion = self._goal[18:]

    @property
    def omega(self) -> float:
        """ω in [0, 1], the share of the position term; setting it takes effect at the
        next solve."""
        return self._omega

    @omega.setter
    def omega(self, value: float) -> None:
        om = float(value)
        if not (0.0 <= om <= 1.0):
            raise InputError(f"omega must be in [0, 1], got {value!r}")
        self._omega = om

    @property
    def dim(self) -> int:
        return 3 + (6 if self.orientation == "axes" else 3)

    @property
    def rank(self) -> int:
        return 6  # a rigid motion has six dofs, whatever the error's rows

    def set_target(self, position: ArrayLike, quaternion: ArrayLike | None = None) -> None:
        """Change the goal position [m] and, if given, orientation (w, x, y, z) in place.

        Both are validated before either is written.
        """
        if (
            type(quaternion) is np.ndarray
            and type(position) is np.ndarray
            and quaternion.shape == (4,)
            and position.shape == (3,)
            and quaternion.dtype is _F64
            and position.dtype is _F64
            and kernel.write_pose_goal(position, quaternion, self._goal)
        ):
            return  # two float arrays of good values: written in one compiled call
        p = _vector3_values(position, "position target")
        if quaternion is None:
            self.position[:] = p
        else:
            self._goal[:] = p + _goal_values(quaternion, "orientation target")

    def _weights(self) -> tuple[float, float]:
        """The row weights ``w √ω`` of the position and ``w √(1 - ω)`` of the orientation."""
        w, om = self._weight, self._omega
        return w * sqrt(om), w * sqrt(1.0 - om)

    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        if self.offset is None and self.orientation == "axes":
            return self.error_writer(robot, e)()
        wp, wr = self._weights()
        frame = self.frame or ""
        pe = _position_error(robot, frame, self.position, self.offset, e[:3], wp)
        return pe, _orientation_error(robot, frame, self._goal[3:], self.orientation, e[3:], wr)

    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        if self.offset is None and self.orientation == "axes":
            self.jacobian_writer(robot, J)()
            return
        wp, wr = self._weights()
        _position_jacobian(robot, self, self.offset, J[:3], wp)
        _orientation_jacobian(robot, self, self._goal[3:], self.orientation, J[3:], wr)

    def error_writer(self, robot: Robot, e: FloatArray) -> ErrorWriter:
        if self.offset is None and self.orientation == "axes":
            return _pose_axes_error(self, robot, e)
        return partial(self.write_error, robot, e)

    def jacobian_writer(self, robot: Robot, J: FloatArray) -> JacobianWriter:
        if self.offset is None and self.orientation == "axes":
            return _pose_axes_jacobian(self, robot, J)
        return partial(self.write_jacobian, robot, J)


def _pose_axes_error(task: PoseTask, robot: Robot, e: FloatArray) -> ErrorWriter:
    """The error writer of a two-axis pose task on a frame's origin: ``e = [w_p (p - p_g);
    w_r (r_x - r_x^g); w_r (r_y - r_y^g)]`` (:func:`robot_ik.ik.kernel.pose_axes_error`,
    one compiled call on views of the frame's pose and of the goal)."""
    v = robot.frame_view(task.frame or "")
    pos, rot = v.position, v.rotation
    goal = task._goal[:12]  # a view: set_target writes the goal in place
    error = kernel.pose_axes_error
    kept = (-1.0, -1.0, 0.0, 0.0)  # (weight, omega, w_p, w_r)

    def write() -> tuple[float, float]:
        nonlocal kept
        if kept[0] != task._weight or kept[1] != task._omega:
            kept = (task._weight, task._omega, *task._weights())
        out: tuple[float, float] = error(pos, rot, goal, kept[2], kept[3], e)
        return out

    return write


def _pose_axes_jacobian(task: PoseTask, robot: Robot, J: FloatArray) -> JacobianWriter:
    """The Jacobian writer of a two-axis pose task on a frame's origin: the frame's 6 × nv
    Jacobian from MuJoCo, then ``[w_p J_p; w_r K(R) J_ω]``
    (:func:`robot_ik.ik.kernel.pose_axes_jacobian`)."""
    v = robot.frame_view(task.frame or "")
    rot = v.rotation
    J6 = np.zeros((6, robot.nv))
    Jp, Jr = J6[:3], J6[3:]
    kept = (-1.0, -1.0, 0.0, 0.0)  # (weight, omega, w_p, w_r)
    f = v.frame
    jac = partial(mujoco.mj_jacSite if f.kind == "site" else mujoco.mj_jacBody, v.model, v.data)
    fid = f.id
    weigh = kernel.pose_axes_jacobian

    def write() -> None:
        nonlocal kept
        if kept[0] != task._weight or kept[1] != task._omega:
            kept = (task._weight, task._omega, *task._weights())
        jac(Jp, Jr, fid)
        weigh(J6, rot, kept[2], kept[3], J)

    return write


class PostureTask(Task):
    """Stay near a natural pose: ``e_i = √α_i (θ_i ⊖ θ_natural,i)`` over the dofs.

    For hinge and slide joints ``θ ⊖ θ_natural`` is the plain difference; for ball and
    free joints it is MuJoCo's tangent difference (``Robot.difference``), with the exact
    Jacobian ``J_r⁻¹`` on the rotational part.

    Args:
        target: natural pose (nq,), default the robot's ``q_neutral`` when bound.
        gains: α_i ≥ 0: a scalar for every dof, an array (nv,), or ``{joint name: gain}``
            (other joints get 0).
        weight: row weight (≥ 0).
    """

    def __init__(
        self,
        target: ArrayLike | None = None,
        *,
        gains: float | ArrayLike | Mapping[str, float] = 1.0,
        weight: float = 1.0,
    ) -> None:
        self.target = (
            None if target is None else _finite_vector(target, np.size(target), "posture target")
        )
        self.gains = gains
        self.weight = check_weight(weight)
        self._dim: int | None = None

    @property
    def dim(self) -> int:
        if self._dim is None:
            raise InputError("a PostureTask's size is known once it is bound to a robot")
        return self._dim

    def set_target(self, target: ArrayLike) -> None:
        """Change the natural pose (nq,) in place."""
        arr = _finite_vector(target, np.size(target), "posture target")
        if self.target is None or self.target.shape != arr.shape:
            self.target = arr
        else:
            self.target[:] = arr

    def bind(self, robot: Robot) -> None:
        if self.target is None:
            self.target = robot.q_neutral
        self.target = robot.check_q(self.target, name="posture target")
        self.gain_vector(robot)
        self._dim = robot.nv

    def dofs(self, robot: Robot) -> set[int]:
        return {int(i) for i in np.flatnonzero(self.gain_vector(robot))}

    def gain_vector(self, robot: Robot) -> FloatArray:
        """The per-dof gains α (nv,) for ``robot``."""
        g = self.gains
        if isinstance(g, Mapping):
            out = np.zeros(robot.nv)
            for name, v in g.items():
                jt = robot.joint(name)
                out[jt.dof_adr : jt.dof_adr + jt.nv] = check_weight(v, f"gain of joint {name!r}")
            return out
        arr = np.array(g, dtype=float)
        if arr.ndim == 0:
            return np.full(robot.nv, check_weight(float(arr), "posture gain"))
        arr = _finite_vector(arr, robot.nv, "posture gains")
        if (arr < 0).any():
            raise InputError(f"posture gains must be >= 0, got {arr.tolist()}")
        return arr

    def _rows(self, robot: Robot) -> tuple[FloatArray, list[slice]]:
        """``√α · weight`` (nv,) and the dof slices of the rotational parts of ball and
        free joints that carry a gain (kept while the robot, gains and weight stay)."""
        kept = self.__dict__.get("_rows_state")
        if kept is not None:
            k_robot, k_gains, k_weight = kept[0]
            if k_robot is robot and k_gains is self.gains and k_weight == self._weight:
                return kept[1], kept[2]
        key = (robot, self.gains, self._weight)
        sq = np.sqrt(self.gain_vector(robot)) * self._weight
        blocks = [
            slice(jt.dof_adr + (3 if jt.type == "free" else 0), jt.dof_adr + jt.nv)
            for jt in robot.joints
            if jt.type in ("ball", "free")
        ]
        # A block without gain has zero rows whatever its J_r⁻¹ (a free base left alone).
        blocks = [b for b in blocks if np.any(sq[b] != 0.0)]
        self.__dict__["_rows_state"] = (key, sq, blocks)
        return sq, blocks

    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        if self.target is None or self.target.shape != (robot.nq,):
            self.bind(robot)
        sq, _ = self._rows(robot)
        mujoco.mj_differentiatePos(robot.model, e, 1.0, self.target, robot.data.qpos)
        np.multiply(e, sq, out=e)
        return 0.0, 0.0

    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        sq, blocks = self._rows(robot)
        J[:] = 0.0
        J.reshape(-1)[:: robot.nv + 1] = sq
        if blocks:
            d = np.empty(robot.nv)
            mujoco.mj_differentiatePos(robot.model, d, 1.0, self.target, robot.data.qpos)
            for b in blocks:
                J[b, b] = sq[b, None] * so3_jacobian_inverse(d[b], 1.0)

    def error_writer(self, robot: Robot, e: FloatArray) -> ErrorWriter:
        m, qpos, diff, mul = robot.model, robot.data.qpos, mujoco.mj_differentiatePos, np.multiply

        def write() -> tuple[float, float]:
            target = self.target
            if target is None or target.shape != (robot.nq,):
                self.bind(robot)
                target = self.target
            sq, _ = self._rows(robot)
            diff(m, e, 1.0, target, qpos)
            mul(e, sq, out=e)
            return 0.0, 0.0

        return write

    def jacobian_writer(self, robot: Robot, J: FloatArray) -> JacobianWriter:
        written: list[object] = [None]  # the rows last written while they stay constant

        def write() -> None:
            sq, blocks = self._rows(robot)
            if blocks or written[0] is not sq:  # the diagonal rows: rewritten on a change
                self.write_jacobian(robot, J)
                written[0] = None if blocks else sq

        return write
