"""Sparse tracking: a whole robot pose from a few tracked points (a VR headset and two
hand controllers), with a pose prior or a rest-pose posture for the rest of the body.

A sparse spec names points by the mapping's frames: ``"head,hands"``. A name is a
keypoint frame (``head``), or a plural that picks every keypoint frame ending in
``_<singular>`` (``hands`` → ``l_hand``, ``r_hand``). The tasks of the untracked body are:

* with a :class:`~robot_ik.ik.StylePrior` (Grochow et al. 2004): a
  :class:`~robot_ik.ik.StyleTask`, the most likely pose that meets the points;
* without one: plain IK with a posture task toward the calibration's rest pose on every
  hinge and on the base's orientation (kept upright).

A prior with temporal parts (latent dynamics, matching of the tracked points' recent
window; :class:`~robot_ik.ik.StylePrior`) needs each frame's tracked points before its
solve and the solved pose after it: a tracking loop holds a :class:`TemporalInputs` of
its tasks and calls :meth:`~TemporalInputs.before` and :meth:`~TemporalInputs.after`
(only past frames reach a solve, as in teleop).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
from robot_ik.ik import PostureTask, StylePrior, StyleTask, Task
from robot_ik.retarget.calibrate import Calibration
from robot_ik.retarget.mapping import RetargetMap
from robot_ik.robot import Robot

__all__ = [
    "MATCH_WEIGHT",
    "POSTURE_WEIGHT",
    "STYLE_WEIGHT",
    "TemporalInputs",
    "sparse_frames",
    "sparse_tasks",
]

STYLE_WEIGHT = 0.001
"""Default weight of the style task against the point tasks (their errors in metres).
``benchmarks/style_bench.py`` chooses each method's settings by cross-validation on the
training clip only (op3, two CMU walks): for the PCA prior it chose 0.001 with 131_01 as
the training clip and 0.003 with 02_01."""
MATCH_WEIGHT = 1.0
"""Default weight of a prior's point matching relative to the style weight. The
matching's rows then weigh 0.001 against the points, the row weight the bench's
cross-validation chose (``benchmarks/style_bench.py``: 3 at the style weight 0.0003,
training clip 131_01); through the retargeter, CMU 131_01 (and its mirror image) as the
examples and 02_01 tracked from head and hands, it gave 28.6 mm of body error against
36.9 mm without the matching (3 here: 29.0 mm)."""
POSTURE_WEIGHT = 0.001
"""Default weight of the rest-pose posture of plain sparse IK: the weight the same
cross-validation chose with 02_01 as the training clip (with 131_01 it chose 0.03, a
worse weight on the held-out clip)."""


def sparse_frames(mapping: RetargetMap, spec: str) -> tuple[str, ...]:
    """The keypoint names a sparse spec picks (see the module docstring).

    Raises:
        InputError: an empty spec, or a name that picks no keypoint (lists the frames).
    """
    frames = mapping.names
    out: list[str] = []
    names = [n.strip() for n in spec.split(",") if n.strip()]
    if not names:
        raise InputError(f"empty sparse spec {spec!r}; give e.g. 'head,hands'")
    for n in names:
        picked = [n] if n in frames else []
        if not picked and n.endswith("s"):
            picked = [f for f in frames if f.endswith("_" + n[:-1])]
        if not picked:
            raise InputError(
                f"sparse point {n!r} names no keypoint of {mapping.robot}; keypoints: "
                f"{', '.join(frames)} (a plural such as 'hands' picks l_hand and r_hand)"
            )
        out += [f for f in picked if f not in out]
    return tuple(out)


def sparse_tasks(
    robot: Robot,
    calibration: Calibration,
    *,
    prior: StylePrior | None = None,
    style_weight: float = STYLE_WEIGHT,
    match_weight: float = MATCH_WEIGHT,
    posture_weight: float = POSTURE_WEIGHT,
) -> list[Task]:
    """The tasks for the untracked body (see the module docstring).

    Raises:
        InputError: a prior learned on another robot.
    """
    if prior is not None:
        if prior.robot_name != robot.name:
            raise InputError(
                f"the prior was learned on robot {prior.robot_name!r}; this is {robot.name!r}"
            )
        return [StyleTask(prior, weight=style_weight, match_weight=match_weight)]
    gains = np.zeros(robot.nv)
    for jt in robot.joints:
        if jt.type == "free":
            gains[jt.dof_adr + 3 : jt.dof_adr + 6] = 1.0  # orientation, not position
        else:
            gains[jt.dof_adr : jt.dof_adr + jt.nv] = 1.0
    return [PostureTask(calibration.q_ref, gains=gains, weight=posture_weight)]


@dataclass(frozen=True)
class TemporalInputs:
    """The style tasks of a tracking loop and, for each, the columns of the loop's
    targets that hold its prior's matched points (see the module docstring)."""

    tasks: tuple[StyleTask, ...]
    columns: tuple[NDArray[np.intp] | None, ...]

    @classmethod
    def of(cls, tasks: Sequence[Task], frames: Sequence[str]) -> TemporalInputs:
        """The style tasks among ``tasks``; ``frames``: the robot frame of each target
        column of the loop (``""`` for a column it does not track).

        Raises:
            InputError: a prior matches points of a frame the loop does not track.
        """
        style = tuple(t for t in tasks if isinstance(t, StyleTask))
        cols: list[NDArray[np.intp] | None] = []
        for t in style:
            want = t.prior.match_frames
            missing = [f for f in want if not f or f not in frames]
            if missing:
                raise InputError(
                    f"the prior matches points of frames {', '.join(want)}; the tracked "
                    f"points are {', '.join(f for f in frames if f)} (missing "
                    f"{', '.join(missing)})"
                )
            cols.append(
                np.array([list(frames).index(f) for f in want], dtype=np.intp) if want else None
            )
        return cls(style, tuple(cols))

    def before(self, targets: ArrayLike, *, t: float | None = None) -> None:
        """The frame's target positions (N, 3) [m] (one row per target column), before
        its solve, and its timestamp ``t`` [s] if known (a matching's lags are then
        times back; :meth:`~robot_ik.ik.StyleTask.observe`)."""
        P = np.asarray(targets, dtype=float)
        for task, c in zip(self.tasks, self.columns, strict=True):
            if c is not None:
                task.observe(P[c], t=t)

    def after(self, robot: Robot, q: ArrayLike) -> None:
        """The frame's final pose ``q`` (nq,), after its solve."""
        for t in self.tasks:
            t.advance(robot, q)

    def reset(self) -> None:
        """A new sequence starts: the tasks forget the frames tracked so far."""
        for t in self.tasks:
            t.reset()
