"""An IK task that points robot links along the person's limb directions.

The yardstick's limb-direction error (:mod:`robot_ik.retarget.quality`) is the angle
between a human segment and the robot's link-to-link direction between two keypoints.
Position targets drive it only through the robot's own proportions; this task drives it
directly. For segments ``s`` from point ``a_s`` to point ``b_s`` (a robot frame, or a
point on its body) with ``d_s = p_b - p_a`` and ``n_s = d_s / ‖d_s‖``, and unit goal
directions ``u_s``::

    e_s = w (n_s - u_s)                     ‖e_s‖ = 2 w sin(θ_s / 2) ≈ w θ_s
    ∂e_s/∂q = w (I - n_s n_sᵀ) (J_b - J_a) / ‖d_s‖

with ``J_a``, ``J_b`` the Jacobians of the points as points of their bodies (``mj_jac``);
the error is scale-free, so one weight suits a 0.5 m and a 1.3 m robot. It is the
direction term of the keypoint-direction objectives of motion retargeting (e.g. the
bone-direction losses of Aberman et al. 2020, "Skeleton-aware networks for deep motion
retargeting"), here as least-squares rows beside the position keypoints.

All segments are one task: every distinct end point's Jacobian is computed once per
evaluation (an elbow ends the upper arm and starts the forearm). The error needs only
the points' positions; their Jacobians are computed when the solver asks for the
Jacobian (not on the trial points of a line search). The arithmetic of both is compiled
(:func:`robot_ik.ik.kernel.direction_error`, :func:`~robot_ik.ik.kernel.direction_jacobian`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
from robot_ik.ik import kernel
from robot_ik.ik.tasks import ErrorWriter, JacobianWriter, Task
from robot_ik.robot import Robot

FloatArray = NDArray[np.float64]
Point = tuple[str, Sequence[float] | None]  # a frame and an optional offset in its axes [m]

__all__ = ["DirectionTask"]


class DirectionTask(Task):
    """Point each segment's link-to-link direction along a goal direction (see the
    module docstring).

    Args:
        segments: ``((start, end), ...)`` point pairs, each point a frame name and an
            optional offset in the frame's axes [m].
        weight: row weight (≥ 0).
        scales: a factor (≥ 0) per segment on its rows (default all 1).

    Raises:
        InputError: no segments, a segment from a point to itself, a bad weight or
            bad scales.
    """

    def __init__(
        self,
        segments: Sequence[tuple[Point, Point]],
        *,
        weight: float = 1.0,
        scales: Sequence[float] | None = None,
    ) -> None:
        if not segments:
            raise InputError("a direction task needs at least one segment")
        if not (math.isfinite(weight) and weight >= 0):
            raise InputError(f"weight must be a finite number >= 0, got {weight!r}")
        points: list[tuple[str, tuple[float, ...] | None]] = []
        ends = []
        for a, b in segments:
            pa = (a[0], None if a[1] is None else tuple(float(x) for x in a[1]))
            pb = (b[0], None if b[1] is None else tuple(float(x) for x in b[1]))
            if pa == pb:
                raise InputError(f"segment from {pa} to itself has no direction")
            for p in (pa, pb):
                if p not in points:
                    points.append(p)
            ends.append((points.index(pa), points.index(pb)))
        sc = np.ones(len(ends)) if scales is None else np.asarray(scales, dtype=np.float64)
        if sc.shape != (len(ends),) or not (np.all(np.isfinite(sc)) and np.all(sc >= 0)):
            raise InputError(
                f"scales must be {len(ends)} finite numbers >= 0 (one per segment); got {scales!r}"
            )
        self.scales = sc
        self.points = tuple(points)
        self._ends = np.array(ends, dtype=int)
        self.weight = float(weight)
        self.frame = None
        self._goal = np.zeros((len(ends), 3))
        self._active = np.zeros(len(ends), dtype=bool)

    @property
    def dim(self) -> int:
        return 3 * len(self._ends)

    @property
    def num_segments(self) -> int:
        """Number of segments (rows ``3 s .. 3 s + 2`` are segment ``s``)."""
        return len(self._ends)

    def set_target(self, directions: ArrayLike) -> None:
        """Goal directions ``(S, 3)`` (any length; normalized here). A segment whose
        direction is zero or not finite gets zero rows until a good one is given.

        Raises:
            InputError: the wrong shape.
        """
        u = np.asarray(directions, dtype=np.float64)
        if u.shape != self._goal.shape:
            raise InputError(
                f"directions must have shape {self._goal.shape} (one per segment); got {u.shape}"
            )
        norm = np.linalg.norm(u, axis=1)
        ok = np.isfinite(norm) & (norm > 1e-9)
        if ok.all():  # the usual case: one division, no masked copies
            np.divide(u, norm[:, None], out=self._goal)
        else:
            self._goal[ok] = u[ok] / norm[ok, None]
        self._active = ok

    def bind(self, robot: Robot) -> None:
        for f, _ in self.points:
            robot.frame(f)  # an unknown frame raises, listing the frames

    def dofs(self, robot: Robot) -> set[int]:
        """The dofs that move any of the segments' points."""
        out: set[int] = set()
        for f, _ in self.points:
            out |= set(robot.frame_dofs(f))
        return out

    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        return self.error_writer(robot, e)()

    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        self.jacobian_writer(robot, J)()

    def error_writer(self, robot: Robot, e: FloatArray) -> ErrorWriter:
        sc = self._scratch_for(robot)
        data = robot.data
        bodies, local, P, n, length = sc.bodies, sc.local, sc.P, sc.n, sc.length
        ends, goal = self._ends, self._goal
        body_points, rows = kernel.body_points, kernel.direction_error

        def write() -> tuple[float, float]:
            body_points(data.xpos, data.xmat, bodies, local, P)
            rows(P, ends, goal, self._active, sc.weights(), n, length, e)
            return 0.0, 0.0

        return write

    def jacobian_writer(self, robot: Robot, J: FloatArray) -> JacobianWriter:
        sc = self._scratch_for(robot)
        m, data = robot.model, robot.data
        n, length, JP, ends, P, bodies = sc.n, sc.length, sc.JP, self._ends, sc.P, sc.bodies
        rootid, chains = np.asarray(m.body_rootid, dtype=np.int64), robot.dof_chains
        jacobians, rows = kernel.point_jacobians, kernel.direction_jacobian

        def write() -> None:  # the Jacobians of the points of the last error
            jacobians(data.cdof, data.subtree_com, rootid, chains, bodies, P, JP)
            rows(JP, ends, n, length, sc.weights(), self._active, J)

        return write

    def _scratch_for(self, robot: Robot) -> _Scratch:
        """The buffers the error and Jacobian writers share for ``robot`` (made on first
        use)."""
        return self.scratch_for(robot, lambda: _Scratch(robot, self))


class _Scratch:
    """What a direction task's two writers share for one robot: each point's body and
    its place on it, the points' positions and Jacobians, the segments' unit directions
    and lengths."""

    def __init__(self, robot: Robot, task: DirectionTask) -> None:
        self.robot, self.task = robot, task
        placed = [robot.point_on_body(f, o) for f, o in task.points]
        n_pts, n_seg, nv = len(placed), task.num_segments, robot.nv
        self.bodies = np.array([b for b, _ in placed], dtype=np.int64)
        self.local = np.array([c for _, c in placed])
        self.P = np.zeros((n_pts, 3))
        self.JP = np.zeros((n_pts, 3, nv))
        self.n = np.zeros((n_seg, 3))
        self.length = np.ones(n_seg)
        self._weights: tuple[float, FloatArray, FloatArray] = (-1.0, task.scales, task.scales)

    def weights(self) -> FloatArray:
        """``(S,)`` the weight and the per-segment scales, folded into one factor (read
        live, recomputed when either changed)."""
        w, scales, out = self._weights
        task = self.task
        if w != task.weight or scales is not task.scales:
            out = task.weight * task.scales
            self._weights = (task.weight, task.scales, out)
        return out
