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
evaluation (an elbow ends the upper arm and starts the forearm).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
from robot_ik.ik.tasks import Writer, WriterTask
from robot_ik.robot import Robot

FloatArray = NDArray[np.float64]
Point = tuple[str, Sequence[float] | None]  # a frame and an optional offset in its axes [m]

__all__ = ["DirectionTask"]


class DirectionTask(WriterTask):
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

    def make_writer(self, robot: Robot, e: FloatArray, J: FloatArray) -> Writer:
        m, data = robot.model, robot.data
        frames = [robot.frame(f) for f, _ in self.points]
        n_pts, nv = len(frames), robot.nv
        sites = [k for k, fr in enumerate(frames) if fr.kind == "site"]
        bodies = [k for k, fr in enumerate(frames) if fr.kind != "site"]
        site_cols, site_ids = np.array(sites, int), np.array([frames[k].id for k in sites], int)
        body_cols, body_ids = np.array(bodies, int), np.array([frames[k].id for k in bodies], int)
        offsets = np.array([(0.0, 0.0, 0.0) if o is None else o for _, o in self.points])
        off_cols = np.flatnonzero(np.any(offsets != 0.0, axis=1))
        jac_bodies = [fr.body_id for fr in frames]
        P = np.zeros((n_pts, 3))
        R = np.zeros((n_pts, 9))
        JP = np.zeros((n_pts, 3, nv))
        a, b = self._ends[:, 0], self._ends[:, 1]
        dJ = np.zeros((len(a), 3, nv))
        # The weight and the per-segment scales on every row, folded into one factor.
        row_w = (self.weight * self.scales)[:, None]
        E = e.reshape(-1, 3)
        JS = J.reshape(-1, 3, nv)
        views = np.shares_memory(E, e) and np.shares_memory(JS, J)
        if not views:  # buffers that do not reshape in place: write through copies
            E, JS = np.zeros((len(a), 3)), np.zeros((len(a), 3, nv))
        eye = np.eye(3)
        mj_jac = mujoco.mj_jac
        rows = [P[k] for k in range(n_pts)]  # views: no row indexing per call
        jacs = [JP[k] for k in range(n_pts)]

        def write() -> tuple[float, float]:
            if len(site_cols):
                P[site_cols] = data.site_xpos[site_ids]
                R[site_cols] = data.site_xmat[site_ids]
            if len(body_cols):
                P[body_cols] = data.xpos[body_ids]
                R[body_cols] = data.xmat[body_ids]
            if len(off_cols):
                P[off_cols] += np.einsum(
                    "kij,kj->ki", R[off_cols].reshape(-1, 3, 3), offsets[off_cols]
                )
            for k in range(n_pts):
                mj_jac(m, data, jacs[k], None, rows[k], jac_bodies[k])
            d = P[b] - P[a]
            length = np.maximum(np.sqrt(np.einsum("ij,ij->i", d, d)), 1e-9)
            n = d / length[:, None]
            np.subtract(n, self._goal, out=E)
            np.multiply(E, row_w, out=E)
            proj = eye - n[:, :, None] * n[:, None, :]
            proj *= (row_w[:, 0] / length)[:, None, None]
            np.subtract(JP.take(b, axis=0), JP.take(a, axis=0), out=dJ)
            np.matmul(proj, dJ, out=JS)
            off_rows = ~self._active
            if off_rows.any():
                E[off_rows] = 0.0
                JS[off_rows] = 0.0
            if not views:
                e[:] = E.reshape(-1)
                J[:] = JS.reshape(-1, nv)
            return 0.0, 0.0

        return write
