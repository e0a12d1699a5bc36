"""``robot-ik learn-prior TRAJ.npz... --out prior.npz``, and the sparse-tracking options
``--sparse`` / ``--prior`` that ``robot-ik retarget`` shares."""

from __future__ import annotations

import argparse
import json
import time
from typing import TYPE_CHECKING

import numpy as np

from robot_ik.errors import InputError

if TYPE_CHECKING:
    from robot_ik.retarget.trajectory import Trajectory
    from robot_ik.robot import Robot


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add the ``learn-prior`` subcommand."""
    p = subparsers.add_parser(
        "learn-prior",
        help="learn a pose prior (style-based IK) from retargeted trajectories",
        description=(
            "Learn a pose prior (Grochow et al. 2004) from the frames of one or more "
            "trajectory .npz files of one robot, or of BVH clips retargeted fully here "
            "(--from-clip); use it with `robot-ik retarget --sparse head,hands --prior "
            "FILE`, or, learned --for teleop, with `robot-ik teleop --sparse head,hands "
            "--prior FILE --calibrate-from CLIP`."
        ),
    )
    p.add_argument("trajectories", nargs="*", help="trajectory .npz files (robot-ik retarget)")
    p.add_argument(
        "--from-clip",
        action="append",
        default=[],
        metavar="CLIP",
        help="a BVH clip to retarget fully onto --robot as examples (repeatable; "
        "instead of trajectories)",
    )
    p.add_argument("--robot", default=None, help="with --from-clip: bundled model name")
    p.add_argument("--map", dest="map_file", default=None, help="with --from-clip: mapping TOML")
    p.add_argument(
        "--mirror",
        action="store_true",
        help="with --from-clip: also each clip's left/right mirror image",
    )
    p.add_argument(
        "--for",
        dest="path",
        default="retarget",
        choices=("retarget", "teleop"),
        help="which path's tracked points the matching compares (retarget): teleop "
        "streams each clip's --match points through the three-point teleop targeter "
        "(needs --from-clip; --match is then teleop's --sparse spec, e.g. head,hands)",
    )
    p.add_argument("--out", required=True, help="prior .npz to write")
    p.add_argument("--method", default="pca", choices=("pca", "sgplvm"), help="model (pca)")
    p.add_argument("--components", type=int, default=None, help="PCA components (auto)")
    p.add_argument("--latent-dim", type=int, default=3, help="SGPLVM latent dimension (3)")
    p.add_argument("--active", type=int, default=64, help="SGPLVM active-set size (64)")
    p.add_argument("--every", type=int, default=1, help="use every N-th frame (1)")
    p.add_argument(
        "--match",
        default=None,
        help="robot frames of the tracked points, head first, e.g. head,l_hand,r_hand: "
        "also learn the matching of their recent window (a prior for sparse tracking)",
    )
    p.add_argument(
        "--match-lags",
        default="4,8,16",
        help="with --match: tracked frames back whose points are matched too (4,8,16)",
    )
    p.add_argument("--match-k", type=int, default=10, help="with --match: examples averaged (10)")
    p.add_argument(
        "--dynamics-order", type=int, default=0, help="order of the latent dynamics (0: none)"
    )
    p.add_argument(
        "--frame-step",
        type=int,
        default=1,
        help="example frames (after --every) between two tracked frames (1)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_cmd_learn_prior)


def add_sparse_arguments(p: argparse.ArgumentParser) -> None:
    """``--sparse POINTS`` and ``--prior FILE`` on a retargeting command."""
    p.add_argument(
        "--sparse",
        default=None,
        help="track only these keypoints, e.g. head,hands (VR headset and controllers)",
    )
    p.add_argument(
        "--prior",
        default=None,
        help="with --sparse: a pose prior .npz (robot-ik learn-prior) or a bundled name "
        "(op3_walk); without it, plain IK with a rest-pose posture",
    )


def _cmd_learn_prior(args: argparse.Namespace) -> int:
    from robot_ik.ik.style import StylePrior
    from robot_ik.retarget.trajectory import Trajectory
    from robot_ik.robot import Robot

    if int(args.every) < 1:
        raise InputError(f"--every must be >= 1, got {args.every}")
    if bool(args.trajectories) == bool(args.from_clip):
        raise InputError("give trajectory .npz files or --from-clip CLIP (one of the two)")
    match_frames, match_lags, match_k = _match_options(args)
    points = None
    frame_time: float | None
    if args.from_clip:
        robot, examples, points, frame_time, match_frames = _clip_examples(args, match_frames)
    else:
        if args.path == "teleop":
            raise InputError("--for teleop learns from clips: give --from-clip CLIP.bvh")
        trajs = [Trajectory.load(p) for p in args.trajectories]
        names = {t.robot for t in trajs}
        if len(names) != 1:
            robots = ", ".join(sorted(names))
            raise InputError(f"the trajectories are of several robots ({robots})")
        robot = Robot.load(names.pop())
        examples = [t.configurations(robot)[:: int(args.every)] for t in trajs]
        frame_time = _frame_time(trajs, int(args.every))
    t0 = time.perf_counter()
    prior = StylePrior.fit(
        examples,
        robot=robot,
        method=args.method,
        n_components=args.components,
        latent_dim=args.latent_dim,
        active=args.active,
        dynamics_order=int(args.dynamics_order),
        frame_step=int(args.frame_step),
        match_frames=match_frames,
        match_lags=match_lags,
        match_k=match_k,
        frame_time=frame_time,
        match_points=points,
    )
    seconds = time.perf_counter() - t0
    out = prior.save(args.out)
    summary = {
        "robot": robot.name,
        "method": prior.method,
        "frames": sum(len(e) for e in examples),
        "features": prior.num_features,
        "dynamics_order": prior.dynamics_order,
        "match_frames": ",".join(prior.match_frames),
        "for": args.path,
        "seconds": seconds,
        "out": str(out),
    }
    print_summary(summary, as_json=args.json)
    return 0


def _clip_examples(
    args: argparse.Namespace, match: list[str]
) -> tuple[Robot, list[np.ndarray], list[np.ndarray] | None, float, list[str]]:
    """The examples of ``--from-clip`` clips (and their mirror images with
    ``--mirror``): the robot, each clip's full retarget, with ``--for teleop`` each
    clip's teleop targets of the ``--match`` points, the frame period [s] and the
    robot frames the matching reads."""
    from pathlib import Path

    from robot_ik.mocap import read_bvh
    from robot_ik.mocap.augment import mirror_motion
    from robot_ik.retarget.pipeline import mapping_for
    from robot_ik.retarget.sparse import sparse_frames
    from robot_ik.robot import load_robot
    from robot_ik.teleop.tracked_points import full_retarget, teleop_examples

    if args.robot is None:
        raise InputError("--from-clip needs --robot NAME (the robot to retarget onto)")
    if args.path == "teleop" and not match:
        raise InputError("--for teleop learns a matching: give --match, e.g. head,hands")
    robot = load_robot(args.robot)
    paths = [Path(c) for c in args.from_clip]
    bad = [str(c) for c in paths if c.suffix.lower() != ".bvh" or not c.is_file()]
    if bad:
        raise InputError(f"--from-clip takes existing .bvh files; not one: {', '.join(bad)}")
    mapping = mapping_for(robot, args.map_file, paths[0])
    motions = [read_bvh(c) for c in paths]
    if args.mirror:
        motions += [mirror_motion(m) for m in motions]
    every = int(args.every)
    if args.path == "teleop":
        tracked = sparse_frames(mapping, ",".join(match))
        pairs = [teleop_examples(robot, mapping, m, tracked) for m in motions]
        examples = [q[::every] for q, _ in pairs]
        points: list[np.ndarray] | None = [p[::every] for _, p in pairs]
        match = [mapping.keypoint(k).frame for k in tracked]
    else:
        examples = [full_retarget(robot, mapping, m)[::every] for m in motions]
        points = None
    return robot, examples, points, float(motions[0].frame_time) * every, match


def _frame_time(trajs: list[Trajectory], every: int) -> float | None:
    """The examples' frame period [s]: the median step of the trajectories'
    timestamps times ``every`` (None when no trajectory has two frames)."""
    steps = np.concatenate([np.diff(np.asarray(t.timestamps, dtype=float)) for t in trajs])
    steps = steps[np.isfinite(steps) & (steps > 0)]
    return float(np.median(steps)) * every if len(steps) else None


def _match_options(args: argparse.Namespace) -> tuple[list[str], list[int], int]:
    """``StylePrior.fit``'s ``match_frames``, ``match_lags`` and ``match_k`` from
    ``--match``, ``--match-lags`` and ``--match-k`` (no frames without ``--match``)."""
    if args.match is None:
        return [], [], int(args.match_k)
    frames = [f.strip() for f in str(args.match).split(",") if f.strip()]
    try:
        lags = [int(g) for g in str(args.match_lags).split(",") if g.strip()]
    except ValueError:
        raise InputError(
            f"--match-lags must be integers like 4,8,16; got {args.match_lags!r}"
        ) from None
    return frames, lags, int(args.match_k)


def print_summary(summary: dict[str, object], *, as_json: bool) -> None:
    """A command's summary: one JSON object, or a two-column table."""
    if as_json:
        print(json.dumps(summary))
    else:
        print("\n".join(f"{k:<9} {v}" for k, v in summary.items()))
