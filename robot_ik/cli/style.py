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


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add the ``learn-prior`` subcommand."""
    p = subparsers.add_parser(
        "learn-prior",
        help="learn a pose prior (style-based IK) from retargeted trajectories",
        description=(
            "Learn a pose prior (Grochow et al. 2004) from the frames of one or more "
            "trajectory .npz files of one robot; use it with `robot-ik retarget --sparse "
            "head,hands --prior FILE`."
        ),
    )
    p.add_argument("trajectories", nargs="+", help="trajectory .npz files (robot-ik retarget)")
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

    trajs = [Trajectory.load(p) for p in args.trajectories]
    names = {t.robot for t in trajs}
    if len(names) != 1:
        raise InputError(f"the trajectories are of several robots ({', '.join(sorted(names))})")
    if int(args.every) < 1:
        raise InputError(f"--every must be >= 1, got {args.every}")
    robot = Robot.load(names.pop())
    examples = [t.configurations(robot)[:: int(args.every)] for t in trajs]
    match_frames, match_lags, match_k = _match_options(args)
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
        frame_time=_frame_time(trajs, int(args.every)),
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
        "seconds": seconds,
        "out": str(out),
    }
    print_summary(summary, as_json=args.json)
    return 0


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
