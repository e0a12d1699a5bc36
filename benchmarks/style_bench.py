"""Style-based IK (Grochow et al. 2004) against plain IK, on held-out CMU motion.

Sparse tracking: both shared CMU walks (131_01 "start, walk, stop" and 02_01 "walk") are
retargeted onto op3 with the full mapping. A prior is learned from one clip and its
left/right mirror image (:func:`robot_ik.mocap.augment.mirror_motion`: a mirrored walk is
still a walk), and the other clip is tracked as a sequence (each frame's solve starts from
the previous frame's pose, as in teleop) from three points only (head and both hands). The
score is the mean error of every body origin of op3 against the full retarget, for

* plain IK with a rest-pose posture task (:func:`robot_ik.retarget.sparse.sparse_tasks`
  without a prior), and
* the same point tasks with a :class:`~robot_ik.ik.StyleTask` of the PCA and of the SGPLVM
  prior.

**No setting is chosen on the test clip.** Every setting of every method (plain IK's
posture weight; the prior's weight, the PCA's kept variance, the SGPLVM's latent
dimension) is chosen by cross-validation on the training clip alone: the training clip is
cut into ``CV_FOLDS`` contiguous parts, and for each part a prior is learned from the
other parts (and their mirror images) and the held-out part is tracked; the setting with
the lowest mean error over the parts is then used with a prior learned from the whole
training clip on the test clip. The test clip's errors at every setting of the grid are
reported beside it (``test_by_setting``) only to show how far the chosen setting is from
the best one in hindsight. Both role assignments run (``sparse``: train 131_01, test 02_01;
``sparse_reverse``: train 02_01, test 131_01).

Human figure: the 02_01 skeleton as a MuJoCo figure (ball joints), a PCA prior over its
frames; one walk frame's right hand is dragged 10 cm forward with the feet and the root
held. Plain IK (posture toward the frame's pose) against the prior: the pose's NLL under
the prior, and how many joints move by more than 2°.

Also the fit times and the median and 90th percentile of a solve, in the scored run and in
``TIME_REPEATS`` repeats of the chosen setting (the shared host's load comes and goes).
``--bundle`` writes the bundled prior ``robot_ik/data/prior_op3_walk.npz`` (PCA, both
walks). Results: ``benchmarks/results/style_bench.json``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from robot_ik.ik import (  # noqa: E402
    PositionTask,
    PostureTask,
    StylePrior,
    StyleTask,
    Task,
    build_problem,
    solve_problem,
)
from robot_ik.ik.style import advance_tasks, observe_tasks  # noqa: E402
from robot_ik.mocap import Motion, figure_from_motion, read_bvh  # noqa: E402
from robot_ik.mocap.augment import mirror_motion  # noqa: E402
from robot_ik.retarget import HumanMotion, Retargeter, bundled_mapping, calibrate  # noqa: E402
from robot_ik.retarget.calibrate import Calibration  # noqa: E402
from robot_ik.retarget.quality import body_origins_in_base_frame  # noqa: E402
from robot_ik.retarget.sparse import sparse_tasks  # noqa: E402
from robot_ik.robot import Robot  # noqa: E402
from robot_ik.stream import StreamFrame  # noqa: E402
from robot_ik.stream.replay import frames_from_motion  # noqa: E402
from robot_ik.teleop.tracked_points import (  # noqa: E402
    TrackedPointsTargeter,
    streamed_targets,
)

REPO = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("ROBOT_IK_DATA", str(REPO.parent / "shared" / "data"))) / "mocap"
OUT = REPO / "benchmarks" / "results" / "style_bench.json"
BUNDLED = REPO / "robot_ik" / "data" / "prior_op3_walk.npz"
TRAIN, TEST = "cmu_131_01_walk_3dsmax.bvh", "cmu_02_01_walk.bvh"
POINTS = ("head", "l_hand", "r_hand")
PLAIN_WEIGHTS = (0.0003, 0.001, 0.003, 0.01, 0.03)
STYLE_WEIGHTS = (0.0001, 0.0003, 0.001, 0.003)
DYNAMICS_WEIGHTS = (0.3, 1.0)
PROCESS_NOISES = (0.0, 1e-3)  # [rad²]
MATCH_WEIGHTS = (1.0, 3.0, 10.0)  # relative to the static prior's weight
MATCH_KS = (10, 20)
MATCH_LAGS = ((), (2, 4, 8))  # [tracked frames]
CV_FOLDS = 4
TIME_REPEATS = 3
FIRST_ITER = 200


def full_retarget(robot: Robot, clip: str | Motion) -> tuple[np.ndarray, Calibration]:
    """``(F, nq)`` configurations of the full retarget of a clip, and its calibration."""
    mapping = bundled_mapping(robot.name)
    human = HumanMotion.from_motion(clip if isinstance(clip, Motion) else read_bvh(DATA / clip))
    cal = calibrate(robot, mapping, human)
    traj = Retargeter(robot, mapping, cal).retarget(human)
    return traj.configurations(robot), cal


def body_positions(robot: Robot, q: np.ndarray) -> np.ndarray:
    robot.forward(q)
    return np.array(robot.data.xpos[1:])


def track(
    robot: Robot, Q: np.ndarray, cal: Calibration, soft: list[Task], *, every: int
) -> dict[str, Any]:
    """Track the three points of every ``every``-th frame of ``Q`` as a sequence (each
    solve starts from the previous frame's pose; the first, from the rest pose, gets
    ``FIRST_ITER`` iterations); errors against ``Q``."""
    points = [PositionTask(f, np.zeros(3)) for f in POINTS]
    prob = build_problem(robot, [*points, *soft], q0=cal.q_ref)
    q = cal.q_ref.copy()
    q[:3] = Q[0, :3]
    body, rel, reach, times = [], [], [], []
    for i in range(0, len(Q), every):
        P = np.array([robot.frame_pose(Q[i], f)[0] for f in POINTS])
        for t, p in zip(points, P, strict=True):
            t.set_target(p)
        observe_tasks(soft, P)
        prob.q0 = q
        t0 = time.perf_counter()
        res = solve_problem(prob, method="dls", max_iter=FIRST_ITER if i == 0 else 30, pos_tol=1e-3)
        times.append(time.perf_counter() - t0)
        q = np.array(res.q)
        advance_tasks(soft, robot, q)
        body.append(np.linalg.norm(body_positions(robot, q) - body_positions(robot, Q[i]), axis=1))
        rel.append(
            np.linalg.norm(
                body_origins_in_base_frame(robot, q) - body_origins_in_base_frame(robot, Q[i]),
                axis=1,
            )
        )
        reach.append(res.position_error)
    by_body = np.mean(body, axis=0)
    names = [robot.model.body(b).name for b in range(1, robot.model.nbody)]
    by_frame = np.mean(body, axis=1)
    return {
        "by_body_mm": {n: round(1e3 * float(e), 1) for n, e in zip(names, by_body, strict=True)},
        # the mean error of each tenth of the tracked frames, in order
        "by_tenth_mm": [round(1e3 * float(p.mean()), 1) for p in np.array_split(by_frame, 10)],
        "frames": len(body),
        "body_error_mm": 1e3 * float(by_body.mean()),
        "body_error_base_relative_mm": 1e3 * float(np.mean(rel)),
        "feet_error_mm": 1e3
        * float(np.mean([e for n, e in zip(names, by_body, strict=True) if "ank" in n])),
        "point_error_mm": 1e3 * float(np.mean(reach)),
        "point_error_max_mm": 1e3 * float(np.max(reach)),
        "solve_median_ms": 1e3 * float(np.median(times[1:])),
        "solve_p90_ms": 1e3 * float(np.percentile(times[1:], 90)),
    }


@dataclass(frozen=True)
class Setting:
    """One point of a method's grid: the soft task's weights and the prior's settings.

    ``method`` is ``"plain"``, ``"pca"``, ``"sgplvm"``, or a prior with a temporal part:
    ``"pca+lds"`` (latent linear dynamics of order 2) or ``"pca+match"`` (matching of the
    tracked points' recent window)."""

    method: str
    weight: float
    variance_kept: float | None = None
    latent_dim: int | None = None
    dynamics_weight: float = 0.0
    process_noise: float = 0.0
    match_weight: float = 0.0
    match_k: int = 10
    match_lags: tuple[int, ...] = ()
    match_source: str = "retarget"  # or "teleop": the teleop path's targets as features

    @property
    def key(self) -> str:
        base = self.method.split("+")[0]
        extra = {"pca": f" kept={self.variance_kept}", "sgplvm": f" d={self.latent_dim}"}
        out = f"w={self.weight}{extra.get(base, '')}"
        if self.method.endswith("+lds"):
            out += f" wd={self.dynamics_weight} noise={self.process_noise}"
        if self.method.endswith("+match"):
            out += f" wm={self.match_weight} k={self.match_k} lags={list(self.match_lags)}"
        if self.match_source != "retarget":
            out += f" points={self.match_source}"
        return out

    def fit(
        self,
        robot: Robot,
        examples: list[np.ndarray],
        every: int,
        *,
        frame_time: float | None = None,
        points: list[np.ndarray] | None = None,
    ) -> StylePrior | None:
        """The setting's prior of ``examples``; ``points``: each clip's tracked points
        (needed with ``match_source="teleop"``)."""
        base = self.method.split("+")[0]
        if base == "plain":
            return None
        temporal: dict[str, Any] = {"frame_step": every, "frame_time": frame_time}
        if self.method.endswith("+lds"):
            temporal |= {"dynamics_order": 2, "process_noise": self.process_noise}
        if self.method.endswith("+match"):
            temporal |= {
                "match_frames": POINTS,
                "match_k": self.match_k,
                "match_lags": self.match_lags,
            }
            if self.match_source == "teleop":
                if points is None:
                    raise ValueError("a teleop-source matching needs each clip's points")
                temporal["match_points"] = points
        if base == "pca":
            return StylePrior.fit(
                examples,
                robot=robot,
                method="pca",
                variance_kept=float(self.variance_kept or 0),
                **temporal,
            )
        return StylePrior.fit(
            examples, robot=robot, method="sgplvm", latent_dim=int(self.latent_dim or 3), **temporal
        )

    def tasks(self, robot: Robot, cal: Calibration, prior: StylePrior | None) -> list[Task]:
        if prior is None:
            return sparse_tasks(robot, cal, posture_weight=self.weight)
        return [
            StyleTask(
                prior,
                weight=self.weight,
                dynamics_weight=self.dynamics_weight,
                match_weight=self.match_weight,
            )
        ]

    def prior_key(self) -> tuple[object, ...]:
        return (
            self.method,
            self.variance_kept,
            self.latent_dim,
            self.process_noise,
            self.match_k,
            self.match_lags,
            self.match_source,
        )


GRIDS = {
    "plain": tuple(Setting("plain", w) for w in PLAIN_WEIGHTS),
    "pca": tuple(
        Setting("pca", w, variance_kept=v) for v in (0.9, 0.99, 0.999) for w in STYLE_WEIGHTS
    ),
    "sgplvm": tuple(Setting("sgplvm", w, latent_dim=d) for d in (2, 3, 5) for w in STYLE_WEIGHTS),
    "pca+lds": tuple(
        Setting("pca+lds", w, variance_kept=0.999, dynamics_weight=wd, process_noise=n)
        for n in PROCESS_NOISES
        for wd in DYNAMICS_WEIGHTS
        for w in STYLE_WEIGHTS[:3]
    ),
    "pca+match": tuple(
        Setting("pca+match", w, variance_kept=0.999, match_weight=wm, match_k=k, match_lags=lags)
        for lags in MATCH_LAGS
        for k in MATCH_KS
        for wm in MATCH_WEIGHTS
        for w in STYLE_WEIGHTS[1:3]
    ),
}
# the same matching learned from the teleop path's own targets of the examples
GRIDS["pca+match/teleop"] = tuple(
    Setting(
        "pca+match",
        s.weight,
        variance_kept=s.variance_kept,
        match_weight=s.match_weight,
        match_k=s.match_k,
        match_lags=s.match_lags,
        match_source="teleop",
    )
    for s in GRIDS["pca+match"]
)
SPARSE_METHODS = ("plain", "pca", "sgplvm", "pca+lds", "pca+match")


def evaluate(
    robot: Robot,
    grid: tuple[Setting, ...],
    examples: list[np.ndarray],
    Q: np.ndarray,
    cal: Calibration,
    *,
    every: int,
) -> dict[str, dict[str, float]]:
    """Track ``Q`` with a prior learned from ``examples`` at every setting of ``grid``."""
    priors: dict[tuple[object, ...], StylePrior | None] = {}
    out = {}
    for s in grid:
        if s.prior_key() not in priors:
            priors[s.prior_key()] = s.fit(robot, examples, every)
        out[s.key] = track(robot, Q, cal, s.tasks(robot, cal, priors[s.prior_key()]), every=every)
    return out


def cross_validate(
    robot: Robot,
    grid: tuple[Setting, ...],
    Q: np.ndarray,
    Qm: np.ndarray,
    cal: Calibration,
    *,
    every: int,
) -> dict[str, float]:
    """Mean body error [mm] per setting over ``CV_FOLDS`` contiguous held-out parts of ``Q``
    (each tracked with a prior of the other parts and their mirror images ``Qm``)."""
    cuts = np.linspace(0, len(Q), CV_FOLDS + 1).astype(int)
    errors: dict[str, list[float]] = {s.key: [] for s in grid}
    for a, b in itertools.pairwise(cuts):
        # the parts before and after the held-out one as separate clips (no transition
        # across the gap)
        clips = [c for c in (Q[:a], Q[b:], Qm[:a], Qm[b:]) if len(c)]
        runs = evaluate(robot, grid, clips, Q[a:b], cal, every=every)
        for k, r in runs.items():
            errors[k].append(r["body_error_mm"])
    return {k: float(np.mean(v)) for k, v in errors.items()}


def method_case(
    robot: Robot,
    grid: tuple[Setting, ...],
    train: tuple[np.ndarray, np.ndarray, Calibration],
    test: tuple[np.ndarray, Calibration],
    *,
    every: int,
) -> dict[str, Any]:
    """One method: the setting chosen by cross-validation on ``train``, its test result."""
    Q, Qm, cal_train = train
    cv = cross_validate(robot, grid, Q, Qm, cal_train, every=every)
    chosen = next(s for s in grid if s.key == min(cv, key=lambda k: cv[k]))
    t0 = time.perf_counter()
    prior = chosen.fit(robot, [Q, Qm], every)
    fit_s = time.perf_counter() - t0
    runs = evaluate(robot, grid, [Q, Qm], test[0], test[1], every=every)
    # the shared host's load comes and goes: the chosen setting's solve times, repeated
    repeats = [
        track(robot, test[0], test[1], chosen.tasks(robot, test[1], prior), every=every)
        for _ in range(TIME_REPEATS)
    ]
    return runs[chosen.key] | {
        "solve_median_ms_repeats": [r["solve_median_ms"] for r in repeats],
        "solve_p90_ms_repeats": [r["solve_p90_ms"] for r in repeats],
        "setting": chosen.key,
        "fit_s": fit_s,
        "components": getattr(getattr(prior, "_model", None), "k", None),
        "cv_error_mm_by_setting": cv,
        "test_error_mm_by_setting": {k: r["body_error_mm"] for k, r in runs.items()},
        "best_in_hindsight": min(runs, key=lambda k: runs[k]["body_error_mm"]),
    }


def likelihood_shift(
    robot: Robot, Q: np.ndarray, Qm: np.ndarray, Qte: np.ndarray
) -> dict[str, float]:
    """Mean NLL of the true poses under a PCA prior (99 % variance): of each held-out
    training part under a prior of the other parts, and of the test clip under a prior
    of the whole training clip. A gap says the test motion is not the examples' motion."""
    cuts = np.linspace(0, len(Q), CV_FOLDS + 1).astype(int)
    held = []
    for a, b in itertools.pairwise(cuts):
        keep = np.r_[0:a, b : len(Q)]
        prior = StylePrior.fit([Q[keep], Qm[keep]], robot=robot, method="pca")
        held += [prior.nll(robot, q) for q in Q[a:b]]
    prior = StylePrior.fit([Q, Qm], robot=robot, method="pca")
    return {
        "nll_training_held_out": float(np.mean(held)),
        "nll_test": float(np.mean([prior.nll(robot, q) for q in Qte])),
    }


def hindsight(
    robot: Robot,
    examples: list[np.ndarray],
    Qte: np.ndarray,
    cal: Calibration,
    chosen: Setting,
    *,
    every: int,
) -> dict[str, float]:
    """Is the error the prior's or the solve's? On every 5th tracked frame: the body error
    of the best example pose (with the test frame's true base, so only the joints
    count), and how often the true pose scores better than the tracked one in the
    tracking's own objective (point tasks + the chosen setting's style task, evaluated
    at the truth and at the solution; the truth scoring better would mean a local
    minimum of the solve)."""
    prior = chosen.fit(robot, examples, every)
    soft = chosen.tasks(robot, cal, prior)
    points = [PositionTask(f, np.zeros(3)) for f in POINTS]
    prob = build_problem(robot, [*points, *soft], q0=cal.q_ref)
    pool = np.concatenate(examples)[::3]
    best, truth_better, frames = [], 0, 0
    q = cal.q_ref.copy()
    q[:3] = Qte[0, :3]
    for n, i in enumerate(range(0, len(Qte), every)):
        P = np.array([robot.frame_pose(Qte[i], f)[0] for f in POINTS])
        for t, p in zip(points, P, strict=True):
            t.set_target(p)
        observe_tasks(soft, P)
        prob.q0 = q
        q = np.array(solve_problem(prob, method="dls", max_iter=200 if i == 0 else 30).q)
        if n % 5 == 0:
            cost = [sum(t.cost(robot, x) for t in [*points, *soft]) for x in (q, Qte[i])]
            truth_better += int(cost[1] < cost[0])
            frames += 1
            X = body_positions(robot, Qte[i])
            cand = pool.copy()
            cand[:, :7] = Qte[i, :7]
            best.append(
                min(np.linalg.norm(body_positions(robot, c) - X, axis=1).mean() for c in cand)
            )
        advance_tasks(soft, robot, q)
    return {
        "best_example_error_mm": 1e3 * float(np.mean(best)),
        "frames_truth_scores_better": truth_better,
        "frames_checked": frames,
    }


def sparse_case(every: int, *, train_clip: str = TRAIN, test_clip: str = TEST) -> dict[str, Any]:
    robot = Robot.load("op3")
    train = read_bvh(DATA / train_clip)
    Q, cal_train = full_retarget(robot, train)
    Qm = full_retarget(robot, mirror_motion(train))[0]
    Qte, cal = full_retarget(robot, test_clip)
    out: dict[str, Any] = {"train": train_clip, "test": test_clip, "train_frames": 2 * len(Q)}
    for name in SPARSE_METHODS:
        grid = GRIDS[name]
        out[name] = method_case(robot, grid, (Q, Qm, cal_train), (Qte, cal), every=every)
    out["likelihood_shift"] = likelihood_shift(robot, Q, Qm, Qte)
    for name in ("pca", "pca+match"):
        chosen = next(s for s in GRIDS[name] if s.key == out[name]["setting"])
        out[f"{name}_hindsight"] = hindsight(robot, [Q, Qm], Qte, cal, chosen, every=every)
    # against plain IK at its cross-validated weight, and at its best weight in hindsight
    plain_best = min(out["plain"]["test_error_mm_by_setting"].values())
    for name in SPARSE_METHODS[1:]:
        out[f"{name}_ratio"] = out[name]["body_error_mm"] / out["plain"]["body_error_mm"]
        out[f"{name}_ratio_vs_best_plain"] = out[name]["body_error_mm"] / plain_best
    return out


TELEOP_METHODS = ("plain", "pca", "sgplvm", "pca+match", "pca+match/teleop")


def streamed_points(motion: Motion) -> tuple[Any, Any]:
    """The clip's frames with the whole skeleton, and with only the head and hands (what
    ``robot-ik stream --only`` sends; the joints the op3 mapping reads for them)."""
    full = frames_from_motion(motion)
    mapping = bundled_mapping("op3")
    names = [next(h for h in mapping.keypoint(p).human if h in full.names) for p in POINTS]
    return full, full.only(names)


def teleop_track(
    robot: Robot,
    frames: list[StreamFrame],
    Q: np.ndarray,
    setting: Setting,
    prior: StylePrior | None,
    *,
    reference: StreamFrame | None,
    reference_q: np.ndarray | None = None,
) -> dict[str, Any]:
    """Follow a stream of the three points through the tracked-points targeter (in
    process, every frame, as ``robot-ik teleop --sparse head,hands`` does); errors of
    every body origin relative to the base against ``Q``."""
    if setting.method == "plain":
        weights = {"posture_weight": setting.weight}
    else:
        weights = {"style_weight": setting.weight, "match_weight": setting.match_weight}
    targeter = TrackedPointsTargeter(
        robot.copy(),
        bundled_mapping(robot.name),
        POINTS,
        prior=prior,
        reference=reference,
        reference_q=reference_q,
        **weights,
    )
    rel, reach, times = [], [], []
    q: np.ndarray | None = None
    for frame, q_true in zip(frames, Q, strict=True):
        t0 = time.perf_counter()
        q, err = targeter(frame, q)
        times.append(time.perf_counter() - t0)
        rel.append(
            np.linalg.norm(
                body_origins_in_base_frame(robot, q) - body_origins_in_base_frame(robot, q_true),
                axis=1,
            )
        )
        reach.append(err)
    return {
        "frames": len(rel),
        "body_error_base_relative_mm": 1e3 * float(np.mean(rel)),
        "point_error_max_mm": 1e3 * float(np.max(reach)),
        "solve_median_ms": 1e3 * float(np.median(times[1:])),
        "solve_p90_ms": 1e3 * float(np.percentile(times[1:], 90)),
    }


def teleop_evaluate(
    robot: Robot,
    grid: tuple[Setting, ...],
    examples: list[np.ndarray],
    frames: list[StreamFrame],
    Q: np.ndarray,
    *,
    frame_time: float,
    reference: StreamFrame | None,
    reference_q: np.ndarray | None = None,
    points: list[np.ndarray] | None = None,
) -> dict[str, dict[str, Any]]:
    """:func:`teleop_track` at every setting of ``grid`` (priors of ``examples``, whose
    frame period is ``frame_time`` [s]; ``points``: their teleop targets)."""
    priors: dict[tuple[object, ...], StylePrior | None] = {}
    out = {}
    for s in grid:
        if s.prior_key() not in priors:
            # a stream of every frame; the lags as times (learn-prior's default)
            priors[s.prior_key()] = s.fit(robot, examples, 1, frame_time=frame_time, points=points)
        out[s.key] = teleop_track(
            robot,
            frames,
            Q,
            s,
            priors[s.prior_key()],
            reference=reference,
            reference_q=reference_q,
        )
    return out


def teleop_targets(
    robot: Robot, frames: list[StreamFrame], Q: np.ndarray, parts: list[tuple[int, int]]
) -> list[np.ndarray]:
    """The teleop path's targets of the three points for each part ``[a, b)`` of a
    whole-skeleton stream, each part streamed alone from its own first frame (the full
    retarget's pose there as the reference pose), so no target sees another part."""
    mapping = bundled_mapping(robot.name)
    return [
        streamed_targets(robot, mapping, POINTS, frames[a:b], reference_q=Q[a])
        for a, b in parts
        if b > a
    ]


def teleop_cross_validate(
    robot: Robot, grid: tuple[Setting, ...], train: Motion, Q: np.ndarray, Qm: np.ndarray
) -> dict[str, float]:
    """Mean error [mm] per setting over ``CV_FOLDS`` held-out parts of the training clip,
    each streamed from its first frame (the whole skeleton of that frame and the full
    retarget's pose there as the reference: a part starts mid-walk, not in a T-pose);
    a teleop-source matching learns from the other parts, each streamed alone."""
    full, points = streamed_points(train)
    full_m = list(frames_from_motion(mirror_motion(train)))
    teleop = any(s.match_source == "teleop" for s in grid)
    cuts = np.linspace(0, len(Q), CV_FOLDS + 1).astype(int)
    errors: dict[str, list[float]] = {s.key: [] for s in grid}
    for a, b in itertools.pairwise(cuts):
        clips = [c for c in (Q[:a], Q[b:], Qm[:a], Qm[b:]) if len(c)]
        parts = [(0, a), (b, len(Q))]
        targets = None
        if teleop:
            targets = teleop_targets(robot, list(full), Q, parts)
            targets += teleop_targets(robot, full_m, Qm, parts)
        runs = teleop_evaluate(
            robot,
            grid,
            clips,
            list(points[a:b]),
            Q[a:b],
            frame_time=train.frame_time,
            reference=full[a],
            reference_q=Q[a],
            points=targets,
        )
        for k, r in runs.items():
            errors[k].append(r["body_error_base_relative_mm"])
    return {k: float(np.mean(v)) for k, v in errors.items()}


def teleop_case(*, train_clip: str = TRAIN, test_clip: str = TEST) -> dict[str, Any]:
    """The teleop path: the test clip's head and hands as ``robot-ik stream --only`` sends
    them, followed by :class:`TrackedPointsTargeter` with the test clip's first frame
    (whole skeleton, ``--calibrate-from CLIP``) as the reference; beside it the same
    setting with the stream's own first frame as the reference (the robot's reference
    pose: what the stream alone gives). ``pca+match/teleop`` learns its matching from the
    teleop targets of the training clip and its mirror image (:func:`teleop_targets`)."""
    robot = Robot.load("op3")
    train = read_bvh(DATA / train_clip)
    Q = full_retarget(robot, train)[0]
    Qm = full_retarget(robot, mirror_motion(train))[0]
    test = read_bvh(DATA / test_clip)
    Qte = full_retarget(robot, test)[0]
    full, stream = streamed_points(test)
    frames = list(stream)
    whole = [(0, len(Q))]
    targets = teleop_targets(robot, list(frames_from_motion(train)), Q, whole)
    targets += teleop_targets(robot, list(frames_from_motion(mirror_motion(train))), Qm, whole)
    out: dict[str, Any] = {"train": train_clip, "test": test_clip, "stream_hz": full.rate}
    for name in TELEOP_METHODS:
        grid = GRIDS[name]
        cv = teleop_cross_validate(robot, grid, train, Q, Qm)
        chosen = next(s for s in grid if s.key == min(cv, key=lambda k: cv[k]))
        runs = teleop_evaluate(
            robot,
            grid,
            [Q, Qm],
            frames,
            Qte,
            frame_time=train.frame_time,
            reference=full[0],
            points=targets,
        )
        prior = chosen.fit(robot, [Q, Qm], 1, frame_time=train.frame_time, points=targets)
        bare = teleop_track(robot, frames, Qte, chosen, prior, reference=None)
        out[name] = runs[chosen.key] | {
            "setting": chosen.key,
            "stream_reference": bare,
            "cv_error_mm_by_setting": cv,
            "test_error_mm_by_setting": {
                k: r["body_error_base_relative_mm"] for k, r in runs.items()
            },
            "best_in_hindsight": min(runs, key=lambda k: runs[k]["body_error_base_relative_mm"]),
        }
    plain = out["plain"]
    for name in TELEOP_METHODS[1:]:
        e = out[name]
        e["ratio"] = e["body_error_base_relative_mm"] / plain["body_error_base_relative_mm"]
        e["stream_reference"]["ratio"] = (
            e["stream_reference"]["body_error_base_relative_mm"]
            / plain["stream_reference"]["body_error_base_relative_mm"]
        )
    return out


def drag_case() -> dict[str, Any]:
    """Drag the right hand of a walk frame of the human figure 10 cm forward."""
    motion = read_bvh(DATA / TEST)
    fig = figure_from_motion(motion)
    robot = fig.robot
    Q = fig.q_from_values(motion.values[30:])  # the walk (the clip starts in a T-pose)
    prior = StylePrior.fit(Q, robot=robot, method="pca")
    q0 = Q[len(Q) // 2]
    hand, feet = "RightHand", ("LeftFoot", "RightFoot")
    forward = fig.up @ np.array([0.0, 0.0, 1.0])  # the BVH's z (the walking direction)
    goal = robot.frame_pose(q0, hand)[0] + 0.10 * forward
    held = [PositionTask(f, robot.frame_pose(q0, f)[0], weight=2.0) for f in feet]
    root = np.zeros(robot.nv)
    root[:6] = 1.0
    hold_root = PostureTask(q0, gains=root, weight=2.0)
    other = np.ones(robot.nv)
    other[:6] = 0.0
    out: dict[str, Any] = {"clip": TEST, "nll_frame": prior.nll(robot, q0)}
    cases: dict[str, Task] = {
        "plain": PostureTask(q0, gains=other, weight=0.05),
        "style": StyleTask(prior, weight=0.003),
    }
    for name, soft in cases.items():
        tasks = [PositionTask(hand, goal), *held, hold_root, soft]
        res = solve_problem(build_problem(robot, tasks, q0=q0), method="dls", max_iter=200)
        d = robot.difference(q0, res.q)
        moved = [
            jt.name
            for jt in robot.joints
            if jt.type == "ball"
            and np.degrees(np.linalg.norm(d[jt.dof_adr : jt.dof_adr + 3])) > 2.0
        ]
        out[name] = {
            "hand_error_mm": 1e3 * float(np.linalg.norm(robot.frame_pose(res.q, hand)[0] - goal)),
            "nll": prior.nll(robot, res.q),
            "joints_moved_over_2deg": len(moved),
            "moved": moved,
        }
    return out


def bundle() -> None:
    robot = Robot.load("op3")
    Q = [full_retarget(robot, clip)[0] for clip in (TRAIN, TEST)]
    StylePrior.fit(Q, robot=robot, method="pca").save(BUNDLED)
    print(f"wrote {BUNDLED} ({BUNDLED.stat().st_size} bytes)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=2, help="track every N-th test frame")
    ap.add_argument("--bundle", action="store_true", help="write the bundled op3 prior")
    ap.add_argument(
        "--teleop-only", action="store_true", help="print the teleop case only (no results file)"
    )
    args = ap.parse_args()
    if args.bundle:
        bundle()
        return
    if args.teleop_only:
        print(json.dumps(teleop_case(), indent=2))
        return
    res = {
        "machine": platform.processor() or platform.machine(),
        "sparse": sparse_case(args.every),
        # the same with the clips' roles swapped: a short walk teaches a prior for a clip
        # that also starts and stops
        "sparse_reverse": sparse_case(args.every, train_clip=TEST, test_clip=TRAIN),
        "teleop": teleop_case(),
        "drag": drag_case(),
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
