"""A whole robot pose from a stream of a few tracked points (a VR headset and two hand
controllers): live sparse tracking when the stream carries nothing else.

A stream of only the head and both hands has no skeleton to build the retargeter's
chain targets from (:mod:`robot_ik.retarget.targets`). Here each tracked point moves the
robot's matching keypoint by the human point's displacement since a reference frame,
turned into the robot's axes and scaled::

    x_k(t) = x_k^ref + s · A (p_k(t) − p_k^ref)
    R_k(t) = A Q_k(t) Q_k^refᵀ Aᵀ R_k^ref        (orientation targets)

with ``A`` the capture-to-robot rotation (the mapping's up axis, then the heading the
left and right points give at the reference), ``s`` the robot's distances between the
tracked points over the human's at the reference (with a whole-skeleton reference, the
robot's over the human's length of the chains ending at the paired points, the arms: the
same in a T-pose, and right in any other), ``x^ref`` and ``R^ref`` the keypoints
in the robot pose that stands for the reference frame and ``Q`` the points'
orientations. That pose is the mapping's ``[reference] q`` (the operator holds it when
the stream starts), or, when the reference frame carries the whole skeleton (a
calibration take, ``--calibrate-from CLIP``), the retargeter's solve of that frame
(:func:`retargeted_reference`): then the keypoints start where the retargeter puts
them, not where the robot's own reference pose has them (on CMU 02_01 onto op3 the
hands of the two differ by 30 mm), and a :class:`~robot_ik.ik.StylePrior` learned from
full retargets meets the kind of points its examples had. An orientation target is
used where the mapping weighs the keypoint's orientation and the reference frame
carries one. The reference frame is the first frame (the operator holds the robot's
reference pose when the stream starts, as ``calibrate(reference="first")`` assumes),
or one given (e.g. from a clip).

IK tasks: a position (or pose) task per tracked keypoint, and for the rest of the body
the tasks of :func:`robot_ik.retarget.sparse.sparse_tasks`: a
:class:`~robot_ik.ik.StylePrior`'s task (Grochow et al. 2004, the most likely pose that
meets the points) or a posture toward the pose that stands for the reference frame;
each frame warm-started from the last. With the mapping's ``[collision]`` on, a
self-collision distance task keeps the limbs apart (the free base left out of it: the
limbs make the room), as the retargeter does.

:class:`SparseTargeter` picks, on the first frame, between this and the retargeter's
whole-skeleton sparse tracking, by what the stream carries.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import ConfigError, InputError
from robot_ik.ik import PoseTask, PositionTask, Task, build_problem, solve_problem
from robot_ik.ik.collision import (
    CollisionAvoidanceTask,
    default_pairs,
    pair_margins,
    pairs_between,
)
from robot_ik.retarget.calibrate import headings, up_axis_matrix, yaw_matrix
from robot_ik.retarget.sparse import (
    MATCH_WEIGHT,
    POSTURE_WEIGHT,
    STYLE_WEIGHT,
    TemporalInputs,
    sparse_tasks,
)
from robot_ik.robot import Robot
from robot_ik.rotations import matrix_to_quat, quat_to_matrix
from robot_ik.stream.frame import loose_name

if TYPE_CHECKING:
    from robot_ik.ik.style import StylePrior
    from robot_ik.mocap import Motion
    from robot_ik.retarget.calibrate import Calibration
    from robot_ik.retarget.mapping import Keypoint, RetargetMap
    from robot_ik.retarget.retargeter import Retargeter
    from robot_ik.stream import StreamFrame
    from robot_ik.teleop.stream_targeter import StreamTargeter

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PointReference:
    """The reference of a tracked-points stream (see the module docstring).

    Attributes:
        A: ``(3, 3)`` capture → robot world rotation.
        scale: robot length over human length.
        human_pos: ``(K, 3)`` the human points at the reference [m] (capture axes).
        human_rot: ``(K, 3, 3)`` their orientations (identity where none).
        oriented: ``(K,)`` which points get an orientation target.
    """

    A: FloatArray
    scale: float
    human_pos: FloatArray
    human_rot: FloatArray
    oriented: NDArray[np.bool_]


@dataclass(frozen=True)
class _RestPose:
    """What :func:`~robot_ik.retarget.sparse.sparse_tasks` reads of a calibration."""

    q_ref: FloatArray


def _side(name: str) -> tuple[str, str]:
    """``("l", "hand")`` for ``l_hand`` or ``left_hand``; ``("", name)`` without a side."""
    low = name.lower()
    for side, prefixes in (("l", ("left_", "l_")), ("r", ("right_", "r_"))):
        for p in prefixes:
            if low.startswith(p):
                return side, low[len(p) :]
    return "", low


class TrackedPointsTargeter:
    """Stream frames of a few tracked points → robot configurations.

    Args:
        robot: the follower (a humanoid; its forward kinematics run here).
        mapping: the retarget mapping whose keypoints the points drive.
        points: the tracked keypoints, e.g. ``sparse_frames(mapping, "head,hands")``.
        prior: a pose prior for the untracked body (default: a posture toward the
            reference pose).
        reference: the reference frame (default: the first frame).
        pos_tol: IK position tolerance [m].
        collisions: avoid self-collisions in the IK (default: the mapping's
            ``[collision] enabled``).
        posture_weight: weight of the posture task of the untracked body
            when there is no prior (default: sparse tracking's).
        style_weight: weight of the prior's task against the points.
        match_weight: weight of the prior's point matching relative to ``style_weight``.
        reference_q: ``(nq,)`` the robot pose that stands for the reference frame
            (default: the retargeter's solve of a reference frame with the whole
            skeleton, else the mapping's reference pose).

    A point is found in a frame by the keypoint's human names (the mapping's), or the
    keypoint's own name, ignoring case and ``_`` (``left_hand`` finds ``LeftHand``).
    A frame that lacks a tracked point, or its orientation where one is tracked, is
    refused with an :class:`~robot_ik.errors.InputError`.
    """

    def __init__(
        self,
        robot: Robot,
        mapping: RetargetMap,
        points: tuple[str, ...],
        *,
        prior: StylePrior | None = None,
        reference: StreamFrame | None = None,
        pos_tol: float = 1e-4,
        collisions: bool | None = None,
        posture_weight: float = POSTURE_WEIGHT,
        style_weight: float = STYLE_WEIGHT,
        match_weight: float = MATCH_WEIGHT,
        reference_q: ArrayLike | None = None,
    ) -> None:
        if not points:
            raise InputError("no tracked points; give e.g. sparse_frames(mapping, 'head,hands')")
        self.robot = robot
        self.mapping = mapping
        self.keypoints: tuple[Keypoint, ...] = tuple(mapping.keypoint(p) for p in points)
        self.prior = prior
        self.pos_tol = float(pos_tol)
        self.posture_weight = float(posture_weight)
        self.style_weight, self.match_weight = float(style_weight), float(match_weight)
        self.q_ref = robot.names_to_q(mapping.reference_q)
        self._given_reference_q = reference_q is not None
        self.reference_q = self._checked_pose(reference_q)
        self._robot_pos, self._robot_rot = self._robot_reference()
        self.reference: PointReference | None = None
        self._cols: tuple[tuple[str, ...], NDArray[np.intp]] | None = None
        self._q: FloatArray | None = None
        self._tasks: list[PositionTask | PoseTask] = []
        self.last_error = 0.0
        enabled = mapping.collision.enabled if collisions is None else collisions
        self.collision_task = self._collision_task() if enabled else None
        if reference is not None:
            self._calibrate(reference)

    def _checked_pose(self, q: ArrayLike | None) -> FloatArray:
        """``q`` as a finite ``(nq,)`` pose (the mapping's reference pose for None)."""
        if q is None:
            return self.q_ref.copy()
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.robot.nq,) or not np.isfinite(arr).all():
            raise InputError(
                f"reference_q must be {self.robot.nq} finite numbers (a configuration of "
                f"{self.robot.name}); got shape {arr.shape}"
            )
        return arr.copy()

    def _robot_reference(self) -> tuple[FloatArray, FloatArray]:
        pos = np.zeros((len(self.keypoints), 3))
        rot = np.zeros((len(self.keypoints), 3, 3))
        for k, kp in enumerate(self.keypoints):
            T = self.robot.frame_transform(self.reference_q, kp.frame)
            rot[k] = T[:3, :3]
            pos[k] = T[:3, 3] + (T[:3, :3] @ np.asarray(kp.offset) if kp.offset else 0.0)
        return pos, rot

    def _collision_task(self) -> CollisionAvoidanceTask | None:
        """The distance task of the mapping's collision pairs (or the model's defaults),
        with the free base's columns off."""
        cp, robot = self.mapping.collision, self.robot
        pairs = pairs_between(robot, cp.pairs) if cp.pairs else default_pairs(robot, clearance=0.0)
        if not pairs:
            return None
        # As heavy as a tracked point (weight 1 here), not the mapping's weight for the
        # whole-skeleton retargeter: heavier, the few iterations of a live frame stall
        # behind a contact (on CMU 02_01 onto op3, p99 point error 49 mm at weight 10,
        # 1.8 mm at 1, with the same frames in contact).
        task = CollisionAvoidanceTask(
            pairs, margin=pair_margins(robot, pairs, margin=cp.margin), weight=min(cp.weight, 1.0)
        )
        scale = np.ones(robot.nv)
        for jt in robot.joints:
            if jt.type == "free":
                scale[jt.dof_adr : jt.dof_adr + 6] = 0.0
        task.column_scale = scale
        return task

    # ------------------------------------------------------------- matching
    def _columns(self, frame: StreamFrame) -> NDArray[np.intp]:
        """The row of each tracked point in ``frame`` (cached per name list)."""
        if self._cols is not None and self._cols[0] == frame.names:
            return self._cols[1]
        exact = {n: i for i, n in enumerate(frame.names)}
        loose = {loose_name(n): i for i, n in enumerate(frame.names)}
        cols, missing = [], []
        for kp in self.keypoints:
            cands = (*kp.human, kp.name)
            hit = next((exact[c] for c in cands if c in exact), None)
            if hit is None:
                hit = next((loose[loose_name(c)] for c in cands if loose_name(c) in loose), None)
            if hit is None:
                missing.append(f"{kp.name} ({' or '.join(kp.human)})")
            cols.append(-1 if hit is None else hit)
        if missing:
            raise InputError(
                f"stream frame {frame.seq} lacks tracked points {', '.join(missing)}; "
                f"it has {', '.join(frame.names[:8]) or 'none'}"
            )
        arr = np.array(cols, dtype=np.intp)
        self._cols = (frame.names, arr)
        return arr

    # ---------------------------------------------------------- calibration
    def _calibrate(self, frame: StreamFrame) -> None:
        """Take ``frame`` as the reference and build the IK problem."""
        scale = None
        if _has_skeleton(self.mapping, frame):
            q, cal = retargeted_reference(self.robot, self.mapping, frame)
            scale = self._limb_scale(cal)
            if not self._given_reference_q:
                self.reference_q = q
                self._robot_pos, self._robot_rot = self._robot_reference()
        elif not self._given_reference_q and self.prior is not None:
            log.warning(
                "tracked points with a pose prior but no whole-skeleton reference frame: the "
                "points start from the robot's reference pose, not where the retargeter "
                "puts them, and a prior of full retargets can do worse than none; give "
                "the operator's calibration take (teleop --calibrate-from CLIP)"
            )
        cols = self._columns(frame)
        pos = np.asarray(frame.positions)[cols]
        has = np.asarray(frame.has_quaternion)[cols]
        rot = np.broadcast_to(np.eye(3), (len(cols), 3, 3)).copy()
        if has.any():
            rot[has] = quat_to_matrix(np.asarray(frame.quaternions)[cols][has])
        oriented = has & np.array([kp.orientation_weight > 0 for kp in self.keypoints])
        U = up_axis_matrix(self.mapping.up_axis)
        A = yaw_matrix(-self._heading(pos @ U.T)) @ U
        if scale is None:
            scale = self._scale(pos, U)
        self.reference = PointReference(A, scale, pos, rot, oriented)
        log.info(
            "tracked points %s: reference frame %d, scale %.3f",
            ", ".join(kp.name for kp in self.keypoints),
            frame.seq,
            self.reference.scale,
        )
        self._build_problem()

    def _sided_pairs(self) -> tuple[tuple[int, int], ...]:
        """Indices ``(left, right)`` of the tracked points that pair up (``l_hand``,
        ``r_hand``)."""
        sides = [_side(kp.name) for kp in self.keypoints]
        return tuple(
            (i, j)
            for i, (si, ri) in enumerate(sides)
            for j, (sj, rj) in enumerate(sides)
            if si == "l" and sj == "r" and ri == rj
        )

    def _limb_scale(self, cal: Calibration) -> float | None:
        """Robot over human length of the chains that end at the paired points (the
        arms, for the hands), from a calibration's bone lengths: what the distances
        between the points give in a T-pose (their span is the arms' and shoulders'),
        but in any reference pose. None without such a chain."""
        ends = {self.keypoints[k].name for pair in self._sided_pairs() for k in pair}
        scales = [cal.chain_scale[c] for c, kps in self.mapping.chains.items() if kps[-1] in ends]
        return float(np.mean(scales)) if scales else None

    def _heading(self, world: FloatArray) -> float:
        """The human's heading [rad] from the left and right points (0 without a pair)."""
        pairs = self._sided_pairs()
        if not pairs:
            return 0.0
        return float(headings(world[None], pairs)[0])

    def _scale(self, pos: FloatArray, U: FloatArray) -> float:
        """Robot over human size: distances between the points, or a single point's
        height above the capture's floor (its up coordinate 0)."""
        k = len(self.keypoints)
        if k >= 2:
            pairs = list(itertools.combinations(range(k), 2))
            robot = sum(
                float(np.linalg.norm(self._robot_pos[a] - self._robot_pos[b])) for a, b in pairs
            )
            human = sum(float(np.linalg.norm(pos[a] - pos[b])) for a, b in pairs)
        else:
            robot, human = float(self._robot_pos[0, 2]), float((pos @ U.T)[0, 2])
        if not (human > 1e-6 and math.isfinite(robot / human)):
            raise InputError(
                "the reference frame's tracked points coincide (or a single point is at "
                "the floor): no scale; hold the reference pose when the stream starts"
            )
        return robot / human

    def _build_problem(self) -> None:
        assert self.reference is not None
        tasks: list[PositionTask | PoseTask] = []
        for k, kp in enumerate(self.keypoints):
            w = max(kp.position_weight, 1.0)
            if self.reference.oriented[k]:
                wo = kp.orientation_weight
                quat = matrix_to_quat(self._robot_rot[k])
                tasks.append(
                    PoseTask(
                        kp.frame,
                        self._robot_pos[k],
                        quat,
                        omega=w * w / (w * w + wo * wo),
                        weight=math.sqrt(w * w + wo * wo),
                        offset=kp.offset,
                    )
                )
            else:
                tasks.append(PositionTask(kp.frame, self._robot_pos[k], weight=w, offset=kp.offset))
        self._tasks = tasks
        # sparse_tasks reads only the calibration's rest pose: the pose that stands for
        # the reference frame (plain IK's posture toward the robot's own reference pose
        # with the points starting from the retargeter's pose fought them: on 02_01,
        # 33.4 mm of body error at the bench's weight against 26.8)
        rest = cast("Calibration", _RestPose(self.reference_q))
        body: list[Task] = sparse_tasks(
            self.robot,
            rest,
            prior=self.prior,
            posture_weight=self.posture_weight,
            style_weight=self.style_weight,
            match_weight=self.match_weight,
        )
        # a style prior's temporal parts see each frame's targets and pose (sparse.py)
        self._temporal = TemporalInputs.of(body, [kp.frame for kp in self.keypoints])
        if self.collision_task is not None:
            body.append(self.collision_task)
        self._problem = build_problem(self.robot, [*tasks, *body], q0=self.q_ref)

    # ------------------------------------------------------------------- live
    def targets(self, frame: StreamFrame) -> tuple[FloatArray, FloatArray]:
        """``(K, 3)`` target positions [m] and ``(K, 3, 3)`` orientations of ``frame``.

        Raises:
            InputError: a tracked point (or a tracked orientation) missing.
        """
        if self.reference is None:
            self._calibrate(frame)
        ref = self.reference
        assert ref is not None
        cols = self._columns(frame)
        pos = np.asarray(frame.positions)[cols]
        P = self._robot_pos + ref.scale * (pos - ref.human_pos) @ ref.A.T
        R = self._robot_rot.copy()
        if ref.oriented.any():
            has = np.asarray(frame.has_quaternion)[cols]
            if not bool(np.all(has[ref.oriented])):
                names = [kp.name for kp, o in zip(self.keypoints, ref.oriented, strict=True) if o]
                raise InputError(
                    f"stream frame {frame.seq} lacks the orientations of tracked points "
                    f"{', '.join(names)}"
                )
            Q = quat_to_matrix(np.asarray(frame.quaternions)[cols][ref.oriented])
            G = ref.A @ Q @ np.swapaxes(ref.human_rot[ref.oriented], -1, -2) @ ref.A.T
            R[ref.oriented] = G @ self._robot_rot[ref.oriented]
        return P, R

    def __call__(self, frame: StreamFrame, q_prev: FloatArray) -> tuple[FloatArray, float]:
        """The wanted configuration for ``frame`` and its IK residual [m] (the largest
        distance of a tracked point from its target)."""
        P, R = self.targets(frame)
        for k, task in enumerate(self._tasks):
            if isinstance(task, PoseTask):
                task.set_target(P[k], matrix_to_quat(R[k]))
            else:
                task.set_target(P[k])
        first = self._q is None
        q0 = self.reference_q if self._q is None else self._q
        if self.collision_task is not None:
            self.robot.forward(q0)
            self.collision_task.select(self.robot, reach=0.05 if first else 0.03)
        self._problem.q0 = q0
        self._temporal.before(P, t=float(frame.timestamp))
        res = solve_problem(
            self._problem,
            method=self.mapping.method,
            pos_tol=self.pos_tol,
            max_iter=100 if first else self.mapping.max_iter,
        )
        self._q = np.array(res.q)
        self._temporal.after(self.robot, self._q)
        self.last_error = float(res.position_error)
        return self._q.copy(), self.last_error


def _has_skeleton(mapping: RetargetMap, frame: StreamFrame) -> bool:
    """Whether ``frame`` carries every capture point ``mapping`` reads."""
    try:
        mapping.resolve(frame.names)
    except ConfigError:
        return False
    return True


def retargeted_reference(
    robot: Robot, mapping: RetargetMap, frame: StreamFrame
) -> tuple[FloatArray, Calibration]:
    """``(nq,)`` the retargeter's pose for a whole-skeleton frame, and the calibration on
    that frame as its reference (``calibrate(reference="first")``: the frame is a T-pose
    when the robot's reference pose is one; the bone lengths hold in any pose).

    Raises:
        ConfigError: the frame lacks capture points the mapping reads.
    """
    from robot_ik.retarget.calibrate import calibrate
    from robot_ik.retarget.retargeter import Retargeter
    from robot_ik.teleop.stream_targeter import frame_motion

    human = frame_motion(frame)
    cal = calibrate(robot, mapping, human, reference="first")
    traj = Retargeter(robot, mapping, cal, filter="none").retarget(human)
    q = traj.configurations(robot)[0]
    log.info("tracked points: the reference pose is the retarget of stream frame %d", frame.seq)
    return np.asarray(q, dtype=float), cal


def streamed_targets(
    robot: Robot,
    mapping: RetargetMap,
    points: tuple[str, ...],
    frames: Sequence[StreamFrame],
    *,
    reference_q: ArrayLike | None = None,
) -> FloatArray:
    """``(F, K, 3)`` the target positions [m] a :class:`TrackedPointsTargeter` gives the
    tracked points of each of ``frames``, with the first frame (whole skeleton, as
    ``teleop --calibrate-from``) its reference: what three-point teleop makes of a
    motion, for a prior's matching to learn from (:func:`teleop_examples`).

    Args:
        robot: the follower.
        mapping: the retarget mapping whose keypoints the points drive.
        points: the tracked keypoints, e.g. ``sparse_frames(mapping, "head,hands")``.
        frames: stream frames, the first with every capture point the mapping reads.
        reference_q: the robot pose that stands for the first frame (default: the
            retargeter's solve of it).

    Raises:
        InputError: no frames, a first frame without the whole skeleton, or a frame
            lacking a tracked point.
    """
    if not frames or not _has_skeleton(mapping, frames[0]):
        raise InputError(
            "the tracked points' targets need a first frame with the whole skeleton (the "
            f"reference frame); got {len(frames)} frames"
            + (f", the first with {', '.join(frames[0].names[:8])}" if frames else "")
        )
    targeter = TrackedPointsTargeter(
        robot, mapping, points, reference=frames[0], reference_q=reference_q, collisions=False
    )
    return np.array([targeter.targets(f)[0] for f in frames])


def teleop_examples(
    robot: Robot, mapping: RetargetMap, motion: Motion, points: tuple[str, ...]
) -> tuple[FloatArray, FloatArray]:
    """A clip as examples of a prior for three-point teleop: ``(F, nq)`` its full
    retarget (the poses) and ``(F, K, 3)`` the targets the teleop path gives its tracked
    points (:func:`streamed_targets`, the first frame its reference with the full
    retarget's pose there), for ``StylePrior.fit(..., match_points=)``.

    Raises:
        InputError: the clip lacks a capture point the mapping reads.
    """
    from robot_ik.stream.replay import frames_from_motion

    frames = frames_from_motion(motion)
    if not frames or not _has_skeleton(mapping, frames[0]):
        raise InputError(
            f"clip {motion.source or 'motion'} lacks capture points the {mapping.robot} "
            "mapping reads; a teleop prior learns from whole-skeleton clips"
        )
    Q = full_retarget(robot, mapping, motion)
    return Q, streamed_targets(robot, mapping, points, frames, reference_q=Q[0])


def full_retarget(robot: Robot, mapping: RetargetMap, motion: Motion) -> FloatArray:
    """``(F, nq)`` the retargeter's configurations of a whole-skeleton clip (calibrated
    on it with the mapping's reference; the mapping's filter): a prior's examples."""
    from robot_ik.retarget.calibrate import calibrate
    from robot_ik.retarget.human import HumanMotion
    from robot_ik.retarget.retargeter import Retargeter

    human = HumanMotion.from_motion(motion)
    cal = calibrate(robot, mapping, human)
    return np.asarray(Retargeter(robot, mapping, cal).retarget(human).configurations(robot))


class SparseTargeter:
    """Live sparse tracking of whatever the stream carries, chosen on its first frame.

    A frame with every capture point the mapping reads gets the retargeter's targets,
    built from the whole skeleton (:class:`~robot_ik.teleop.stream_targeter.StreamTargeter`
    with ``sparse=``); a frame with fewer, such as the head and hands of a VR headset
    and two controllers, the tracked points alone (:class:`TrackedPointsTargeter`).

    Args:
        skeleton: builds the whole-skeleton targeter.
        points: builds the tracked-points targeter.
        mapping: the retarget mapping (which capture points it reads).
    """

    def __init__(
        self,
        skeleton: Callable[[], StreamTargeter],
        points: Callable[[], TrackedPointsTargeter],
        mapping: RetargetMap,
    ) -> None:
        self._make_skeleton, self._make_points = skeleton, points
        self.mapping = mapping
        self.chosen: StreamTargeter | TrackedPointsTargeter | None = None

    @property
    def retargeter(self) -> Retargeter | None:
        """The whole-skeleton retargeter once chosen (for the live viewer), else None."""
        return getattr(self.chosen, "retargeter", None)

    def __call__(self, frame: StreamFrame, q_prev: FloatArray) -> tuple[FloatArray, float]:
        """The wanted configuration for ``frame`` and its IK residual [m]."""
        if self.chosen is None:
            if _has_skeleton(self.mapping, frame):
                self.chosen = self._make_skeleton()
                log.info("sparse tracking on the stream's whole skeleton")
            else:
                self.chosen = self._make_points()
                log.info("sparse tracking of the stream's tracked points alone")
        return self.chosen(frame, q_prev)
