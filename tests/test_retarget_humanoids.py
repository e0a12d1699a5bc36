"""The shared CMU walk onto every bundled humanoid, scored with the neutral yardstick
(:mod:`robot_ik.retarget.quality`): feet planted while the person's are, on the floor,
not floating, and no limb through another (the speed figures are in the benchmark)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from robot_ik import HumanMotion, Robot, read_bvh
from robot_ik.retarget import bundled_mapping
from robot_ik.retarget.calibrate import calibrate
from robot_ik.retarget.quality import assess, limb_segments
from robot_ik.retarget.retargeter import Retargeter

WALK = "cmu_02_01_walk.bvh"


def _score(robot_name: str, human: HumanMotion, **options: object) -> dict[str, object]:
    robot = Robot.load(robot_name)
    mapping = bundled_mapping(robot_name)
    cal = calibrate(robot, mapping, human)
    res = Retargeter(robot, mapping, cal, **options).run(human)  # type: ignore[arg-type]
    return assess(human, res.trajectory, robot.copy(), mapping, alignment=cal).as_dict()


@pytest.fixture(scope="module")
def walk(mocap_dir: Path) -> HumanMotion:
    return HumanMotion.from_motion(read_bvh(mocap_dir / WALK))


@pytest.mark.parametrize("robot_name", ["op3", "g1", "toddlerbot"])
def test_walk_keeps_feet_planted_on_the_floor_and_limbs_apart(
    walk: HumanMotion, robot_name: str
) -> None:
    q = _score(robot_name, walk)
    F = q["frames"]
    feet, floor, col = q["planted_foot"], q["floor"], q["self_collision"]
    assert feet["frames"] > 100  # the person's feet are planted on most of the walk
    assert feet["median_mmps"] <= 10.0
    assert feet["mean_mmps"] <= 25.0
    assert feet["held_fraction"] > 0.95  # the retargeter holds the feet the person plants
    assert floor["frames_below"] == 0
    assert floor["frames_floating"] <= 0.02 * F
    assert col["frames"] <= max(0.01 * F, 1)


def test_collision_avoidance_is_what_keeps_the_arms_out(walk: HumanMotion) -> None:
    """Regression: on the G1 the arms went through the hips and torso on most frames
    (hands at the person's sides); the avoidance in the IK keeps them out."""
    short = walk.slice(0, 200)
    without = _score("g1", short, collisions=False)["self_collision"]
    with_ = _score("g1", short)["self_collision"]
    assert without["frames"] > 0.3 * 200
    assert with_["frames"] <= 0.1 * without["frames"]


@pytest.mark.parametrize("robot_name", ["op3", "toddlerbot"])
def test_hop_keeps_planted_legs_apart(mocap_dir: Path, robot_name: str) -> None:
    """Regression: in the CMU hop the legs of op3 and ToddlerBot went through each other
    (knees, hips, an ankle into its own hip in the squat) on 2.5-3.6% of the frames
    while both feet were planted, because a held foot's leg was left out of the
    collision avoidance; the leg pairs now move the held legs and the pelvis too."""
    hop = HumanMotion.from_motion(read_bvh(mocap_dir / "cmu_131_03_hop_3dsmax.bvh"))
    q = _score(robot_name, hop)
    F = q["frames"]
    assert q["self_collision"]["frames"] <= 0.01 * F, q["self_collision"]
    assert q["planted_foot"]["median_mmps"] <= 10.0
    assert q["floor"]["frames_below"] == 0


@pytest.mark.parametrize("robot_name", ["g1", "toddlerbot"])
def test_default_tracks_the_persons_limb_directions(walk: HumanMotion, robot_name: str) -> None:
    """Regression: with position targets alone (the default before the bundled mappings
    set ``[direction] weight``) the G1's limbs were 5.4° off the person's on this walk
    on average and the ToddlerBot's 8.7°; the limb-direction task brings both under 3°
    with the feet still planted and the limbs apart."""
    q = _score(robot_name, walk)
    assert q["limb_direction"]["mean_deg"] <= 3.0, q["limb_direction"]
    assert q["planted_foot"]["median_mmps"] <= 10.0
    assert q["self_collision"]["frames"] <= 0.01 * q["frames"]


def test_direction_task_brings_the_limbs_along_the_persons(walk: HumanMotion) -> None:
    """The limb-direction task lowers the yardstick's limb-direction error on the G1
    against positions alone, with the feet still planted."""
    short = walk.slice(0, 150)
    without = _score("g1", short, direction_weight=0.0)
    with_ = _score("g1", short)
    assert with_["limb_direction"]["mean_deg"] < 0.7 * without["limb_direction"]["mean_deg"]
    assert with_["planted_foot"]["median_mmps"] <= 10.0


@pytest.fixture(scope="module")
def walk_131(mocap_dir: Path) -> HumanMotion:
    return HumanMotion.from_motion(read_bvh(mocap_dir / "cmu_131_01_walk_3dsmax.bvh"))


def test_the_first_frame_sees_every_pair_its_solve_can_reach(walk_131: HumanMotion) -> None:
    """Regression: the first frame is solved from the reference T-pose to convergence;
    its collision pairs were those near the T-pose, so the arm came down through the
    torso unseen (ToddlerBot's hand 18 mm in on frame 0 of this walk)."""
    q = _score("toddlerbot", walk_131.slice(0, 20))
    assert q["self_collision"]["frames"] == 0, q["self_collision"]


def test_direction_scales_weigh_each_kind_of_segment(walk: HumanMotion) -> None:
    """``[direction] scales`` reach the task's rows: the trunk's at 0, the others at 1."""
    robot = Robot.load("g1")
    mapping = dataclasses.replace(bundled_mapping("g1"), direction_scales={"trunk": 0.0})
    rt = Retargeter(robot, mapping, calibrate(robot, mapping, walk))
    assert rt.direction_task is not None
    kinds = [s.kind for s in limb_segments(mapping, walk.names)]
    assert rt.direction_task.scales.tolist() == [0.0 if k == "trunk" else 1.0 for k in kinds]
