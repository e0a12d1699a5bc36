"""Live sparse tracking from a stream of three points (a VR headset and two hand
controllers): the targeter on the CMU walk, and the whole chain as a user runs it:
``robot-ik stream --only`` → UDP → ``robot-ik teleop --sparse head,hands --bus sim``."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robot_ik import InputError, Robot, read_bvh
from robot_ik.retarget import bundled_mapping
from robot_ik.retarget.quality import body_origins_in_base_frame
from robot_ik.retarget.sparse import sparse_frames
from robot_ik.retarget.trajectory import Trajectory
from robot_ik.stream import StreamFrame, encode
from robot_ik.stream.replay import ClipSource, frames_from_motion
from robot_ik.teleop.controller import State
from robot_ik.teleop.safety import SafetyFilter
from robot_ik.teleop.stream_targeter import StreamTargeter
from robot_ik.teleop.tracked_points import SparseTargeter, TrackedPointsTargeter

THREE = ["head", "left_hand", "right_hand"]


@pytest.fixture(scope="module")
def walk(mocap_dir: Path) -> ClipSource:
    return frames_from_motion(read_bvh(mocap_dir / "cmu_02_01_walk.bvh")).only(THREE)


@pytest.fixture(scope="module")
def op3() -> Robot:
    return Robot.load("op3")


def test_three_points_drive_the_whole_humanoid(walk: ClipSource, op3: Robot) -> None:
    """Head and hands only: the robot's head and hands meet their targets (the points'
    displacements, scaled), the whole pose stays finite and inside the limits, and it
    walks forward with the human."""
    assert walk.names == ("Head", "LeftHand", "RightHand")
    mapping = bundled_mapping("op3")
    targeter = TrackedPointsTargeter(op3.copy(), mapping, sparse_frames(mapping, "head,hands"))
    q = op3.q_neutral
    errors = []
    for k in range(len(walk)):
        q, err = targeter(walk[k], q)
        assert np.all(np.isfinite(q)) and np.all(q >= op3.lower - 1e-9)
        assert np.all(q <= op3.upper + 1e-9)
        if k > 10:  # the clip jumps from its T-pose frame 0 into the walk at frame 1
            errors.append(err)
        P, _ = targeter.targets(walk[k])
        for target, kp in zip(P, targeter.keypoints, strict=True):
            got, _ = op3.frame_pose(q, kp.frame)
            if k > 10:
                assert np.linalg.norm(got - target) < 0.01  # [m]
    assert float(np.mean(errors)) < 0.003
    ref = targeter.reference
    assert ref is not None and 0.3 < ref.scale < 0.7  # op3 is about half a person
    start = targeter.targets(walk[0])[0][0]
    assert targeter.targets(walk[len(walk) - 1])[0][0, 0] - start[0] > 0.5  # walked forward


def test_the_ik_keeps_the_limbs_apart(walk: ClipSource, op3: Robot) -> None:
    """With head and hands only and a stiffer rest-pose posture (weight 0.01), plain IK
    lets the untracked legs and arms pass through each other on 02_01 onto op3; the
    mapping's collision avoidance keeps them apart, so the safety filter rarely has to.
    At the default posture weight neither goes deeper than 5 mm on more than 1% of the
    frames."""
    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")
    check = SafetyFilter(op3, dt=0.005)
    deep = {}
    for weight in (0.01, None):
        for collisions in (False, True):
            extra = {} if weight is None else {"posture_weight": weight}
            targeter = TrackedPointsTargeter(
                op3.copy(), mapping, points, collisions=collisions, **extra
            )
            q = op3.q_neutral
            deep[weight, collisions] = 0
            for k in range(len(walk)):
                q, _ = targeter(walk[k], q)
                deep[weight, collisions] += check.penetration(q) > 0.005
    assert deep[0.01, False] > 50, deep
    assert deep[0.01, True] <= 0.01 * len(walk), deep
    assert deep[None, True] <= 0.01 * len(walk), deep


def test_a_pose_prior_fills_in_the_untracked_body(walk: ClipSource, op3: Robot) -> None:
    """With the bundled op3 walk prior the points are still met and the pose is as
    likely under the prior as plain IK's, or more."""
    from robot_ik.ik.style import load_prior

    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")
    prior = load_prior("op3_walk")
    nll = {}
    for p in (None, prior):
        targeter = TrackedPointsTargeter(op3.copy(), mapping, points, prior=p)
        q = op3.q_neutral
        errors, scores = [], []
        for k in range(0, 200):
            q, err = targeter(walk[k], q)
            if k > 10:
                errors.append(err)
                scores.append(prior.nll(op3, q))
        assert float(np.median(errors)) < 0.01
        nll[p is not None] = float(np.mean(scores))
    assert nll[True] <= nll[False]


def test_a_partial_frame_is_refused_naming_what_is_missing(walk: ClipSource, op3: Robot) -> None:
    mapping = bundled_mapping("op3")
    targeter = TrackedPointsTargeter(op3.copy(), mapping, sparse_frames(mapping, "head,hands"))
    targeter(walk[0], op3.q_neutral)
    head_only = walk.only(["Head"])[1]
    with pytest.raises(InputError, match=r"lacks tracked points l_hand \(LeftHand or"):
        targeter(head_only, op3.q_neutral)
    # VR names: case and underscores do not matter
    vr = StreamFrame.from_points(
        {n: walk[1].position(m) for n, m in zip(THREE, walk.names, strict=True)},
        seq=2,
        timestamp=1.0,
    )
    q, _ = targeter(vr, op3.q_neutral)
    assert np.all(np.isfinite(q))


def test_orientations_drive_a_keypoint_the_mapping_orients(mocap_dir: Path) -> None:
    """toddlerbot's mapping weighs no hand orientation, but a keypoint that has one
    (the neck, driving the waist) gets a pose target from the point's quaternion."""
    robot = Robot.load("toddlerbot")
    mapping = bundled_mapping("toddlerbot")
    assert mapping.keypoint("neck").orientation_weight > 0
    motion = read_bvh(mocap_dir / "cmu_02_01_walk.bvh")
    clip = frames_from_motion(motion).only(["Neck", "LeftHand"])
    targeter = TrackedPointsTargeter(robot.copy(), mapping, ("neck", "left_hand"))
    targeter(clip[0], robot.q_neutral)
    assert targeter.reference is not None
    assert list(targeter.reference.oriented) == [True, False]
    no_quat = clip[5].replace(
        quaternions=np.tile([1.0, 0, 0, 0], (2, 1)), has_quaternion=np.zeros(2, bool)
    )
    with pytest.raises(InputError, match="lacks the orientations of tracked points neck"):
        targeter(no_quat, robot.q_neutral)


def test_sparse_tracking_picks_by_what_the_stream_carries(mocap_dir: Path, op3: Robot) -> None:
    full = frames_from_motion(read_bvh(mocap_dir / "cmu_02_01_walk.bvh"))
    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")

    def make() -> SparseTargeter:
        return SparseTargeter(
            lambda: StreamTargeter(op3.copy(), mapping, sparse=points),
            lambda: TrackedPointsTargeter(op3.copy(), mapping, points),
            mapping,
        )

    whole = make()
    whole(full[0], op3.q_neutral)
    assert isinstance(whole.chosen, StreamTargeter) and whole.retargeter is not None
    three = make()
    q, _ = three(full.only(THREE)[0], op3.q_neutral)
    assert isinstance(three.chosen, TrackedPointsTargeter) and three.retargeter is None
    assert np.all(np.isfinite(q))


# ------------------------------------------------------------------ end to end
def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _read_until(fd: int, needle: bytes, seen: bytearray, timeout: float = 180.0) -> None:
    while needle not in seen:
        ready, _, _ = select.select([fd], [], [], timeout)
        assert ready, f"no {needle!r} within {timeout} s; got {bytes(seen[-800:])!r}"
        chunk = os.read(fd, 4096)
        assert chunk, f"stream closed before {needle!r}; got {bytes(seen[-800:])!r}"
        seen += chunk


def test_sender_to_teleop_with_three_points_only(mocap_dir: Path, tmp_path: Path) -> None:
    """``robot-ik stream --only head,left_hand,right_hand`` into ``robot-ik teleop
    --sparse head,hands --bus sim`` onto op3: the loop tracks, the arms move with the
    stream, the IK meets the points, and a garbage datagram and a frame with the head
    alone are refused and counted, not crashed on."""
    port = _free_udp_port()
    address = f"udp://127.0.0.1:{port}"
    rec = tmp_path / "rec.npz"
    teleop = [sys.executable, "-m", "robot_ik", "teleop", "--robot", "op3", "--bus", "sim",
              "--source", address, "--sparse", "head,hands", "--rate", "100",
              "--json", "--record", str(rec)]  # fmt: skip
    # At 50 frames/s (the clip's 120 would last 2.9 s), a loop on a loaded host that
    # runs at a third of its rate still uses over 100 frames.
    sender = [sys.executable, "-m", "robot_ik", "stream", str(mocap_dir / "cmu_02_01_walk.bvh"),
              "--to", address, "--only", ",".join(THREE), "--codec", "binary",
              "--rate", "50"]  # fmt: skip
    loop = subprocess.Popen(teleop, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    send = None
    try:
        assert loop.stderr is not None
        err = bytearray()
        # Listening, and no frame yet: the loop says it is waiting.
        _read_until(loop.stderr.fileno(), b"waiting for frames on", err)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"RIKF\x01garbage", ("127.0.0.1", port))
            partial = StreamFrame.from_points(
                {"Head": [0.0, 1.6, 0.0]}, seq=1, timestamp=time.time() - 5.0
            )
            s.sendto(encode(partial, codec="binary"), ("127.0.0.1", port))
        send = subprocess.Popen(sender, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        sent, _ = send.communicate(timeout=300)  # the whole clip, once
        assert send.returncode == 0 and b"sent 344 of 344 frames" in sent, sent
        loop.send_signal(signal.SIGTERM)  # stops safely, prints the summary
        out, rest = loop.communicate(timeout=300)
        stderr = (bytes(err) + rest).decode()
        assert loop.returncode == 0, stderr
        assert "Traceback" not in stderr, stderr
    finally:
        for proc in (loop, send):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=60)
    doc = json.loads(out)
    assert doc["reason"] == "SIGTERM received"
    assert doc["stream"]["malformed"] == 1  # the garbage datagram, counted
    # the head-alone frame (seq 1), then the sender's session: a restart, not lost frames
    assert doc["stream"]["restarts"] == 1 and doc["stream"]["missed"] == 0, doc["stream"]
    assert doc["frames_refused"] == 1  # the head alone, refused by the targeter
    assert doc["frames_used"] > 100, json.dumps(doc)
    assert doc["interventions_by_kind"]["non_finite"] == 0
    r = Trajectory.load(rec)
    state = np.load(rec)["state"]
    tracking = state == int(State.TRACK)
    assert np.count_nonzero(tracking) > 100  # a loaded host runs the loop slower
    assert float(np.median(r.errors[tracking])) < 0.005  # IK residual of the points [m]
    arms = [r.joint_names.index(j) for j in ("l_sho_pitch", "r_sho_pitch", "l_el", "r_el")]
    swing = np.ptp(r.q[tracking][:, arms], axis=0)
    assert np.all(swing > 0.05), swing  # the arms swing with the walk [rad]
    assert np.all(np.isfinite(r.q))


def test_a_skeleton_reference_lets_a_prior_of_full_retargets_beat_plain_ik(
    mocap_dir: Path, walk: ClipSource, op3: Robot
) -> None:
    """Regression: a prior learned from full retargets made the three-point path worse
    than plain IK (on 02_01 onto op3, 41.8 mm of body error relative to the base with
    the matching, 29.8 mm without a prior), because the points started from the robot's
    own reference pose, not from where the retargeter puts them (the hands 30 mm apart).
    With the stream's first frame as a whole-skeleton reference (``--calibrate-from``)
    the matching prior of CMU 131_01 follows 02_01's body better than plain IK."""
    from robot_ik.ik import StylePrior
    from robot_ik.mocap.augment import mirror_motion
    from robot_ik.retarget import HumanMotion, Retargeter, calibrate

    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")

    def full(motion: object) -> np.ndarray:
        human = HumanMotion.from_motion(motion)  # type: ignore[arg-type]
        cal = calibrate(op3, mapping, human)
        return Retargeter(op3, mapping, cal).retarget(human).configurations(op3)

    train = read_bvh(mocap_dir / "cmu_131_01_walk_3dsmax.bvh")
    test = read_bvh(mocap_dir / "cmu_02_01_walk.bvh")
    truth = full(test)
    prior = StylePrior.fit(
        [full(train), full(mirror_motion(train))],
        robot=op3,
        variance_kept=0.999,
        match_frames=points,
        frame_time=train.frame_time,
    )
    skeleton = frames_from_motion(test)[0]
    errors = {}
    for name, p, ref in (("plain", None, skeleton), ("prior", prior, skeleton)):
        targeter = TrackedPointsTargeter(op3.copy(), mapping, points, prior=p, reference=ref)
        q = op3.q_neutral
        body = []
        for k in range(0, 240):
            q, _ = targeter(walk[k], q)
            body.append(
                np.linalg.norm(
                    body_origins_in_base_frame(op3, q) - body_origins_in_base_frame(op3, truth[k]),
                    axis=1,
                )
            )
        errors[name] = float(np.mean(body))
    assert errors["prior"] < 0.8 * errors["plain"], errors


def test_a_bad_reference_pose_is_refused(op3: Robot) -> None:
    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")
    with pytest.raises(InputError, match=r"reference_q must be \d+ finite numbers"):
        TrackedPointsTargeter(op3.copy(), mapping, points, reference_q=np.zeros(3))
    bad = op3.q_neutral.copy()
    bad[8] = np.nan
    with pytest.raises(InputError, match="finite numbers"):
        TrackedPointsTargeter(op3.copy(), mapping, points, reference_q=bad)


@pytest.mark.parametrize("k", [0, 150, 300])
def test_a_skeleton_reference_scales_the_points_by_the_arms_in_any_pose(
    mocap_dir: Path, walk: ClipSource, op3: Robot, k: int
) -> None:
    """The distances between the points give the robot's size only in a T-pose (from
    mid-walk frames of 02_01 they gave 0.78-0.81 against 0.50); with the whole skeleton
    the scale is the arms' bone lengths, the same from any reference frame, and close to
    what the T-pose's distances give."""
    mapping = bundled_mapping("op3")
    points = sparse_frames(mapping, "head,hands")
    skeleton = frames_from_motion(read_bvh(mocap_dir / "cmu_02_01_walk.bvh"))
    t_pose = TrackedPointsTargeter(op3.copy(), mapping, points, reference=walk[0])
    ref = TrackedPointsTargeter(op3.copy(), mapping, points, reference=skeleton[k]).reference
    assert ref is not None and t_pose.reference is not None
    assert ref.scale == pytest.approx(t_pose.reference.scale, rel=0.03)
