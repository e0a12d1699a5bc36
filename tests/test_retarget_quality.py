"""The neutral yardstick (robot_ik.retarget.quality) on cases with known answers."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_ik.errors import InputError
from robot_ik.retarget import HumanMotion, Trajectory, parse_mapping
from robot_ik.retarget.calibrate import up_axis_matrix
from robot_ik.retarget.quality import (
    SoleGeometry,
    assess,
    body_origins_in_base_frame,
    direction_angles,
    limb_segments,
)
from robot_ik.retarget.trajectory import Flag
from robot_ik.robot import Robot
from robot_ik.rotations import matrix_to_quat, quat_to_matrix

# A small humanoid: free base, pitch hips / knees / ankles with box feet and sole sites,
# a rigid torso with a neck site, pitch shoulders and elbows. Only the feet collide.
_LEG = """
<body name="{s}_hip" pos="0 {y} -0.05">
  <joint name="{s}_hip" axis="0 1 0" range="-2 2"/>
  <geom type="capsule" fromto="0 0 -0.03 0 0 -0.17" size="0.02" contype="0" conaffinity="0"/>
  <body name="{s}_knee" pos="0 0 -0.2">
    <joint name="{s}_knee" axis="0 1 0" range="-2 2"/>
    <geom type="capsule" fromto="0 0 -0.03 0 0 -0.17" size="0.02" contype="0" conaffinity="0"/>
    <body name="{s}_ankle" pos="0 0 -0.2">
      <joint name="{s}_ankle" axis="0 1 0" range="-2 2"/>
      <geom name="{s}_foot" type="box" pos="0.03 0 -0.03" size="0.06 0.03 0.01"/>
      <site name="{s}_sole" pos="0.03 0 -0.04"/>
      <site name="{s}_toe" pos="0.09 0 -0.04"/>
    </body>
  </body>
</body>"""
_ARM = """
<body name="{s}_shoulder" pos="0 {y} 0.3">
  <joint name="{s}_shoulder" axis="0 1 0" range="-3 3"/>
  <geom type="sphere" size="0.02" contype="0" conaffinity="0"/>
  <body name="{s}_elbow" pos="0 0 -0.15">
    <joint name="{s}_elbow" axis="0 1 0" range="-3 3"/>
    <geom type="sphere" size="0.02" contype="0" conaffinity="0"/>
    <site name="{s}_hand" pos="0 0 -0.15"/>
  </body>
</body>"""
HUMANOID = f"""
<mujoco model="figure">
  <worldbody>
    <body name="pelvis" pos="0 0 0.5">
      <freejoint name="root"/>
      <geom type="sphere" size="0.04" contype="0" conaffinity="0"/>
      {_LEG.format(s="l", y=0.06)}
      {_LEG.format(s="r", y=-0.06)}
      <body name="torso" pos="0 0 0.05">
        <site name="neck" pos="0 0 0.3"/>
        {_ARM.format(s="l", y=0.12)}
        {_ARM.format(s="r", y=-0.12)}
      </body>
    </body>
  </worldbody>
</mujoco>"""

# robot frame -> human joint (LAFAN1 / CMU MotionBuilder names)
HUMAN_OF = {
    "pelvis": "Hips",
    "neck": "Neck",
    "l_hip": "LeftUpLeg",
    "l_knee": "LeftLeg",
    "l_ankle": "LeftFoot",
    "l_toe": "LeftToeBase",
    "r_hip": "RightUpLeg",
    "r_knee": "RightLeg",
    "r_ankle": "RightFoot",
    "r_toe": "RightToeBase",
    "l_shoulder": "LeftArm",
    "l_elbow": "LeftForeArm",
    "l_hand": "LeftHand",
    "r_shoulder": "RightArm",
    "r_elbow": "RightForeArm",
    "r_hand": "RightHand",
}
PARENT = {
    "neck": "pelvis",
    "l_hip": "pelvis",
    "l_knee": "l_hip",
    "l_ankle": "l_knee",
    "l_sole": "l_ankle",
    "l_toe": "l_ankle",
    "r_hip": "pelvis",
    "r_knee": "r_hip",
    "r_ankle": "r_knee",
    "r_sole": "r_ankle",
    "r_toe": "r_ankle",
    "l_shoulder": "neck",
    "l_elbow": "l_shoulder",
    "l_hand": "l_elbow",
    "r_shoulder": "neck",
    "r_elbow": "r_shoulder",
    "r_hand": "r_elbow",
}
HUMAN_SCALE = 1.7  # the human is the robot's figure, 1.7 times larger
DT = 1.0 / 30.0


def _mapping(*, soles: str = "sites"):
    """The figure's mapping; its soles are the sole sites (``"sites"``), points under the
    ankle bodies by keypoint offsets (``"offsets"``) or the ankle bodies (``"bodies"``)."""
    kps = [{"frame": "pelvis", "human": ["Hips"], "root": True}]
    for frame, parent in PARENT.items():
        human = HUMAN_OF.get(frame, HUMAN_OF.get(frame.replace("sole", "ankle")))
        kp: dict[str, object] = {"frame": frame, "human": [human], "parent": parent}
        if soles == "offsets" and frame.endswith("_sole"):
            kp.update(name=frame, frame=frame.replace("sole", "ankle"), offset=[0.03, 0, -0.04])
        kps.append(kp)
    foot = "{s}_ankle" if soles == "bodies" else "{s}_sole"
    return parse_mapping(
        {
            "robot": "figure",
            "up_axis": "y",
            "keypoint": kps,
            "foot": [
                {
                    "side": side,
                    "frame": foot.format(s=side[0]),
                    "points": [foot.format(s=side[0]), f"{side[0]}_toe"],
                }
                for side in ("left", "right")
            ],
            "limits": {"velocity": 8.0},
        }
    )


@pytest.fixture(scope="module")
def figure() -> Robot:
    return Robot.from_xml_string(HUMANOID, name="figure")


def _joint_rows(robot: Robot, frames: int, *, phase: float = 0.0) -> np.ndarray:
    """Smooth joint motion (F, J) of the figure's hinges."""
    t = np.arange(frames) * DT
    names = [j.name for j in robot.joints if j.type == "hinge"]
    rows = np.zeros((frames, len(names)))
    for c, _ in enumerate(names):
        rows[:, c] = 0.4 * np.sin(2.0 * t + 0.7 * c + phase)
    return rows


def _trajectory(robot: Robot, rows: np.ndarray, base: np.ndarray | None = None) -> Trajectory:
    F = rows.shape[0]
    if base is None:
        base = np.tile([0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0], (F, 1))
    return Trajectory(
        timestamps=np.arange(F) * DT,
        joint_names=tuple(j.name for j in robot.joints if j.type == "hinge"),
        q=rows,
        robot=robot.name,
        base=base,
    )


def _human_from(robot: Robot, traj: Trajectory) -> HumanMotion:
    """The figure's own frame positions as a Y-up human capture, scaled up."""
    Q = traj.configurations(robot)
    names = tuple(HUMAN_OF.values())
    pos = np.zeros((traj.num_frames, len(names), 3))
    U = up_axis_matrix("y")
    for i, q in enumerate(Q):
        robot.forward(q)
        for k, frame in enumerate(HUMAN_OF):
            world = robot.frame_pose(q, frame)[0]
            pos[i, k] = HUMAN_SCALE * world @ U  # capture = Uᵀ world
    return HumanMotion(names=names, positions=pos, rotations=None, frame_time=DT)


def _assess(robot, human, traj, mapping=None, **kw):
    return assess(
        human, traj, robot, mapping or _mapping(), alignment=up_axis_matrix("y"), **kw
    ).as_dict()


# ------------------------------------------------------------- limb directions
def test_segments_are_derived_from_the_mapping() -> None:
    names = tuple(HUMAN_OF.values())
    segs = {s.name: s for s in limb_segments(_mapping(), names)}
    assert sorted(segs) == sorted(
        [
            f"{side}_{kind}"
            for side in ("left", "right")
            for kind in ("upper_arm", "forearm", "thigh", "shank")
        ]
        + ["trunk"]
    )
    assert segs["left_shank"].robot == ("l_knee", "l_ankle")  # the ankle, not the sole
    assert segs["left_upper_arm"].human == ("LeftArm", "LeftForeArm")
    assert segs["trunk"].robot == ("pelvis", "neck")


def test_bundled_op3_mapping_gives_segments_in_both_cmu_namings() -> None:
    from robot_ik.retarget import bundled_mapping

    m = bundled_mapping("op3")
    mb = tuple(
        "Hips LeftUpLeg LeftLeg LeftFoot LeftToeBase RightUpLeg RightLeg RightFoot "
        "RightToeBase Spine1 Neck Head LeftShoulder LeftArm LeftForeArm LeftHand "
        "RightShoulder RightArm RightForeArm RightHand".split()
    )
    max3 = tuple(
        "Hips LeftHip LeftKnee LeftAnkle LeftToe RightHip RightKnee RightAnkle RightToe "
        "Chest2 lowerneck Head LeftShoulder LeftElbow LeftWrist RightShoulder RightElbow "
        "RightWrist".split()
    )
    a = {s.name: s for s in limb_segments(m, mb)}
    b = {s.name: s for s in limb_segments(m, max3)}
    assert len(a) == len(b) == 9
    # "LeftShoulder" is the collar in one naming and the upper arm in the other
    assert a["left_upper_arm"].human == ("LeftArm", "LeftForeArm")
    assert b["left_upper_arm"].human == ("LeftShoulder", "LeftElbow")
    assert (
        a["left_upper_arm"].robot == b["left_upper_arm"].robot == ("l_sho_roll_link", "l_el_link")
    )


def test_a_robot_that_copies_the_human_has_zero_limb_direction_error(figure: Robot) -> None:
    traj = _trajectory(figure, _joint_rows(figure, 40))
    q = _assess(figure, _human_from(figure, traj), traj)
    limb = q["limb_direction"]
    assert limb["mean_deg"] == pytest.approx(0.0, abs=1e-3)
    assert limb["p95_deg"] == pytest.approx(0.0, abs=1e-3)
    assert len(limb["segments"]) == 9


def test_limb_direction_error_is_the_angle_that_was_put_in(figure: Robot) -> None:
    rows = _joint_rows(figure, 20)
    traj = _trajectory(figure, rows)
    bent = rows.copy()
    knee = [j.name for j in figure.joints if j.type == "hinge"].index("l_knee")
    bent[:, knee] += 0.3  # the robot's left shank turns 0.3 rad further than the human's
    q = _assess(figure, _human_from(figure, traj), _trajectory(figure, bent))
    seg = q["limb_direction"]["segments"]
    assert seg["left_shank"]["mean_deg"] == pytest.approx(math.degrees(0.3), abs=0.01)
    assert seg["left_thigh"]["mean_deg"] == pytest.approx(0.0, abs=1e-3)


def _rotation(quat: list[float]) -> np.ndarray:
    return quat_to_matrix(np.asarray(quat))


quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda v: float(np.linalg.norm(v)) > 0.1
)


@settings(max_examples=25, deadline=None)
@given(
    a=st.lists(st.floats(-10, 10), min_size=3, max_size=3),
    b=st.lists(st.floats(-10, 10), min_size=3, max_size=3),
    r=quats,
)
def test_direction_angles_are_in_range_and_rotation_invariant(a, b, r) -> None:
    va, vb = np.asarray(a), np.asarray(b)
    if np.linalg.norm(va) < 1e-3 or np.linalg.norm(vb) < 1e-3:
        return
    R = _rotation(r)
    ang = float(direction_angles(va, vb))
    assert 0.0 <= ang <= 180.0
    assert float(direction_angles(R @ va, R @ vb)) == pytest.approx(ang, abs=1e-6)


@settings(max_examples=8, deadline=None)
@given(r=quats)
def test_limb_direction_error_is_invariant_to_a_common_rotation(figure: Robot, r) -> None:
    R = _rotation(r)
    human_traj = _trajectory(figure, _joint_rows(figure, 12))
    robot_traj = _trajectory(figure, _joint_rows(figure, 12, phase=0.5))
    human = _human_from(figure, human_traj)
    before = _assess(figure, human, robot_traj)["limb_direction"]
    U = up_axis_matrix("y")
    # Turn the robot's world and the human's world (seen through U) by R.
    base = np.array(robot_traj.base)
    base[:, :3] = base[:, :3] @ R.T
    base[:, 3:] = matrix_to_quat(R @ quat_to_matrix(base[:, 3:]))
    turned = _trajectory(figure, np.array(robot_traj.q), base)
    human_r = human.with_data(human.positions @ U.T @ R.T @ U, None)
    after = _assess(figure, human_r, turned)["limb_direction"]
    assert before["mean_deg"] > 1.0
    assert after["mean_deg"] == pytest.approx(before["mean_deg"], abs=0.02)
    assert 0.0 <= after["p95_deg"] <= 180.0
    for name, seg in before["segments"].items():
        assert after["segments"][name]["mean_deg"] == pytest.approx(seg["mean_deg"], abs=0.02)


# ------------------------------------------------------------------- the feet
def _standing(robot: Robot, frames: int, *, dz: float = 0.0, vx: float = 0.0) -> Trajectory:
    t = np.arange(frames) * DT
    base = np.tile([0.0, 0.0, 0.5 + dz, 1.0, 0.0, 0.0, 0.0], (frames, 1))
    base[:, 0] = vx * t
    return _trajectory(robot, np.zeros((frames, 10)), base)


def test_a_pinned_foot_has_zero_planted_speed(figure: Robot) -> None:
    traj = _standing(figure, 30)
    q = _assess(figure, _human_from(figure, traj), traj)
    pf = q["planted_foot"]
    assert pf["frames"] == 30  # a human standing still has both feet planted
    assert pf["mean_mmps"] == pytest.approx(0.0, abs=1e-6)
    assert pf["median_mmps"] == pytest.approx(0.0, abs=1e-6)
    assert pf["leg_length_m"] == pytest.approx(HUMAN_SCALE * 0.4, abs=1e-3)


def test_a_foot_sliding_at_a_known_speed_gives_that_speed(figure: Robot) -> None:
    human = _human_from(figure, _standing(figure, 30))  # the person stands still
    sliding = _standing(figure, 30, vx=0.2)  # the robot glides forward at 0.2 m/s
    flags = np.full(30, int(Flag.CONTACT_LEFT), dtype=np.uint32)
    sliding = Trajectory(sliding.timestamps, sliding.joint_names, sliding.q, flags=flags,
                         base=sliding.base)  # fmt: skip
    q = _assess(figure, human, sliding)
    pf = q["planted_foot"]
    assert pf["mean_mmps"] == pytest.approx(200.0, abs=0.01)
    assert pf["feet"]["left"]["median_mmps"] == pytest.approx(200.0, abs=0.01)
    assert pf["held_fraction"] == pytest.approx(0.5)  # the left foot held, the right not
    assert (
        _assess(figure, human, sliding, contacts_recorded=False)["planted_foot"]["held_fraction"]
        is None
    )


def test_a_walking_human_foot_is_not_planted_while_it_swings(figure: Robot) -> None:
    F = 60
    base = np.tile([0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0], (F, 1))
    rows = np.zeros((F, 10))
    names = [j.name for j in figure.joints if j.type == "hinge"]
    t = np.arange(F) * DT
    # the left knee bends for the second half: the left foot rises and moves
    rows[:, names.index("l_knee")] = np.where(t > t[F // 2], 1.2 * (t - t[F // 2]) / t[-1], 0.0) * 4
    traj = _trajectory(figure, rows, base)
    q = _assess(figure, _human_from(figure, traj), traj)
    left = q["planted_foot"]["feet"]["left"]["planted_frames"]
    assert F // 2 - 5 <= left <= F // 2 + 2
    assert q["planted_foot"]["feet"]["right"]["planted_frames"] == F


@pytest.mark.parametrize("soles", ["sites", "offsets", "bodies"])
def test_a_sole_one_centimetre_under_the_floor_counts(figure: Robot, soles: str) -> None:
    mapping = _mapping(soles=soles)
    figure.forward(_standing(figure, 1).configurations(figure)[0])
    geo = SoleGeometry(figure, mapping)
    z0 = float(geo.lowest(geo.sole_points()).min())
    assert z0 == pytest.approx(0.01, abs=1e-9)  # 0.5 - 0.05 - 0.4 - 0.04
    np.testing.assert_array_equal(geo.lowest_now(), geo.lowest(geo.sole_points()))
    if soles != "bodies":  # the designated point: the site, or the same point by offset
        np.testing.assert_allclose(geo.sole_points()[0], [0.03, 0.06, 0.01], atol=1e-12)
    human = _human_from(figure, _standing(figure, 10))
    under = _standing(figure, 10, dz=-0.02)  # the lowest sole point at -10 mm
    q = _assess(figure, human, under, mapping)
    assert q["floor"]["lowest_sole_mm"] == pytest.approx(-10.0, abs=1e-6)
    assert q["floor"]["frames_below"] == 10
    shallow = _assess(figure, human, _standing(figure, 10, dz=-0.014), mapping)
    assert shallow["floor"]["frames_below"] == 0  # 4 mm under is inside the tolerance
    kind = {"sites": "site", "offsets": "point on body", "bodies": "collision geometry"}[soles]
    assert q["floor"]["soles"]["left"].startswith(kind)


def test_both_feet_up_while_the_human_stands_is_floating(figure: Robot) -> None:
    human = _human_from(figure, _standing(figure, 10))
    q = _assess(figure, human, _standing(figure, 10, dz=0.03))  # soles at 40 mm
    assert q["floor"]["frames_floating"] == 10
    assert _assess(figure, human, _standing(figure, 10, dz=0.01))["floor"]["frames_floating"] == 0


# ----------------------------------------------------------- self-collision
PAIR = """
<mujoco model="pair">
  <worldbody>
    <body name="a">
      <joint name="ja" axis="0 0 1"/>
      <geom type="sphere" size="0.05"/>
      <body name="a_child" pos="-0.02 0 0">
        <joint name="jc" axis="0 0 1"/>
        <geom type="sphere" size="0.05"/>
      </body>
    </body>
    <body name="b" pos="0.3 0 0">
      <joint name="jb" type="slide" axis="1 0 0"/>
      <geom type="sphere" size="0.05"/>
    </body>
  </worldbody>
</mujoco>"""


def _point_human(frames: int) -> HumanMotion:
    return HumanMotion(
        names=("Hips",), positions=np.zeros((frames, 1, 3)), rotations=None, frame_time=DT
    )


def _point_mapping():
    return parse_mapping(
        {"robot": "pair", "keypoint": [{"frame": "a", "human": ["Hips"], "root": True}]}
    )


@pytest.mark.parametrize(("overlap", "counted"), [(0.010, True), (0.004, False)])
def test_two_geoms_overlapping_one_centimetre_are_counted(overlap: float, counted: bool) -> None:
    robot = Robot.from_xml_string(PAIR, name="pair")
    # b slides until its sphere overlaps a's by `overlap`; a's child overlaps a by 8 cm
    # all along, and a parent and its child never count.
    slide = (0.1 - overlap) - 0.3
    rows = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, slide], [0.0, 0.0, slide]])
    traj = Trajectory(np.arange(3) * DT, ("ja", "jc", "jb"), rows)
    q = assess(_point_human(3), traj, robot, _point_mapping(), alignment=np.eye(3)).as_dict()
    sc = q["self_collision"]
    if counted:
        assert sc["frames"] == 2
        assert sc["worst_depth_mm"] == pytest.approx(overlap * 1000.0, abs=1e-3)
        assert sc["worst_pair"] == "a / b"
        assert sc["pairs"] == {"a / b": 2}
    else:
        assert sc["frames"] == 0
        assert sc["worst_pair"] is None and sc["worst_depth_mm"] is None


# -------------------------------------------------------------- smoothness
def test_smoothness_of_a_joint_at_constant_speed() -> None:
    robot = Robot.from_xml_string(PAIR, name="pair")
    t = np.arange(20) * DT
    rows = np.stack([2.0 * t, np.zeros(20), np.zeros(20)], axis=1)
    traj = Trajectory(t, ("ja", "jc", "jb"), rows)
    q = assess(
        _point_human(20), traj, robot, _point_mapping(), alignment=np.eye(3), velocity_limit=2.0
    ).as_dict()
    sm = q["smoothness"]
    assert sm["p99_speed_radps"] == pytest.approx(2.0)
    assert sm["p99_accel_radps2"] == pytest.approx(0.0, abs=1e-6)
    assert sm["frames_at_velocity_limit"] == 19
    assert q["planted_foot"]["mean_mmps"] is None  # no feet: undefined, not NaN
    json.dumps(q, allow_nan=False)


# ------------------------------------------------------------------ errors
def test_frame_count_mismatch_is_refused(figure: Robot) -> None:
    traj = _standing(figure, 10)
    human = _human_from(figure, _standing(figure, 12))
    with pytest.raises(InputError, match="12 frames and the trajectory 10"):
        assess(human, traj, figure, _mapping(), alignment=up_axis_matrix("y"))


def test_an_alignment_that_is_not_a_rotation_is_refused(figure: Robot) -> None:
    traj = _standing(figure, 5)
    human = _human_from(figure, traj)
    with pytest.raises(InputError, match="proper rotation"):
        assess(human, traj, figure, _mapping(), alignment=2 * np.eye(3))


# --------------------------------------------------------------- real data
def test_the_real_walk_onto_op3_scores_as_json_without_nan(mocap_dir) -> None:
    from robot_ik.mocap import read_bvh
    from robot_ik.retarget import Retargeter, bundled_mapping, calibrate

    robot = Robot.load("op3")
    mapping = bundled_mapping("op3")
    human = HumanMotion.from_motion(read_bvh(mocap_dir / "cmu_02_01_walk.bvh"))
    cal = calibrate(robot, mapping, human)
    traj = Retargeter(robot, mapping, cal).retarget(human)
    q = assess(human, traj, robot, mapping, alignment=cal).as_dict()
    text = json.dumps(q, allow_nan=False)
    assert json.loads(text) == q
    assert q["planted_foot"]["frames"] > 50  # the person's feet are down for much of a walk
    assert 0.0 <= q["limb_direction"]["mean_deg"] < 45.0
    assert q["target_error"]["mean_mm"] > 0.0


def test_the_trajectory_file_keeps_the_metrics(figure: Robot, tmp_path) -> None:
    traj = _standing(figure, 5)
    q = _assess(figure, _human_from(figure, traj), traj)
    back = Trajectory.load(traj.with_quality(q).save(tmp_path / "t.npz"))
    assert back.quality == q
    assert Trajectory.load(traj.save(tmp_path / "plain.npz")).quality is None
    with pytest.raises(InputError, match="JSON without NaN"):
        traj.with_quality({"mean": float("nan")})


def test_not_converged_only_where_the_solve_did_not_settle(mocap_dir) -> None:
    """Regression: NOT_CONVERGED was set on every frame of every clip (the targets of a
    whole body are never all met within 2 mm, so the flag said nothing)."""
    from robot_ik.mocap import read_bvh
    from robot_ik.retarget import Retargeter, bundled_mapping, calibrate

    robot = Robot.load("op3")
    mapping = bundled_mapping("op3")
    human = HumanMotion.from_motion(read_bvh(mocap_dir / "cmu_02_01_walk.bvh")).slice(0, 150)
    cal = calibrate(robot, mapping, human)
    flags = Retargeter(robot, mapping, cal).retarget(human).flags
    not_converged = (flags & int(Flag.NOT_CONVERGED)) != 0
    assert not_converged.sum() < 0.3 * len(flags)
    # one iteration a frame cannot show a settled cost: every unmet frame is flagged
    one = Retargeter(robot, mapping, cal, max_iter=1).retarget(human).flags
    assert ((one & int(Flag.NOT_CONVERGED)) != 0).sum() > not_converged.sum()


# A free foot with one geom of each kind, over a floor plane; margin 1 m makes MuJoCo report
# the plane contact (its signed distance) even while the geom is above the floor.
FOOT = """
<mujoco model="foot">
  <asset><mesh name="wedge" vertex="0 0 0  0.1 0 0  0 0.05 0  0 0 0.04  0.1 0.05 0.03"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1" margin="1"/>
    <body name="foot" pos="0 0 0.3">
      <freejoint/>
      <geom type="{kind}" size="{size}" {extra} margin="1"/>
    </body>
  </worldbody>
</mujoco>"""
KINDS = {
    "box": ("0.06 0.03 0.01", ""),
    "sphere": ("0.02", ""),
    "capsule": ("0.02 0.05", ""),
    "cylinder": ("0.02 0.05", ""),
    "ellipsoid": ("0.05 0.03 0.01", ""),
    "mesh": ("0.01", 'mesh="wedge"'),
}


@settings(max_examples=30, deadline=None)
@given(kind=st.sampled_from(sorted(KINDS)), r=quats)
def test_the_lowest_point_of_a_foot_geom_is_mujocos_distance_to_the_floor(kind, r) -> None:
    size, extra = KINDS[kind]
    robot = Robot.from_xml_string(FOOT.format(kind=kind, size=size, extra=extra), name="foot")
    mapping = parse_mapping(
        {
            "robot": "foot",
            "keypoint": [{"frame": "foot", "human": ["Hips"], "root": True}],
            "foot": [{"side": "left", "frame": "foot"}],
        }
    )
    soles = SoleGeometry(robot, mapping)
    q = robot.q_neutral.copy()
    q[3:7] = np.asarray(r) / np.linalg.norm(r)
    robot.forward(q)
    low = float(soles.lowest(soles.sole_points())[0])
    assert float(soles.lowest_now()[0]) == low
    mujoco.mj_collision(robot.model, robot.data)
    dists = [float(c.dist) for c in robot.data.contact[: robot.data.ncon]]
    assert dists, "MuJoCo reports the plane contact within the margin"
    assert low == pytest.approx(min(dists), abs=2e-4)


@pytest.mark.parametrize("robot_name", ["g1", "toddlerbot"])
def test_bundled_lafan1_mappings_take_the_upper_arm_not_the_collar(robot_name: str) -> None:
    from robot_ik.retarget import bundled_mapping

    names = tuple(
        "Hips LeftUpLeg LeftLeg LeftFoot LeftToe RightUpLeg RightLeg RightFoot RightToe Spine "
        "Spine1 Spine2 Neck Head LeftShoulder LeftArm LeftForeArm LeftHand RightShoulder "
        "RightArm RightForeArm RightHand".split()
    )
    segs = {s.name: s for s in limb_segments(bundled_mapping(robot_name, source="lafan1"), names)}
    assert len(segs) == 9
    assert segs["left_upper_arm"].human == ("LeftArm", "LeftForeArm")  # LeftShoulder: collar
    assert segs["trunk"].human == ("Hips", "Neck")


@settings(max_examples=25, deadline=None)
@given(
    x=st.floats(-3, 3), y=st.floats(-3, 3), z=st.floats(-0.5, 0.5),
    yaw=st.floats(-math.pi, math.pi), seed=st.integers(0, 2**16),
)  # fmt: skip
def test_body_origins_in_base_frame_forget_where_the_robot_stands_and_faces(
    figure: Robot, x: float, y: float, z: float, yaw: float, seed: int
) -> None:
    """A pose moved anywhere and turned about the vertical gives the same body origins
    in its base frame; a tilt of the base does not cancel."""
    q = figure.random_q(np.random.default_rng(seed))
    q[:3] = 0.0
    q[3:7] = matrix_to_quat(quat_to_matrix(q[3:7]))
    ref = body_origins_in_base_frame(figure, q)
    c, s = math.cos(yaw), math.sin(yaw)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    moved = q.copy()
    moved[:3] = [x, y, z]
    moved[3:7] = matrix_to_quat(turn @ quat_to_matrix(q[3:7]))
    np.testing.assert_allclose(body_origins_in_base_frame(figure, moved), ref, atol=1e-9)
    R = quat_to_matrix(q[3:7])
    heading = math.atan2(R[1, 0], R[0, 0])
    untilted = q.copy()
    untilted[3:7] = [math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)]
    if np.linalg.norm(R[:, 2] - [0.0, 0.0, 1.0]) > 0.1:  # a tilted base
        assert not np.allclose(body_origins_in_base_frame(figure, untilted), ref, atol=1e-3)
