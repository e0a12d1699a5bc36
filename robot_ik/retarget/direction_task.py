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
Jacobian (not on the trial points of a line search).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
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
        P, R, n, length, E = sc.P, sc.R, sc.n, sc.length, sc.E
        site_cols, site_ids, body_cols, body_ids = sc.sites
        off_cols, offsets = sc.off_cols, sc.offsets
        a, b = self._ends[:, 0], self._ends[:, 1]

        def write() -> tuple[float, float]:
            row_w = sc.row_w  # weight and scales, read live
            if len(site_cols):
                P[site_cols] = data.site_xpos[site_ids]
            if len(body_cols):
                P[body_cols] = data.xpos[body_ids]
            if len(off_cols):  # points off their frames' origins: their frames' axes too
                if len(site_cols):
                    R[site_cols] = data.site_xmat[site_ids]
                if len(body_cols):
                    R[body_cols] = data.xmat[body_ids]
                P[off_cols] += np.einsum(
                    "kij,kj->ki", R[off_cols].reshape(-1, 3, 3), offsets[off_cols]
                )
            d = P[b] - P[a]
            length[:] = np.maximum(np.sqrt(np.einsum("ij,ij->i", d, d)), 1e-9)
            np.divide(d, length[:, None], out=n)
            np.subtract(n, self._goal, out=E)
            np.multiply(E, row_w, out=E)
            E[~self._active] = 0.0
            e[:] = E.reshape(-1)
            return 0.0, 0.0

        return write

    def jacobian_writer(self, robot: Robot, J: FloatArray) -> JacobianWriter:
        sc = self._scratch_for(robot)
        m, data, nv = robot.model, robot.data, robot.nv
        n, length, JP, dJ = sc.n, sc.length, sc.JP, sc.dJ
        a, b = self._ends[:, 0], self._ends[:, 1]
        rows = [sc.P[k] for k in range(len(JP))]  # views: no row indexing per call
        jacs = [JP[k] for k in range(len(JP))]
        point_bodies = sc.jac_bodies
        JS = J.reshape(-1, 3, nv)
        views = np.shares_memory(JS, J)
        if not views:  # a buffer that does not reshape in place: write through a copy
            JS = np.zeros((len(a), 3, nv))
        eye, mj_jac = np.eye(3), mujoco.mj_jac

        def write() -> None:
            for k, body in enumerate(point_bodies):  # the points of the last error
                mj_jac(m, data, jacs[k], None, rows[k], body)
            proj = eye - n[:, :, None] * n[:, None, :]
            proj *= (sc.row_w[:, 0] / length)[:, None, None]
            np.subtract(JP.take(b, axis=0), JP.take(a, axis=0), out=dJ)
            np.matmul(proj, dJ, out=JS)
            JS[~self._active] = 0.0
            if not views:
                J[:] = JS.reshape(-1, nv)

        return write

    def _scratch_for(self, robot: Robot) -> _Scratch:
        """The buffers the error and Jacobian writers share for ``robot`` (made on first
        use)."""
        sc: _Scratch | None = self.__dict__.get("_scratch")
        if sc is None or sc.robot is not robot:
            sc = _Scratch(robot, self)
            self.__dict__["_scratch"] = sc
        return sc


class _Scratch:
    """What a direction task's two writers share for one robot: the points' positions
    and Jacobians, the segments' unit directions and lengths, and the index arrays."""

    def __init__(self, robot: Robot, task: DirectionTask) -> None:
        self.robot, self.task = robot, task
        frames = [robot.frame(f) for f, _ in task.points]
        n_pts, n_seg, nv = len(frames), task.num_segments, robot.nv
        sites = [k for k, fr in enumerate(frames) if fr.kind == "site"]
        bodies = [k for k, fr in enumerate(frames) if fr.kind != "site"]
        self.sites = (
            np.array(sites, int),
            np.array([frames[k].id for k in sites], int),
            np.array(bodies, int),
            np.array([frames[k].id for k in bodies], int),
        )
        self.offsets = np.array([(0.0, 0.0, 0.0) if o is None else o for _, o in task.points])
        self.off_cols = np.flatnonzero(np.any(self.offsets != 0.0, axis=1))
        self.jac_bodies = [fr.body_id for fr in frames]
        self.P = np.zeros((n_pts, 3))
        self.R = np.zeros((n_pts, 9))
        self.JP = np.zeros((n_pts, 3, nv))
        self.dJ = np.zeros((n_seg, 3, nv))
        self.n = np.zeros((n_seg, 3))
        self.length = np.ones(n_seg)
        self.E = np.zeros((n_seg, 3))

    @property
    def row_w(self) -> FloatArray:
        """``(S, 1)`` the weight and the per-segment scales, folded into one factor."""
        return (self.task.weight * self.task.scales)[:, None]
