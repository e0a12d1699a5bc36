"""A pose prior for three-point teleop learned from the teleop path's own points:
example clips retargeted fully, their head and hands streamed through the tracked-points
targeter, the matching fitted with those targets as its features."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robot_ik import InputError, Robot, read_bvh
from robot_ik.ik import StylePrior
from robot_ik.retarget import bundled_mapping
from robot_ik.retarget.quality import body_origins_in_base_frame
from robot_ik.retarget.sparse import sparse_frames
from robot_ik.stream.replay import frames_from_motion
from robot_ik.teleop.tracked_points import (
    TrackedPointsTargeter,
    streamed_targets,
    teleop_examples,
)

THREE = ["head", "left_hand", "right_hand"]


@pytest.fixture(scope="module")
def op3() -> Robot:
    return Robot.load("op3")


@pytest.fixture(scope="module")
def short_clip(mocap_dir: Path) -> object:
    return read_bvh(mocap_dir / "cmu_02_01_walk.bvh").slice(0, 90)


def test_the_features_are_the_targeters_points(op3: Robot, short_clip: object) -> None:
    """Round trip on a short clip: the learned points are what the targeter gives the
    head-and-hands stream of the clip (its first frame, whole skeleton, the reference),
    and a matching of one neighbour fed those points returns the pose of that frame."""
    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")
    Q, P = teleop_examples(op3, mapping, short_clip, points)  # type: ignore[arg-type]
    assert Q.shape == (90, op3.nq) and P.shape == (90, 3, 3)
    full = frames_from_motion(short_clip)
    stream = full.only(THREE)
    targeter = TrackedPointsTargeter(
        op3.copy(), mapping, points, reference=full[0], reference_q=Q[0]
    )
    for k in (0, 30, 89):
        np.testing.assert_allclose(P[k], targeter.targets(stream[k])[0], atol=1e-12)
    # the targets are not the full retarget's keypoints (the reason to learn from them)
    K = np.array([[op3.frame_pose(q, f)[0] for f in points] for q in Q])
    assert np.abs(P[1:] - K[1:]).max() > 5e-3
    prior = StylePrior.fit(
        Q, robot=op3, variance_kept=0.999, match_frames=points, match_k=1, match_points=[P]
    )
    for t in (10, 45, 80):
        np.testing.assert_allclose(prior.match_pose([P[t]]), prior.features(op3, Q[t]))


def test_a_teleop_prior_beats_plain_ik_on_the_teleop_path(mocap_dir: Path, op3: Robot) -> None:
    """A matching prior learned from 131_01's (and its mirror image's) teleop targets
    follows 02_01's body on the three-point path nearer the full retarget than plain IK
    (base-relative body error over the first 240 frames: 21.6 against 25.4 mm measured)."""
    from robot_ik.mocap.augment import mirror_motion
    from robot_ik.teleop.tracked_points import full_retarget

    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")
    train = read_bvh(mocap_dir / "cmu_131_01_walk_3dsmax.bvh")
    pairs = [teleop_examples(op3, mapping, m, points) for m in (train, mirror_motion(train))]
    prior = StylePrior.fit(
        [q for q, _ in pairs],
        robot=op3,
        variance_kept=0.999,
        match_frames=points,
        match_lags=(2, 4, 8),
        frame_time=train.frame_time,
        match_points=[p for _, p in pairs],
    )
    test = read_bvh(mocap_dir / "cmu_02_01_walk.bvh")
    truth = full_retarget(op3, mapping, test)
    full = frames_from_motion(test)
    stream = full.only(THREE)
    errors = {}
    for name, p in (("plain", None), ("prior", prior)):
        targeter = TrackedPointsTargeter(op3.copy(), mapping, points, prior=p, reference=full[0])
        q = op3.q_neutral
        body = []
        for k in range(240):
            q, _ = targeter(stream[k], q)
            body.append(
                np.linalg.norm(
                    body_origins_in_base_frame(op3, q) - body_origins_in_base_frame(op3, truth[k]),
                    axis=1,
                )
            )
        errors[name] = float(np.mean(body))
    assert errors["prior"] < 0.95 * errors["plain"], errors


def test_bad_teleop_prior_input_is_refused(op3: Robot, short_clip: object) -> None:
    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")
    full = frames_from_motion(short_clip)
    with pytest.raises(InputError, match="first frame with the whole skeleton"):
        streamed_targets(op3, mapping, points, list(full.only(THREE)))
    with pytest.raises(InputError, match="first frame with the whole skeleton"):
        streamed_targets(op3, mapping, points, [])
    Q = np.tile(op3.q_neutral, (40, 1))
    Q[:, 10] += np.linspace(0.0, 0.5, 40)
    with pytest.raises(InputError, match=r"match_points of clip 0 must be finite, shape \(40, 3"):
        StylePrior.fit(Q, robot=op3, match_frames=points, match_points=[np.zeros((39, 3, 3))])
    nan = np.zeros((40, 3, 3))
    nan[5, 1, 2] = np.nan
    with pytest.raises(InputError, match="must be finite"):
        StylePrior.fit(Q, robot=op3, match_frames=points, match_points=[nan])
    with pytest.raises(InputError, match="match_points needs match_frames and one array"):
        StylePrior.fit(Q, robot=op3, match_points=[np.zeros((40, 3, 3))])
    with pytest.raises(InputError, match="one array per clip"):
        StylePrior.fit([Q, Q], robot=op3, match_frames=points, match_points=[np.zeros((40, 3, 3))])


def test_cli_learns_a_prior_for_teleop_from_a_clip(
    mocap_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """learn-prior --from-clip CLIP --robot op3 --for teleop --match head,hands writes a
    matching prior of the clip and its mirror image that the teleop targeter takes;
    inconsistent options are refused with one line (exit 2)."""
    from robot_ik.cli import main

    clip = str(mocap_dir / "cmu_02_01_walk.bvh")
    out = tmp_path / "teleop.npz"
    args = ["learn-prior", "--from-clip", clip, "--robot", "op3", "--mirror", "--for", "teleop"]
    assert main([*args, "--match", "head,hands", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["for"] == "teleop" and summary["match_frames"] == "head,l_hand,r_hand"
    assert summary["frames"] == 2 * 344
    prior = StylePrior.load(out)
    mapping = bundled_mapping("op3")
    stream = frames_from_motion(read_bvh(clip)).only(THREE)
    targeter = TrackedPointsTargeter(
        Robot.load("op3"),
        mapping,
        sparse_frames(mapping, "head,hands"),
        prior=prior,
        reference=frames_from_motion(read_bvh(clip))[0],
    )
    q, err = targeter(stream[0], Robot.load("op3").q_neutral)
    assert np.isfinite(q).all() and err < 0.01
    traj = tmp_path / "t.npz"
    bad_cases = [
        (
            ["learn-prior", "--from-clip", clip, "--for", "teleop", "--match", "head,hands"],
            "--from-clip needs --robot",
        ),
        (
            ["learn-prior", "--from-clip", clip, "--robot", "op3", "--for", "teleop"],
            "--for teleop learns a matching",
        ),
        (
            ["learn-prior", "--from-clip", str(tmp_path / "none.bvh"), "--robot", "op3"],
            "--from-clip takes existing .bvh files",
        ),
        (
            ["learn-prior", str(traj), "--for", "teleop", "--match", "head,hands"],
            "--for teleop learns from clips",
        ),
        (["learn-prior", "--robot", "op3"], "give trajectory .npz files or --from-clip"),
    ]
    for argv, message in bad_cases:
        assert main([*argv, "--out", str(tmp_path / "x.npz")]) == 2
        assert message in capsys.readouterr().err
