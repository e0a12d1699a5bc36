"""The retargeter: human frames -> robot targets -> per-frame IK, with contacts.

Per frame:

1. filter the human input (offline: zero-phase Butterworth on positions and, after
   quaternion sign continuity, on rotations; live: One Euro), never on Euler channels;
2. build the targets (:mod:`robot_ik.retarget.targets`): a pose of the robot's own
   proportions, its root scaled and its lowest foot on the floor;
3. foot contacts (floating-base robots): a foot whose sole target is near the floor and
   slow is *in contact* (with hysteresis); while it is, its targets are pinned to the
   touchdown position with the sole flat (no skating), and no foot target is ever
   below the floor (no penetration);
4. IK with :func:`robot_ik.ik.prepare_solve` on a problem built once
   (:func:`robot_ik.ik.build_problem`) whose task objects are re-targeted every frame
   (``set_target``), warm-started from the previous frame, with a posture task on the
   unmapped / twist-prone joints (hip yaw, head) against waist twisting;
5. joint velocity limits: a frame whose solution would move a joint faster than
   ``velocity_limit`` is solved again from the previous frame as a box-constrained least
   squares step (:mod:`robot_ik.retarget.boxlsq`), every joint inside its speed box; and,
   on a floating base, a pose whose foot ends below the floor is lifted onto it.

:meth:`Retargeter.retarget` does a whole clip into a
:class:`~robot_ik.retarget.trajectory.Trajectory`; :meth:`Retargeter.step` does one live
frame and keeps its state (filters, contacts, warm start) between calls.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
from robot_ik.ik import (
    METHODS,
    IKResult,
    OrientationTask,
    PoseTask,
    PositionTask,
    PostureTask,
    Task,
    build_problem,
    kernel,
    method_options,
    prepare_solve,
)
from robot_ik.ik.collision import (
    CollisionAvoidanceTask,
    default_pairs,
    pair_margins,
    pairs_between,
)
from robot_ik.ik.tasks import StackedPositionTask
from robot_ik.mocap.filters import (
    OneEuroFilter,
    QuaternionOneEuroFilter,
    butterworth,
    smooth_rotations,
)
from robot_ik.retarget.boxlsq import box_lsq, spd_solve
from robot_ik.retarget.calibrate import Calibration, floor_track, yaw_matrix
from robot_ik.retarget.direction_task import DirectionTask
from robot_ik.retarget.human import HumanMotion
from robot_ik.retarget.mapping import RetargetMap
from robot_ik.retarget.quality import SoleGeometry, limb_segments
from robot_ik.retarget.sparse import TemporalInputs
from robot_ik.retarget.targets import build_targets
from robot_ik.retarget.trajectory import Flag, Trajectory
from robot_ik.robot import Robot

if TYPE_CHECKING:
    from robot_ik.mocap.motion import Motion

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
Solve = Callable[[FloatArray], IKResult]
FilterMode = Literal["auto", "none", "butterworth", "one_euro"]
FILTER_MODES = ("auto", "none", "butterworth", "one_euro")

__all__ = [
    "FILTER_MODES",
    "RetargetReport",
    "RetargetResult",
    "Retargeter",
    "foot_skate",
]


@dataclass(frozen=True)
class RetargetReport:
    """Summary of a retargeted clip (the CLI's ``--json`` keys).

    Attributes:
        frames: frames retargeted.
        seconds: wall time of the retargeting (targets, filters, IK) [s], start-up
            (loading, calibration, building tasks) excluded.
        fps: ``frames / seconds``.
        mean_error_m: mean over frames of the mean keypoint position error [m].
        max_error_m: largest per-frame mean keypoint error [m].
        limit_violations: frames with a joint outside its limits.
        foot_skate_mps: mean horizontal speed of a foot held in contact [m/s]
            (0 without feet).
    """

    frames: int
    seconds: float
    fps: float
    mean_error_m: float
    max_error_m: float
    limit_violations: int
    foot_skate_mps: float

    def as_dict(self) -> dict[str, float | int]:
        """The report as a plain dict (JSON keys)."""
        return {
            "frames": self.frames,
            "seconds": self.seconds,
            "fps": self.fps,
            "mean_error_m": self.mean_error_m,
            "max_error_m": self.max_error_m,
            "limit_violations": self.limit_violations,
            "foot_skate_mps": self.foot_skate_mps,
        }


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """A retargeted clip with what it was measured against.

    Attributes:
        trajectory: the joint trajectory (and free-base poses).
        report: the summary.
        targets: ``(F, K, 3)`` the position targets after contacts [m].
        positions: ``(F, K, 3)`` the robot's keypoint frame positions reached [m].
        contacts: ``(F, n_feet)`` contact state of each mapped foot.
    """

    trajectory: Trajectory
    report: RetargetReport
    targets: FloatArray
    positions: FloatArray
    contacts: NDArray[np.bool_]


def foot_skate(
    positions: FloatArray, contacts: NDArray[np.bool_], foot_columns: list[int], dt: float
) -> float:
    """Mean horizontal speed [m/s] of feet over frame pairs where they are held.

    Args:
        positions: ``(F, K, 3)`` robot keypoint positions [m].
        contacts: ``(F, n_feet)`` contact states.
        foot_columns: the keypoint column of each foot's sole.
        dt: frame time [s].
    """
    speeds = []
    for i, c in enumerate(foot_columns):
        held = contacts[1:, i] & contacts[:-1, i]
        if held.any():
            v = np.linalg.norm(np.diff(positions[:, c, :2], axis=0), axis=-1) / dt
            speeds.append(v[held])
    if not speeds:
        return 0.0
    return float(np.concatenate(speeds).mean())


def _frame_array_getter(
    robot: Robot, points: tuple[tuple[str, tuple[float, float, float] | None], ...]
) -> Callable[[], FloatArray]:
    """A function returning ``(K, 3)`` current positions of the keypoint points (a frame
    and an optional offset in its axes [m]) from ``robot.data``."""
    placed = [robot.point_on_body(f, off) for f, off in points]
    bodies = np.array([b for b, _ in placed], dtype=np.int64)
    local = np.array([c for _, c in placed]).reshape(-1, 3)
    out = np.zeros((len(points), 3))
    data, gather = robot.data, kernel.body_points

    def get() -> FloatArray:
        gather(data.xpos, data.xmat, bodies, local, out)
        return out

    return get


def contact_thresholds(robot: Robot, mapping: RetargetMap) -> tuple[float, float, float, float]:
    """``(height, speed, release_height, release_speed)`` of the contact detector [m, m/s]:
    the mapping's ``[contact]`` values, or, where it leaves them out, fractions of the
    robot's foot length ``L`` (the extent of the sole body's collision geoms along its
    forward axis): ``0.25 L``, ``1.2 L/s``, ``0.35 L``, ``2.5 L/s``; so the same
    defaults suit a 0.5 m and a 1.3 m humanoid."""
    c = mapping.contact
    L = 0.1
    if mapping.feet:
        kp = mapping.keypoint(mapping.feet[0].frame)
        L = foot_length(robot, kp.frame) or L
    return (
        c.height if c.height is not None else 0.25 * L,
        c.speed if c.speed is not None else 1.2 * L,
        c.release_height if c.release_height is not None else 0.35 * L,
        c.release_speed if c.release_speed is not None else 2.5 * L,
    )


def foot_length(robot: Robot, frame: str) -> float | None:
    """Extent [m] along the frame's x axis of the collision geoms of the frame's body
    (``None`` without any): the robot's foot length for a sole frame."""
    m = robot.model
    f = robot.frame(frame)
    robot.forward(robot.q_neutral)
    R = robot.current_position_rotation(f)[1]
    xs = []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != f.body_id or not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        Rg = robot.data.geom_xmat[g].reshape(3, 3)
        for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
            w = robot.data.geom_xpos[g] + Rg @ (c + corner * h)
            xs.append(float(R[:, 0] @ w))
    return (max(xs) - min(xs)) if xs else None


_FREEZE_TIME = 0.1  # [s] a held leg fades out of the collision avoidance over this
# Margin of the pairs on one leg (an ankle against its hip in a deep squat), as a
# fraction of the mapping's: enough to stop a contact, too small to hold a bent knee.
_SAME_LEG_MARGIN = 0.25
_LEG_PENETRATION_GAIN = 40.0  # slope of a leg pair's row 5 mm into contact (see _collision_task)
_ARM_PENETRATION_GAIN = 5.0  # the same for the other pairs (an arm against anything)


class Retargeter:
    """Retarget human motion onto a robot, offline (:meth:`retarget`) or live (:meth:`step`).

    Args:
        robot: the robot (the retargeter runs its forward kinematics; give it its own
            :meth:`Robot.copy` if another thread uses the same one).
        mapping: the mapping.
        calibration: made with :func:`robot_ik.retarget.calibrate.calibrate` for this
            robot and mapping.
        method: IK method (default: the mapping's ``[ik] method``).
        max_iter: IK iterations per frame (default: the mapping's).
        filter: ``"auto"`` (Butterworth offline, One Euro live), ``"butterworth"``,
            ``"one_euro"`` or ``"none"``.
        velocity_limit: joint speed bound [rad/s] (default: the mapping's), one number
            or one per joint of :attr:`joint_names` (e.g. the servos' no-load speeds).
        contacts: handle foot contacts (only where the mapping has feet).
        collisions: avoid self-collisions in the IK (default: the mapping's
            ``[collision] enabled``); a distance task on the mapping's pairs or the
            model's defaults (:mod:`robot_ik.ik.collision`).
        dt: frame time of live frames without time stamps [s].
        floor_window: offline, the floor is the lowest human foot over a sliding window
            of this length [s] (a captured floor is rarely level over a whole clip);
            0 uses the calibration's single floor height, as live frames do.
        refine_iter: Gauss-Newton steps that replace a too-fast frame: from the previous
            frame, inside the speed bounds, solved exactly as a box-constrained least
            squares problem (0: only scale the too-fast step down as a whole). Against
            scaling, on CMU 131_01 onto op3 it lowered the keypoint error from 21.5 to
            16.7 mm and the foot skate from 18.7 to 6.9 mm/s (measured before the feet
            were levelled; see benchmarks/retarget_bench.py for current figures). One
            step is not enough where a collision row is steep (two geoms in contact):
            on the CMU hop onto op3, 1 step left 163 frames with the knees in each
            other, 3 steps 4 (with rows 10 times steeper at contact).
        pos_tol: IK position tolerance [m].
        rot_tol: IK orientation tolerance [rad].
        balance: ``"com"`` or ``"zmp"`` to keep the robot balanced
            (:mod:`robot_ik.retarget.balance`); None for none.
        settle_tol: a frame whose targets are not all met within ``pos_tol`` /
            ``rot_tol`` is still converged when one more Gauss-Newton step would lower
            its cost by at most this fraction (the optimum of targets the robot cannot
            meet at once); others are flagged NOT_CONVERGED.
        keypoints: names of the mapping's keypoints to track (default all); the others
            get no task,
            and feet without one no contacts (sparse tracking,
            :mod:`robot_ik.retarget.sparse`).
        extra_tasks: tasks added to every frame's problem in place of the mapping's
            posture task (e.g. a :class:`~robot_ik.ik.StyleTask`).
        direction_weight: weight of the limb-direction task
            (:class:`~robot_ik.retarget.direction_task.DirectionTask`: the robot's
            upper arms, forearms, thighs, shanks and trunk along the person's, the
            segments of :func:`~robot_ik.retarget.quality.limb_segments`), on a
            floating-base robot; default: the mapping's ``[direction] weight``; 0: none.
            The bundled humanoid mappings set it (benchmarks/retarget_bench.py has the
            figures with and without it).

    Raises:
        InputError: an unknown method or filter, or a calibration of another robot.
    """

    def __init__(
        self,
        robot: Robot,
        mapping: RetargetMap,
        calibration: Calibration,
        *,
        method: str | None = None,
        max_iter: int | None = None,
        filter: FilterMode = "auto",
        velocity_limit: float | ArrayLike | None = None,
        contacts: bool = True,
        collisions: bool | None = None,
        dt: float = 1.0 / 120.0,
        floor_window: float = 1.0,
        refine_iter: int = 3,
        pos_tol: float = 2e-3,
        rot_tol: float = 5e-2,
        balance: str | None = None,
        settle_tol: float = 1e-2,
        keypoints: Collection[str] | None = None,
        extra_tasks: Sequence[Task] = (),
        direction_weight: float | None = None,
    ) -> None:
        if calibration.robot != robot.name or len(calibration.parent) != len(mapping.keypoints):
            raise InputError(
                f"the calibration was made for robot {calibration.robot!r} with "
                f"{len(calibration.parent)} keypoints; this is {robot.name!r} with "
                f"{len(mapping.keypoints)}"
            )
        self.method = method or mapping.method
        if self.method not in METHODS:
            raise InputError(f"unknown IK method {self.method!r}; methods: {', '.join(METHODS)}")
        if filter not in FILTER_MODES:
            raise InputError(f"unknown filter {filter!r}; filters: {', '.join(FILTER_MODES)}")
        self.robot = robot
        self.mapping = mapping
        self.calibration = calibration
        self.filter: FilterMode = filter
        self.max_iter = int(max_iter or mapping.max_iter)
        self.velocity_limit: float | FloatArray = self._checked_velocity_limit(velocity_limit)
        self.dt = float(dt)
        self.floor_window = float(floor_window)
        self.refine_iter = int(refine_iter)
        self.pos_tol, self.rot_tol = float(pos_tol), float(rot_tol)
        self.settle_tol = float(settle_tol)
        self.contacts_enabled = bool(contacts) and robot.has_floating_base and bool(mapping.feet)
        self.frames = mapping.names
        if keypoints is not None:
            for name in keypoints:
                mapping.keypoint(name)  # an unknown name raises, listing the mapping's names
            self.contacts_enabled &= all(f.frame in keypoints for f in mapping.feet)
        self._build_keypoint_tasks(keypoints)
        self.direction_task = self._direction_task(
            keypoints, mapping.direction_weight if direction_weight is None else direction_weight
        )
        self._setup_legs()
        self._build_problem(extra_tasks, collisions)
        # a style prior's temporal parts see each frame's targets and pose (sparse.py)
        self._temporal = TemporalInputs.of(
            extra_tasks,
            [
                kp.frame if keypoints is None or kp.name in keypoints else ""
                for kp in mapping.keypoints
            ],
        )
        self._balance = None
        if balance is not None:  # balance-aware retargeting (robot_ik.retarget.balance)
            from robot_ik.retarget.balance import BalanceHook

            self._balance = BalanceHook(robot, mapping, balance)
        free = [jt for jt in robot.joints if jt.type == "free"]
        self._base_adr: int | None = free[0].qpos_adr if free else None
        self._positions = _frame_array_getter(
            robot, tuple((kp.frame, kp.offset) for kp in mapping.keypoints)
        )
        self._setup_feet()
        self._setup_replanting()
        self.contact_thresholds = contact_thresholds(robot, mapping)
        self._foot_flag = {"left": Flag.CONTACT_LEFT, "right": Flag.CONTACT_RIGHT}
        self._rot_cols = np.array(
            sorted({int(c) for c in calibration.segment_index if c >= 0}), dtype=int
        )
        self._quat_buf = np.zeros((len(self._rot_cols), 4))
        self.joint_names = tuple(robot.joints[i].name for i in self._scalar_joint_ids())
        self.reset()

    def _checked_velocity_limit(
        self, velocity_limit: float | ArrayLike | None
    ) -> float | FloatArray:
        """The joint speed bound [rad/s]: the mapping's or the given one, checked."""
        vl = np.asarray(
            self.mapping.velocity_limit if velocity_limit is None else velocity_limit, float
        )
        if vl.ndim == 0 and not (vl > 0 and math.isfinite(vl)):
            raise InputError(f"velocity_limit must be > 0 [rad/s]; got {velocity_limit!r}")
        n_scalar = sum(jt.type in ("hinge", "slide") for jt in self.robot.joints)
        if vl.ndim and (vl.shape != (n_scalar,) or not (vl > 0).all()):
            raise InputError(
                f"velocity_limit must be one number or {n_scalar} numbers > 0 [rad/s] (one per "
                f"joint); got shape {vl.shape}"
            )
        return float(vl) if vl.ndim == 0 else vl

    def _build_keypoint_tasks(self, keypoints: Collection[str] | None) -> None:
        """One task per tracked keypoint: PositionTask, OrientationTask, or, with both,
        a PoseTask with the same objective (ω = w_p² / (w_p² + w_o²), weight
        √(w_p² + w_o²)): fewer tasks, so fewer rows and task calls per IK iteration.
        A foot's sole keypoint weighs at least the mapping's contact weight."""
        mapping, calibration = self.mapping, self.calibration
        foot_frames = {f.frame for f in mapping.feet} if self.contacts_enabled else set()
        self._pos_tasks: list[tuple[int, PositionTask]] = []
        self._ori_tasks: list[tuple[int, OrientationTask]] = []
        self._pose_tasks: list[tuple[int, PoseTask]] = []
        pos_cols: list[int] = []
        for k, kp in enumerate(mapping.keypoints):
            if keypoints is not None and kp.name not in keypoints:
                continue
            w = kp.position_weight
            if kp.name in foot_frames:
                w = max(w, mapping.contact.weight)
            wo = kp.orientation_weight
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, calibration.robot_rot[k].reshape(-1))
            if w > 0 and wo > 0:
                task = PoseTask(
                    kp.frame,
                    calibration.robot_pos[k],
                    quat,
                    omega=w * w / (w * w + wo * wo),
                    orientation="axes",
                    weight=math.sqrt(w * w + wo * wo),
                    offset=kp.offset,
                )
                self._pose_tasks.append((k, task))
                pos_cols.append(k)
            elif w > 0:
                pt = PositionTask(kp.frame, calibration.robot_pos[k], weight=w, offset=kp.offset)
                self._pos_tasks.append((k, pt))
                pos_cols.append(k)
            elif wo > 0:
                self._ori_tasks.append((k, OrientationTask(kp.frame, quat, form="axes", weight=wo)))
        if not pos_cols and not self._ori_tasks:
            raise InputError(f"{mapping.path}: no keypoint has a position or orientation weight")
        self._pos_cols = np.array(sorted(pos_cols), dtype=int)

    def _direction_task(
        self, keypoints: Collection[str] | None, weight: float
    ) -> DirectionTask | None:
        """The limb-direction task of the mapping's segments whose two keypoints are
        tracked (``None`` without any, or at weight 0); ``_dir_cols`` ``(S, 2)`` keeps
        the human columns of each segment's ends."""
        cal = self.calibration
        w = float(weight)
        if not (math.isfinite(w) and w >= 0):
            raise InputError(f"direction_weight must be a finite number >= 0; got {weight!r}")
        if w == 0.0 or not cal.floating:
            return None
        names = cal.capture_names
        ends, cols, scales = [], [], []
        for seg in limb_segments(self.mapping, names):
            if keypoints is not None and not set(seg.robot) <= set(keypoints):
                continue
            kps = [self.mapping.keypoint(n) for n in seg.robot]
            ends.append(((kps[0].frame, kps[0].offset), (kps[1].frame, kps[1].offset)))
            cols.append((names.index(seg.human[0]), names.index(seg.human[1])))
            scales.append(self.mapping.direction_scales.get(seg.kind, 1.0))
        if not ends:
            return None
        self._dir_cols = np.array(cols, dtype=int)
        return DirectionTask(ends, weight=w, scales=scales)

    def _human_directions(self, pos: FloatArray) -> FloatArray:
        """``(..., S, 3)`` the person's segment directions in the robot's world from
        human positions ``(..., N, 3)`` in capture coordinates."""
        c = self._dir_cols
        return np.asarray((pos[..., c[:, 1], :] - pos[..., c[:, 0], :]) @ self.calibration.A.T)

    def _build_problem(self, extra_tasks: Sequence[Task], collisions: bool | None) -> None:
        """The IK problem, built once (every frame only moves targets, bounds and the
        start): the keypoint tasks, ``extra_tasks`` or the mapping's posture task, and
        the self-collision task."""
        robot, mapping = self.robot, self.mapping
        gains: dict[str, float] = {}
        for jt in robot.joints:
            if jt.type in ("hinge", "slide"):
                gains[jt.name] = mapping.posture_gains.get(jt.name, mapping.posture_default_gain)
        for j in mapping.posture_gains:
            robot.joint(j)  # unknown names raise, listing the joints
        positions = [t for _, t in self._pos_tasks]
        # One task for the position keypoints: the same rows, one call per evaluation
        # (and one copy of a frame's goals).
        stacked = StackedPositionTask(positions) if len(positions) > 1 else None
        self._stacked_positions = stacked
        self._stacked_cols = np.array([k for k, _ in self._pos_tasks], dtype=np.int64)
        self._tasks: list[Task] = [
            *(t for _, t in self._pose_tasks),
            *([stacked] if stacked is not None else positions),
            *(t for _, t in self._ori_tasks),
        ]
        if self.direction_task is not None:
            self._tasks.append(self.direction_task)
        self._tasks += extra_tasks
        if mapping.posture_weight > 0 and gains and not extra_tasks:
            self._tasks.append(
                PostureTask(self.calibration.q_ref, gains=gains, weight=mapping.posture_weight)
            )
        self.collision_task = self._collision_task(
            mapping.collision.enabled if collisions is None else collisions
        )
        if self.collision_task is not None:
            self._tasks.append(self.collision_task)
        scalar = [jt for jt in robot.joints if jt.type in ("hinge", "slide")]
        self._scalar_q = np.array([jt.qpos_adr for jt in scalar], dtype=int)
        self._scalar_v = np.array([jt.dof_adr for jt in scalar], dtype=int)
        self._lower0 = robot.lower.copy()
        self._upper0 = robot.upper.copy()
        self._leg_ranges = [(self._lower0[qi], self._upper0[qi]) for qi in self._leg_qpos]
        # The finite ends of the ranges, against which a frame's q counts as clipped.
        self._clip_lo = self._lower0[np.isfinite(self._lower0)] + 1e-9
        self._clip_hi = self._upper0[np.isfinite(self._upper0)] - 1e-9
        self._clip_lo_q = np.flatnonzero(np.isfinite(self._lower0))
        self._clip_hi_q = np.flatnonzero(np.isfinite(self._upper0))
        self._problem = build_problem(robot, self._tasks, q0=self.calibration.q_ref)
        self._problem.keep_start_rows()  # for the bounded steps from the same start
        # One solve with a settle step where the method has one, else two solves.
        self._settle_step = "settle_tol" in method_options(self.method)
        # The prepared solves of the problem, per settings (:meth:`_solver`).
        self._solvers: dict[tuple[str, int, float, float, float | None], Solve] = {}

    def _setup_feet(self) -> None:
        """The mapped feet: their keypoint columns, the keypoints a held foot carries
        along, the sole geometry, the stance width and the human joints of each foot."""
        robot, mapping, calibration, frames = (
            self.robot,
            self.mapping,
            self.calibration,
            self.frames,
        )
        self._feet = [
            (i, f, frames.index(f.frame), [frames.index(p) for p in f.points])
            for i, f in enumerate(mapping.feet)
        ]
        # Keypoints a held foot carries along (the leg above the sole, below the hip):
        # the first one by the full pin offset, each next one by half of the previous.
        par = calibration.parent
        self._carry: dict[int, list[tuple[int, float]]] = {}
        for i, _, sole, _ in self._feet:
            carry, k, w = [], int(par[sole]), 1.0
            while k >= 0 and par[k] >= 0 and par[par[k]] >= 0:
                carry.append((k, w))
                k, w = int(par[k]), 0.5 * w
            self._carry[i] = carry
        # Per foot: the sole's up axis in its reference frame (row 2 of its rotation) and
        # its points relative to the sole in the reference pose (what a pin places).
        self._foot_refs = {
            i: (
                calibration.robot_rot[sole][2].copy(),
                calibration.robot_pos[pts] - calibration.robot_pos[sole],
            )
            for i, _, sole, pts in self._feet
        }
        self._point_cols = np.array(
            sorted({c for _, _, _, pts in self._feet for c in pts}), dtype=int
        )
        self._soles = SoleGeometry(robot, mapping) if self.contacts_enabled else None
        soles = [mapping.names.index(f.frame) for f in mapping.feet]
        self._stance_width = (
            float(np.linalg.norm(np.diff(calibration.robot_pos[soles, :2], axis=0)))
            if len(soles) == 2
            else 0.0
        )
        self._human_foot_cols = [
            np.unique(calibration.human_index[pts]) for _, _, _, pts in self._feet
        ]

    def _setup_replanting(self) -> None:
        """Each sole's own task writer, for :meth:`_replant`."""
        robot, mapping = self.robot, self.mapping
        by_col = {k: t for k, t in (*self._pose_tasks, *self._pos_tasks)}
        # Replanting corrects slips up to 5 mm (the task's error is weighted).
        self._replant_reach2 = (0.005 * max(mapping.contact.weight, 1.0)) ** 2
        # ... and leaves a sole within 0.01 mm of its pin as it is (no kinematics spent).
        self._replant_done2 = (1e-5 * max(mapping.contact.weight, 1.0)) ** 2
        # Each sole's own task, with its own buffers, for replanting (:meth:`_replant`).
        self._sole_writers: list[tuple[Callable[[], object], FloatArray, FloatArray] | None] = []
        for f in mapping.feet:
            t = by_col.get(mapping.names.index(f.frame))
            if t is None:
                self._sole_writers.append(None)
                continue
            e_buf, J_buf = np.zeros(t.dim), np.zeros((t.dim, robot.nv))
            self._sole_writers.append((t.writer(robot, e_buf, J_buf), e_buf, J_buf))

    def _setup_legs(self) -> None:
        """The free base's dofs, and each mapped foot's leg: its dofs (the base's
        excluded), their qpos entries and the bodies they move."""
        robot, mapping = self.robot, self.mapping
        self._base_dofs = np.array(
            [
                d
                for jt in robot.joints
                if jt.type == "free"
                for d in range(jt.dof_adr, jt.dof_adr + 6)
            ],
            dtype=int,
        )
        self._leg_dofs = [
            np.setdiff1d(
                np.array(robot.frame_dofs(mapping.keypoint(f.frame).frame), dtype=int),
                self._base_dofs,
            )
            for f in mapping.feet
        ]
        dof_to_q = {jt.dof_adr: jt.qpos_adr for jt in robot.joints if jt.nq == 1}
        self._leg_qpos = [np.array([dof_to_q[d] for d in ds], dtype=int) for ds in self._leg_dofs]
        m = robot.model
        base = set(self._base_dofs.tolist())
        self._base_bodies = {
            b for b in range(1, m.nbody) if set(robot.frame_dofs(m.body(b).name)) <= base
        }
        # A leg's bodies: those its own dofs move (not a waist above both legs).
        self._leg_bodies: list[set[int]] = []
        for i, ds in enumerate(self._leg_dofs):
            own = set(ds.tolist()).difference(
                *(o.tolist() for j, o in enumerate(self._leg_dofs) if j != i)
            )
            self._leg_bodies.append(
                {b for b in range(1, m.nbody) if own & set(robot.frame_dofs(m.body(b).name))}
            )

    def _collision_task(self, enabled: bool) -> CollisionAvoidanceTask | None:
        """The self-collision distance task of the mapping's (or the default) pairs.

        The default pairs are the model's (:func:`~robot_ik.ik.collision.default_pairs`:
        bodies on different limbs) and, on each leg, its bodies that are not parent and
        child (an ankle against its hip when the knee folds in a squat). Each pair is in
        a group of the task by the limbs it joins (:meth:`_pair_group`,
        :meth:`_collision_columns`)."""
        if not enabled:
            return None
        robot, cp = self.robot, self.mapping.collision
        same_leg: list[tuple[int, int]] = []
        if cp.pairs:
            pairs = pairs_between(robot, cp.pairs)
        else:
            pairs = default_pairs(robot, clearance=0.0)
            known = set(pairs)
            same_leg = [
                p
                for p in default_pairs(robot, same_limb=True)
                if len(self._legs_holding(p)) == 1 and p not in known
            ]
        if not pairs and not same_leg:
            log.info("no collision geom pairs to avoid on %s", robot.name)
            return None
        margins = np.concatenate(
            [
                pair_margins(robot, pairs, margin=cp.margin),
                pair_margins(robot, same_leg, margin=_SAME_LEG_MARGIN * cp.margin),
            ]
        )
        pairs = [*pairs, *same_leg]
        groups = [self._pair_group(p) for p in pairs]
        # Leg pairs stop harder past contact (two planted legs in each other stay so);
        # an arm's rows stay gentler, so that a step swinging it past the body is kept.
        gains = [_LEG_PENETRATION_GAIN if g else _ARM_PENETRATION_GAIN for g in groups]
        return CollisionAvoidanceTask(
            pairs, margin=margins, weight=cp.weight, groups=groups, penetration_gain=gains
        )

    def _legs_holding(self, pair: tuple[int, int]) -> set[int]:
        """The legs (indices of mapped feet) that carry both geoms of the pair."""
        bodies = self.robot.model.geom_bodyid
        b1, b2 = int(bodies[pair[0]]), int(bodies[pair[1]])
        return {i for i, bs in enumerate(self._leg_bodies) if b1 in bs and b2 in bs}

    def _pair_group(self, pair: tuple[int, int]) -> int:
        """The pair's group for :meth:`_collision_columns`: 1 for a leg against the
        other leg, 2 for a pair on one leg (or a leg against the pelvis, a body that
        only the free base moves), 0 for the others (an arm against anything)."""
        bodies = self.robot.model.geom_bodyid
        legs = [{i for i, bs in enumerate(self._leg_bodies) if int(bodies[g]) in bs} for g in pair]
        pelvis = [int(bodies[g]) in self._base_bodies for g in pair]
        if all(legs) and not legs[0] & legs[1]:
            return 1
        if (legs[0] or pelvis[0]) and (legs[1] or pelvis[1]) and (legs[0] or legs[1]):
            return 2
        return 0

    def _scalar_joint_ids(self) -> list[int]:
        return [i for i, jt in enumerate(self.robot.joints) if jt.type in ("hinge", "slide")]

    # ------------------------------------------------------------------ state
    @contextlib.contextmanager
    def without_balance(self) -> Iterator[None]:
        """Within the block the balance hook is off (the plain pass that a ZMP plan is
        made from); it is back afterwards, also after an exception."""
        hook, self._balance = self._balance, None
        try:
            yield
        finally:
            self._balance = hook

    def reset(self) -> None:
        """Forget the live state: warm start, filters, contacts."""
        self._q: FloatArray | None = None
        self._t_prev: float | None = None
        self._prev_sole: dict[int, list[float]] = {}
        self._contact = [False] * len(self._feet)
        self._pin: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._pin_points: dict[int, FloatArray] = {}  # a pinned foot's keypoints [m]
        self._columns_kept: tuple[tuple[float, ...], FloatArray] | None = None
        self._release: dict[int, FloatArray] = {}
        self._leg_freeze = [0.0] * len(self._feet)
        self._pos_filter: OneEuroFilter | None = None
        self._rot_filter: QuaternionOneEuroFilter | None = None
        self.last_flags = Flag.NONE
        self.last_error = 0.0
        if self._balance is not None:
            self._balance.reset()
        self._temporal.reset()

    @property
    def names(self) -> tuple[str, ...]:
        """Capture names expected by :meth:`step`, in order (as at calibration)."""
        return self.calibration.capture_names

    # ---------------------------------------------------------------- contacts
    def _human_feet(self, pos: FloatArray, floor: float) -> tuple[FloatArray, FloatArray]:
        """Each mapped foot of the human, scaled to the robot: the height of its lowest
        joint above the floor [m] and the mean horizontal position of its joints [m]."""
        cal = self.calibration
        heights = np.empty(len(self._feet))
        xy = np.empty((len(self._feet), 2))
        for i, cols in enumerate(self._human_foot_cols):
            X = pos[cols] @ cal.A.T
            heights[i] = cal.root_scale * (float(X[:, 2].min()) - floor)
            xy[i] = cal.root_scale * X[:, :2].mean(axis=0)
        return heights, xy

    def _human_feet_offline(
        self, human: HumanMotion, ground: FloatArray | None, *, own_floor: bool
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`_human_feet` over a clip, ``(F, n_feet)`` heights and ``(F, n_feet, 2)``
        positions; with ``own_floor`` (the offline floor track) each foot's heights are
        taken from its own standing height (the 5th percentile over the clip): a
        capture's feet rarely stand at the same height (one toe joint sits lower, the
        floor tilts)."""
        F = human.num_frames
        cal = self.calibration
        floor = np.full(F, cal.ground) if ground is None else np.asarray(ground, dtype=float)
        h = np.zeros((F, len(self._feet)))
        xy = np.zeros((F, len(self._feet), 2))
        for i, cols in enumerate(self._human_foot_cols):  # as _human_feet, all frames at once
            X = human.positions[:, cols] @ cal.A.T
            h[:, i] = cal.root_scale * (X[:, :, 2].min(axis=1) - floor)
            xy[:, i] = cal.root_scale * X[:, :, :2].mean(axis=1)
        if own_floor:
            h -= np.maximum(np.percentile(h, 5.0, axis=0), 0.0)
        return h, xy

    def _clear_of_other_foot(self, i: int, pos: FloatArray, yaw: float) -> FloatArray:
        """A touchdown point ``pos`` moved sideways, if need be, so that it is at least
        the robot's own stance width (its reference pose's) beside the other
        foot's pin: feet that a person sets close together (a hop) would overlap on a
        robot with broader feet, and two held feet cannot then be parted."""
        for j, held in enumerate(self._contact):
            if j == i or not held or j not in self._pin:
                continue
            side = 1.0 if self._feet[i][1].side == "left" else -1.0
            lateral = np.array([-math.sin(yaw), math.cos(yaw), 0.0]) * side
            gap = float((pos - self._pin[j][0]) @ lateral)
            need = self._stance_width
            if gap < need:
                pos = pos + (need - gap) * lateral
        return pos

    def _apply_contacts(
        self,
        P: FloatArray,
        R: FloatArray,
        dt: float,
        human: tuple[FloatArray, FloatArray],
    ) -> tuple[FloatArray, FloatArray, int]:
        """Contacts, pins and the floor on one frame's targets (in place); returns flags.

        A foot is planted while the *human's* foot is (its lowest joint near the floor,
        its joints slow; :meth:`_human_feet` gives them, scaled to the robot) and its
        sole target is not tilted past ``release_tilt``; the robot's sole is then held
        where it touched down.
        """
        flags = 0
        c = self.mapping.contact
        h_on, v_on, h_off, v_off = self.contact_thresholds
        cal = self.calibration
        heights, xys = human
        for i, foot, sole, pts in self._feet:
            z = float(heights[i])
            prev = self._prev_sole.get(i)
            xy = xys[i].tolist()
            speed = 0.0 if prev is None else math.hypot(xy[0] - prev[0], xy[1] - prev[1]) / dt
            self._prev_sole[i] = xy
            was = self._contact[i]
            up_ref, rel = self._foot_refs[i]
            # The sole's tilt from level: a heel coming off the floor ends the contact.
            up_z = float(R[sole, 2] @ up_ref)
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, up_z))))
            now = (
                (z < h_off and speed < v_off and tilt < c.release_tilt)
                if was
                else (z < h_on and speed < v_on and tilt < c.release_tilt)
            )
            if now and not was:
                # Touchdown: pin the sole where the robot's foot is (it is about to stop;
                # pinning at the target instead would pull it sideways for a frame), on
                # the floor, flat, with the target's heading.
                x = R[sole] @ cal.robot_rot[sole].T[:, 0]
                yaw = math.atan2(x[1], x[0])
                at = P[sole] if self._q is None else self._positions()[sole]
                pos = self._clear_of_other_foot(i, np.array([at[0], at[1], 0.0]), yaw)
                rot = yaw_matrix(yaw) @ cal.robot_rot[sole]
                self._pin[i] = (pos, rot)
                self._pin_points[i] = pos + rel @ (rot @ cal.robot_rot[sole].T).T
                self._release.pop(i, None)
            self._contact[i] = now
            if now:
                pos, rot = self._pin[i]
                delta = pos - P[sole]
                for k, w in self._carry[i]:
                    P[k] += w * delta
                P[pts] = self._pin_points[i]  # fixed while the pin is
                R[sole] = rot
                flags |= int(self._foot_flag[foot.side])
            elif was:
                # Lift-off: fade the step from the pinned to the free target out.
                self._release[i] = self._pin[i][0] - P[sole]
            off_r = self._release.get(i)
            if off_r is not None and not now:
                P[pts] += off_r
                for k, w in self._carry[i]:
                    P[k] += w * off_r
                off_r *= math.exp(-dt / 0.04)
                if float(np.abs(off_r).max()) < 1e-5:
                    self._release.pop(i, None)
        if len(self._point_cols):
            zc = P[self._point_cols, 2]
            np.maximum(zc, 0.0, out=zc)
            P[self._point_cols, 2] = zc
        return P, R, flags

    # ---------------------------------------------------------------- solving
    def _solve_frame(
        self, P: FloatArray, R: FloatArray, dt: float, U: FloatArray | None = None, *, t: float
    ) -> tuple[FloatArray, int]:
        """IK of one frame's targets: positions ``P``, rotations ``R`` and the person's
        segment directions ``U`` ``(S, 3)`` (for the direction task), at time ``t`` [s]
        (a style prior's matching looks its lags back in time); returns ``q`` and the
        frame's flags."""
        if U is not None and self.direction_task is not None:
            self.direction_task.set_target(U)
        self._temporal.before(P, t=t)
        quat = np.empty(4)
        for k, pt in self._pose_tasks:
            mujoco.mju_mat2Quat(quat, R[k].reshape(-1))
            pt.set_target(P[k], quat)
        if self._stacked_positions is not None:
            self._stacked_positions.set_targets(P[self._stacked_cols])
        else:
            for k, task in self._pos_tasks:
                task.set_target(P[k])
        for k, ot in self._ori_tasks:
            mujoco.mju_mat2Quat(quat, R[k].reshape(-1))
            ot.set_target(quat)
        flags = 0
        robot = self.robot
        first = self._q is None
        if first:
            q0 = self.calibration.q_ref.copy()
            if self._base_adr is not None:
                root = self.frames.index(self.mapping.root.name)
                q0[self._base_adr : self._base_adr + 3] += (
                    P[root] - self.calibration.robot_pos[root]
                )
        else:
            assert self._q is not None
            q0 = self._q
        if self.collision_task is not None:
            robot.set_q(q0)
            # The first frame is solved from the reference pose to convergence, as far
            # as a T-pose's arm travels to the person's sides: every pair within 1 m.
            self.collision_task.select(robot, reach=1.0 if first else 0.03)
            self.collision_task.column_scale = self._collision_columns(dt)
        q, converged = self._solve(q0, 100 if first else self.max_iter)
        if not converged:
            flags |= int(Flag.NOT_CONVERGED)
        if not first:
            # Joint velocity limit. A step faster than the bound is replaced by the best
            # step inside the speed box (box-constrained least squares from the previous
            # frame), or, with refine_iter = 0, scaled down as a whole (which keeps a held
            # foot in place to first order). Clamping joint by joint would bend the pose
            # and drag a held foot.
            assert self._q is not None
            lim = self.velocity_limit * dt
            sq = self._scalar_q
            ratio = float((np.abs(q[sq] - self._q[sq]) / lim).max(initial=0.0))
            if ratio > 1.0:
                flags |= int(Flag.VELOCITY_LIMITED)
                if self.refine_iter:
                    q = self._bounded_steps(self._q, lim)
                else:
                    dq = robot.difference(self._q, q)
                    q = robot.integrate(self._q, dq / ratio)
        if any(self._contact):
            self._replant(q, None if first else self._q, self.velocity_limit * dt)
        if self._balance is not None:
            lim_b = None if first else self.velocity_limit * dt
            q = self._balance.apply(
                self._problem, q, q_prev=self._q, speed_box=lim_b, planted=self._contact
            )
        robot.forward(q)
        if self._base_adr is not None and len(self._point_cols):
            shift = self._floor_shift()
            if shift != 0.0:
                q[self._base_adr + 2] += shift
                robot.forward(q)
        if (q[self._clip_lo_q] <= self._clip_lo).any() or (
            q[self._clip_hi_q] >= self._clip_hi
        ).any():
            flags |= int(Flag.CLIPPED)
        self._q = q
        self._temporal.after(robot, q)
        return q, flags

    def _collision_columns(self, dt: float) -> FloatArray:
        """Column factors ``(3, nv)`` of the collision rows, per group of pairs
        (:meth:`_pair_group`).

        Group 0 (an arm against the trunk or a leg, ...): 0 on the free base, and on a
        held foot's leg a factor ``1 - f`` with ``f`` rising from 0 to 1 over
        ``_FREEZE_TIME`` after touchdown and falling back after lift-off (a step change
        would jolt the pose): the other limbs make the room, a planted foot does not
        slide. Group 1 (leg against leg): the same while a foot swings, but as the
        other foot is held too the held legs and the base come back in (``1 - f_i (1 -
        f_j)`` on leg ``i``, ``f_i f_j`` on the base): with both feet down only they can
        part the legs, in the null space the held soles' heavy tasks leave them (the
        pelvis moves, the legs follow), the soles yielding by millimetres at most
        (:meth:`_replant` puts them back). Group 2 (on one leg, or a leg against the
        pelvis): all 1, since no other limb can make that room."""
        rate = dt / _FREEZE_TIME
        for i, held in enumerate(self._contact):
            f = self._leg_freeze[i] + (rate if held else -rate)
            self._leg_freeze[i] = min(1.0, max(0.0, f))
        freeze = self._leg_freeze
        kept = self._columns_kept
        if kept is not None and kept[0] == tuple(freeze):
            return kept[1]  # the factors depend on the freeze fractions alone
        scale = np.ones((3, self.robot.nv))
        scale[:2, self._base_dofs] = 0.0
        for i, f in enumerate(freeze):
            others = [g for j, g in enumerate(freeze) if j != i]
            f_other = min(others) if others else 0.0
            scale[0, self._leg_dofs[i]] = 1.0 - f
            scale[1, self._leg_dofs[i]] = 1.0 - f * (1.0 - f_other)
        if freeze:
            scale[1, self._base_dofs] = min(freeze)
        self._columns_kept = (tuple(freeze), scale)
        return scale

    def _replant(
        self,
        q: FloatArray,
        q_prev: FloatArray | None,
        lim: float | FloatArray,
        *,
        iterations: int = 2,
    ) -> None:
        """Put each held sole back on its pin, in place, by moving only that leg's
        joints (the foot-skate cleanup of Kovar, Schreiner & Gleicher 2002): damped
        Gauss-Newton steps on the sole's own task, whatever the whole-body solve traded
        it against (the keypoints above it, the collision rows), inside the joint
        limits and the speed bound ``lim`` [rad] from ``q_prev``."""
        robot = self.robot
        lim_q: FloatArray | None = None  # the speed bound per qpos entry [rad], when needed
        synced = False  # robot.data at q
        for i, held in enumerate(self._contact):
            sole = self._sole_writers[i]
            cols = self._leg_dofs[i]
            if not held or sole is None or not len(cols):
                continue
            write, e_buf, J_buf = sole
            if not synced:
                robot.set_q(q)
                synced = True
            write()
            e = e_buf.copy()
            slip2 = float(e @ e)
            # A large slip is a real conflict (a leg in the way): leave it; a sole
            # already on its pin needs nothing.
            if slip2 > self._replant_reach2 or slip2 <= self._replant_done2:
                continue
            qi = self._leg_qpos[i]
            lo, hi = self._leg_ranges[i]
            if q_prev is not None:  # inside the joint speed bound too
                if lim_q is None:
                    lim_q = np.full(robot.nq, np.inf)
                    lim_q[self._scalar_q] = lim
                lo = np.maximum(lo, q_prev[qi] - lim_q[qi])
                hi = np.minimum(hi, q_prev[qi] + lim_q[qi])
            for _ in range(iterations):
                J = J_buf[:, cols]
                H = J.T @ J
                H.flat[:: len(cols) + 1] += 1e-3  # damped: a straight knee is singular
                step = np.minimum(np.maximum(spd_solve(H, J.T @ e), -0.05), 0.05)  # [rad]
                trial = q.copy()
                trial[qi] = np.minimum(np.maximum(q[qi] - step, lo), hi)
                robot.set_q(trial)
                synced = False
                write()  # e_buf, J_buf now at the trial
                if float(e_buf @ e_buf) >= float(e @ e):
                    break  # keep only steps that bring the sole closer to its pin
                synced = True
                q[:] = trial
                e = e_buf.copy()

    def _floor_shift(self) -> float:
        """How far to move the base up [m] at the current pose: so that no foot is
        under the floor, and, while a foot is held, so that the lowest foot (its
        collision geometry, not its keypoints) touches it."""
        P = self._positions()
        low = float(P[self._point_cols, 2].min())
        if self._soles is not None:
            low = min(low, float(self._soles.lowest_now().min()))
        if any(self._contact) or low < 0.0:
            return -low
        return 0.0

    def _solve(self, q0: FloatArray, max_iter: int) -> tuple[FloatArray, bool]:
        """IK from ``q0``; returns ``q`` and whether the solve met its tolerance.

        Targets a robot cannot meet all at once leave a residual however long IK runs,
        so a frame has also converged when its last iteration lowered the cost ``‖e‖²``
        by at most ``settle_tol`` of it (the relative function-reduction stopping test,
        Dennis & Schnabel 1983, sec. 7.2): the last iteration runs as its own solve to
        see that decrease (folded into one solve where the method has a settle step,
        :func:`robot_ik.ik.loop.iterate`, so the result is not evaluated twice).
        """
        if self._settle_step and max_iter >= 2:
            res = self._solver(max_iter, self.settle_tol)(q0)
            return np.array(res.q), res.converged
        res = self._solver(max(1, max_iter - 1))(q0)
        if res.converged or max_iter < 2:
            return np.array(res.q), res.converged
        last = self._solver(1)(np.array(res.q))
        settled = res.cost - last.cost <= self.settle_tol * res.cost
        return np.array(last.q), bool(last.converged or settled)

    def _solver(self, max_iter: int, settle_tol: float | None = None) -> Solve:
        """The prepared IK solve (:func:`robot_ik.ik.prepare_solve`) of the problem for
        these settings, built on first use and kept: ``solve(q0)``."""
        key = (self.method, max_iter, self.pos_tol, self.rot_tol, settle_tol)
        solve = self._solvers.get(key)
        if solve is None:
            solve = prepare_solve(
                self._problem,
                method=self.method,
                pos_tol=self.pos_tol,
                rot_tol=self.rot_tol,
                max_iter=max_iter,
                options=None if settle_tol is None else {"settle_tol": settle_tol},
            )
            self._solvers[key] = solve
        return solve

    def _bounded_steps(self, q_prev: FloatArray, lim: float | FloatArray) -> FloatArray:
        """``refine_iter`` Gauss-Newton steps from ``q_prev`` with every scalar joint
        within ``q_prev ± lim`` (and its range): box-constrained least squares
        (:func:`~robot_ik.retarget.boxlsq.box_lsq`), the free base unbounded. The first
        step takes the rows at ``q_prev`` that the frame's solve from there kept."""
        robot, prob = self.robot, self._problem
        sq, sv = self._scalar_q, self._scalar_v
        lo_q = np.maximum(self._lower0[sq], q_prev[sq] - lim)
        hi_q = np.minimum(self._upper0[sq], q_prev[sq] + lim)
        q = q_prev.copy()
        lo = np.full(robot.nv, -np.inf)
        hi = np.full(robot.nv, np.inf)
        start_q, start_e, start_J = prob.keep_start_rows()
        for k in range(self.refine_iter):
            if k == 0 and np.array_equal(start_q, q):
                e, J = start_e, start_J  # the frame's solve started here: its rows
            else:
                e, J = prob.evaluate(q)
            lo[sv] = lo_q - q[sq]
            hi[sv] = hi_q - q[sq]
            dq = box_lsq(J, e, np.minimum(lo, 0.0), np.maximum(hi, 0.0), damping=1e-6)
            q = robot.integrate(q, dq)
            q[sq] = np.minimum(np.maximum(q[sq], lo_q), hi_q)  # np.clip's result, cheaper
        return q

    def _error(self, P: FloatArray) -> float:
        got = self._positions()
        cols = self._pos_cols
        if not len(cols):
            return 0.0
        return float(np.linalg.norm(got[cols] - P[cols], axis=-1).mean())

    # ------------------------------------------------------------------- live
    def step(
        self,
        positions: ArrayLike,
        rotations: ArrayLike | None = None,
        *,
        t: float | None = None,
    ) -> FloatArray:
        """Retarget one live frame; returns the robot configuration ``q`` (nq,).

        Args:
            positions: ``(N, 3)`` human positions in capture coordinates [m], columns
                in :attr:`names` order.
            rotations: ``(N, 3, 3)`` human world rotations (needed by BVH-style
                mappings), same order.
            t: time stamp [s]; default: the previous one plus ``dt``.

        After the call, :attr:`last_flags` and :attr:`last_error` [m] describe the frame.

        Raises:
            InputError: wrong shapes, NaN, or time going backwards.
        """
        pos, rot = self._checked_live_input(positions, rotations)
        if t is None:
            t = (self._t_prev + self.dt) if self._t_prev is not None else 0.0
        dt = self.dt if self._t_prev is None else float(t) - self._t_prev
        if not dt > 0:
            raise InputError(f"time stamps must increase; got t={t!r} after {self._t_prev!r}")
        if self.filter in ("auto", "one_euro"):
            pos, rot = self._filter_live(pos, rot, float(t))
        P, R = build_targets(
            self.calibration, self.mapping, pos[None], None if rot is None else rot[None]
        )
        P, R = P[0], R[0]
        flags = 0
        if self.contacts_enabled:
            human = self._human_feet(pos, self.calibration.ground)
            P, R, flags = self._apply_contacts(P, R, dt, human)
        U = None if self.direction_task is None else self._human_directions(pos)
        q, f2 = self._solve_frame(P, R, dt, U, t=float(t))
        self._t_prev = float(t)
        self.last_flags = Flag(flags | f2)
        self.last_error = self._error(P)
        return q.copy()

    def _checked_live_input(
        self, positions: ArrayLike, rotations: ArrayLike | None
    ) -> tuple[FloatArray, FloatArray | None]:
        """A live frame's positions ``(N, 3)`` and rotations ``(N, 3, 3)`` as arrays,
        checked for shape and NaN (rotations required where the mapping reads them)."""
        n = len(self.names)
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (n, 3) or not np.all(np.isfinite(pos)):
            raise InputError(
                f"positions must be finite with shape ({n}, 3) (capture names: "
                f"{', '.join(self.names[:6])}...); got shape {pos.shape}"
            )
        rot = None
        if rotations is not None:
            rot = np.asarray(rotations, dtype=np.float64)
            if rot.shape != (n, 3, 3) or not np.all(np.isfinite(rot)):
                raise InputError(
                    f"rotations must be finite with shape ({n}, 3, 3); got {rot.shape}"
                )
        elif (self.calibration.segment_index >= 0).any():
            raise InputError("this mapping needs joint rotations; pass rotations=")
        return pos, rot

    def _filter_live(
        self, pos: FloatArray, rot: FloatArray | None, t: float
    ) -> tuple[FloatArray, FloatArray | None]:
        """One Euro filtering (Casiez, Roussel & Vogel 2012) of a live frame at time
        ``t`` [s]: the positions, and the segments the mapping reads as quaternions
        (sign continuity inside the filter), never as Euler angles."""
        fp = self.mapping.filter
        if self._pos_filter is None:
            self._pos_filter = OneEuroFilter(min_cutoff=fp.min_cutoff, beta=fp.beta, speed_axis=-1)
            self._rot_filter = QuaternionOneEuroFilter(min_cutoff=fp.min_cutoff, beta=fp.beta)
        pos = self._pos_filter(pos, t)
        if rot is None or not len(self._rot_cols):
            return pos, rot
        assert self._rot_filter is not None
        cols = self._rot_cols
        qs = self._quat_buf
        for n, c in enumerate(cols):
            mujoco.mju_mat2Quat(qs[n], rot[c].reshape(-1))
        qf = self._rot_filter(qs, t)
        rot = rot.copy()
        m9 = np.empty(9)
        for n, c in enumerate(cols):
            mujoco.mju_quat2Mat(m9, qf[n])
            rot[c] = m9.reshape(3, 3)
        return pos, rot

    # ---------------------------------------------------------------- offline
    def _filter_offline(self, human: HumanMotion) -> HumanMotion:
        if self.filter in ("none", "one_euro"):
            return human
        fp = self.mapping.filter
        rate = 1.0 / human.frame_time
        cutoff = min(fp.cutoff, 0.45 * rate)
        try:
            pos = butterworth(human.positions, rate=rate, cutoff=cutoff, order=fp.order)
        except InputError as exc:
            log.warning("clip too short to filter (%s); retargeting unfiltered", exc)
            return human
        rot = human.rotations
        if rot is not None:
            cols = sorted({int(c) for c in self.calibration.segment_index if c >= 0})
            if cols:
                rot = np.array(rot)
                rot[:, cols] = smooth_rotations(
                    rot[:, cols], rate=rate, cutoff=cutoff, order=fp.order
                )
        return human.with_data(pos, rot)

    def run(
        self,
        motion: Motion | HumanMotion,
        *,
        progress: Callable[[int, int], None] | None = None,
    ) -> RetargetResult:
        """Retarget a whole clip, from a fresh state; see :meth:`retarget`.

        Args:
            motion: the clip.
            progress: called as ``progress(done, total)`` every few frames and at the end.

        Returns:
            the trajectory with its report, targets and reached positions.
        """
        human = motion if isinstance(motion, HumanMotion) else HumanMotion.from_motion(motion)
        if self._balance is not None and self._balance.needs_plan:
            self._balance.plan(self, human)  # a plain first pass; see retarget/balance.py
        if human.names != self.names:
            raise InputError(
                "the clip's joint names differ from the calibration's; calibrate on this "
                "skeleton (same names, same order)"
            )
        self.reset()
        started = time.perf_counter()
        human = self._filter_offline(human)
        P_all, R_all, ground = self._offline_targets(human)
        F = human.num_frames
        dt = human.frame_time
        Q = np.zeros((F, self.robot.nq))
        errors = np.zeros(F)
        flags = np.zeros(F, dtype=np.uint32)
        reached = np.zeros_like(P_all)
        contacts = np.zeros((F, len(self._feet)), dtype=bool)
        if self.contacts_enabled:
            feet_h, feet_xy = self._human_feet_offline(human, ground, own_floor=ground is not None)
        cols = self._pos_cols
        U_all = None if self.direction_task is None else self._human_directions(human.positions)
        for i in range(F):
            P, R = P_all[i], R_all[i]
            f = 0
            if self.contacts_enabled:
                P, R, f = self._apply_contacts(P, R, dt, (feet_h[i], feet_xy[i]))
                contacts[i] = self._contact
            q, f2 = self._solve_frame(P, R, dt, None if U_all is None else U_all[i], t=i * dt)
            Q[i] = q
            reached[i] = self._positions()
            flags[i] = f | f2
            if progress is not None and (i % 32 == 31 or i == F - 1):
                progress(i + 1, F)
        if len(cols):  # the targets were changed in place (contacts, floor): P_all has them
            errors = np.linalg.norm(reached[:, cols] - P_all[:, cols], axis=-1).mean(axis=1)
        seconds = time.perf_counter() - started
        traj = self._trajectory(human.times(), Q, errors, flags)
        report = self._report(Q, errors, reached, contacts, dt=dt, seconds=seconds)
        return RetargetResult(traj, report, P_all, reached, contacts)

    def _offline_targets(
        self, human: HumanMotion
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """A clip's targets ``(F, K, 3)`` positions [m] and ``(F, K, 3, 3)`` rotations,
        and the floor track under the human's feet [m] (``None`` without one)."""
        ground = None
        if self.mapping.feet and self.floor_window > 0:
            ground = floor_track(
                self.calibration,
                self.mapping,
                human,
                window=max(1, round(self.floor_window / human.frame_time)),
            )
        P_all, R_all = build_targets(
            self.calibration, self.mapping, human.positions, human.rotations, ground=ground
        )
        return P_all, R_all, ground

    def _report(
        self,
        Q: FloatArray,
        errors: FloatArray,
        reached: FloatArray,
        contacts: NDArray[np.bool_],
        *,
        dt: float,
        seconds: float,
    ) -> RetargetReport:
        """The summary of a retargeted clip (frame time ``dt``, wall time ``seconds`` [s])."""
        F = Q.shape[0]
        lo, hi = self._lower0, self._upper0
        viol = int(np.sum(np.any((Q < lo - 1e-9) | (Q > hi + 1e-9), axis=1)))
        skate = (
            foot_skate(reached, contacts, [s for _, _, s, _ in self._feet], dt)
            if self._feet and self.contacts_enabled
            else 0.0
        )
        return RetargetReport(
            frames=F,
            seconds=seconds,
            fps=F / seconds if seconds > 0 else math.inf,
            mean_error_m=float(errors.mean()),
            max_error_m=float(errors.max()),
            limit_violations=viol,
            foot_skate_mps=skate,
        )

    def retarget(self, motion: Motion | HumanMotion) -> Trajectory:
        """Retarget a whole clip (a BVH :class:`Motion` or a :class:`HumanMotion`).

        The clip must have the calibration's skeleton. The state starts fresh and the
        first frame is solved from the robot reference pose to convergence.
        """
        return self.run(motion).trajectory

    def _trajectory(
        self, times: FloatArray, Q: FloatArray, errors: FloatArray, flags: NDArray[np.uint32]
    ) -> Trajectory:
        cols = [self.robot.joints[i].qpos_adr for i in self._scalar_joint_ids()]
        base = None
        if self._base_adr is not None:
            base = Q[:, self._base_adr : self._base_adr + 7]
        return Trajectory(
            timestamps=times,
            joint_names=self.joint_names,
            q=Q[:, cols],
            errors=errors,
            flags=flags,
            robot=self.robot.name,
            base=base,
        )
