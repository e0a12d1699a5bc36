"""Live mocap frames → robot configurations: the retargeter behind the teleop loop.

:class:`StreamTargeter` adapts :class:`robot_ik.retarget.retargeter.Retargeter`
(``step``) to stream frames (:class:`robot_ik.stream.StreamFrame`): it picks the
mapping's capture names out of each frame by name, turns quaternions into
rotation matrices, and warm-starts from the last command.

Calibration: give one (measured offline with
:func:`robot_ik.retarget.calibrate.calibrate` on a calibration take, e.g. the
clip being streamed), or let the targeter calibrate on the first frame it sees
(the operator holds the reference pose when the stream starts).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from robot_ik.errors import InputError
from robot_ik.robot import Robot
from robot_ik.rotations import quat_to_matrix

if TYPE_CHECKING:
    from robot_ik.ik.style import StylePrior
    from robot_ik.retarget.calibrate import Calibration
    from robot_ik.retarget.human import HumanMotion
    from robot_ik.retarget.mapping import RetargetMap
    from robot_ik.retarget.retargeter import Retargeter
    from robot_ik.stream import StreamFrame

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


class StreamTargeter:
    """Retarget stream frames onto ``robot`` with ``mapping``.

    Args:
        robot: the follower.
        mapping: the retarget mapping (e.g. ``bundled_mapping("so101")``).
        calibration: a calibration for this robot and mapping; None calibrates on
            the first frame (as its reference pose).
        method: IK method (default: the mapping's).
        filter: live filter of the retargeter (``"one_euro"`` or ``"none"``).
        pos_tol: IK position tolerance [m]. Tight by default: a warm-started solve
            that stops as soon as it is within a loose tolerance leaves the joints
            where they were until the error grows past it, then jumps; on the
            bundled clip 0.1 mm gives a p99 joint acceleration of 2 rad/s² where
            2 mm gives 11, and is no slower.
        sparse: keypoint frames to track (sparse tracking,
            :func:`robot_ik.retarget.sparse.sparse_frames`); the rest of the body comes
            from ``prior`` or, without one, from a rest-pose posture.
        prior: a :class:`~robot_ik.ik.StylePrior` for sparse tracking.
        balance: ``"com"`` keeps the centre of mass over the feet in contact
            (:mod:`robot_ik.retarget.balance`); ``None`` does not.
    """

    def __init__(
        self,
        robot: Robot,
        mapping: RetargetMap,
        *,
        calibration: Calibration | None = None,
        method: str | None = None,
        filter: str = "one_euro",
        pos_tol: float = 1e-4,
        sparse: tuple[str, ...] | None = None,
        prior: StylePrior | None = None,
        balance: str | None = None,
    ) -> None:
        if balance not in (None, "com"):
            raise InputError(
                f"live balance {balance!r}: give 'com' (zmp needs the whole clip, offline)"
            )
        self.balance = balance
        self.sparse = sparse
        self.prior = prior
        self.robot = robot
        self.mapping = mapping
        self.method = method
        self.filter = filter
        self.pos_tol = pos_tol
        self.retargeter: Retargeter | None = None
        self._cols: tuple[tuple[str, ...], NDArray[np.intp]] | None = None
        if calibration is not None:
            self._make(calibration)

    def _make(self, calibration: Calibration) -> None:
        from robot_ik.retarget.retargeter import Retargeter

        self.retargeter = Retargeter(
            self.robot,
            self.mapping,
            calibration,
            method=self.method,
            filter=self.filter,  # type: ignore[arg-type]
            pos_tol=self.pos_tol,
            balance=self.balance,
            **self._sparse_options(calibration),
        )

    def _sparse_options(self, calibration: Calibration) -> dict[str, Any]:
        if self.sparse is None:
            return {}
        from robot_ik.retarget.sparse import sparse_tasks

        tasks = sparse_tasks(self.robot, calibration, prior=self.prior)
        return {"keypoints": self.sparse, "extra_tasks": tasks}

    def _columns(self, frame: StreamFrame) -> NDArray[np.intp]:
        assert self.retargeter is not None
        if self._cols is None or self._cols[0] != frame.names:
            index = {n: i for i, n in enumerate(frame.names)}
            missing = [n for n in self.retargeter.names if n not in index]
            if missing:
                raise InputError(
                    f"stream frame lacks points {', '.join(missing[:8])} that the mapping "
                    f"needs; it has {', '.join(frame.names[:8])}..."
                )
            cols = np.array([index[n] for n in self.retargeter.names], dtype=np.intp)
            self._cols = (frame.names, cols)
        return self._cols[1]

    def _calibrate_on(self, frame: StreamFrame) -> None:
        from robot_ik.retarget.calibrate import calibrate

        log.info("calibrating on stream frame %d", frame.seq)
        self._make(calibrate(self.robot, self.mapping, frame_motion(frame), reference="first"))

    def __call__(self, frame: StreamFrame, q_prev: FloatArray) -> tuple[FloatArray, float]:
        """The wanted configuration for ``frame`` and its IK residual [m]."""
        if self.retargeter is None:
            self._calibrate_on(frame)
        ret = self.retargeter
        assert ret is not None
        cols = self._columns(frame)
        pos = np.asarray(frame.positions)[cols]
        rot = None
        if bool((ret.calibration.segment_index >= 0).any()):
            if not bool(np.all(np.asarray(frame.has_quaternion)[cols])):
                raise InputError("this mapping needs joint orientations; the frame has none")
            rot = quat_to_matrix(np.asarray(frame.quaternions)[cols])
        q = ret.step(pos, rot, t=float(frame.timestamp))
        return q, float(ret.last_error)


def frame_motion(frame: StreamFrame) -> HumanMotion:
    """One stream frame as a one-frame :class:`~robot_ik.retarget.human.HumanMotion`
    (its points' positions [m], and their rotations when every point carries one), for
    calibrating on it or retargeting it."""
    from robot_ik.retarget.human import HumanMotion

    rot = None
    if bool(np.all(frame.has_quaternion)):
        rot = quat_to_matrix(np.asarray(frame.quaternions))[None]
    return HumanMotion(
        names=frame.names,
        positions=np.asarray(frame.positions)[None],
        rotations=rot,
        frame_time=1.0 / 120.0,
    )
