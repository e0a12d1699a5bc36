"""Retarget mapping files: parsing, validation messages, bundled mappings, name aliases."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

from robot_ik.errors import ConfigError, UnknownNameError
from robot_ik.mocap import read_bvh
from robot_ik.retarget.mapping import (
    bundled_mapping,
    bundled_mapping_path,
    load_mapping,
    parse_mapping,
)
from robot_ik.robot import Robot

MINI: dict[str, Any] = {
    "robot": "so101",
    "keypoint": [
        {"frame": "upper_arm_link", "human": ["RightArm"], "root": True, "position_weight": 0.0},
        {"frame": "gripper", "human": ["RightHand"], "parent": "upper_arm_link", "mode": "offset"},
    ],
    "chains": {"arm": ["upper_arm_link", "gripper"]},
}


def _with(**changes: object) -> dict[str, Any]:
    d: dict[str, Any] = dict(MINI)
    d["keypoint"] = [dict(k) for k in MINI["keypoint"]]
    d.update(changes)
    return d


def test_minimal_mapping_parses_with_defaults() -> None:
    m = parse_mapping(MINI, path="mini.toml")
    assert m.robot == "so101"
    assert m.frames == ("upper_arm_link", "gripper")
    assert m.root.frame == "upper_arm_link"
    assert m.keypoint("gripper").mode == "offset"
    assert m.chain_of("gripper") == "arm"
    assert m.up_axis == "y" and m.source == "bvh"


def test_keypoints_are_ordered_parents_first() -> None:
    kps = [dict(k) for k in reversed(MINI["keypoint"])]
    m = parse_mapping(_with(keypoint=kps))
    assert m.frames == ("upper_arm_link", "gripper")


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"bogus": 1}, r"mini.toml: top level: unknown key 'bogus'; valid keys: robot, source"),
        ({"up_axis": "w"}, r"up_axis: unknown value 'w'; valid: x, y, z"),
        ({"source": "video"}, r"source: unknown value 'video'; valid: bvh, markers"),
        ({"keypoint": []}, r"expected one or more \[\[keypoint\]\] tables"),
        ({"chains": {"arm": ["upper_arm_link", "elbow"]}}, r"chains.arm: unknown keypoint 'elbow'"),
        ({"root": {"scale_chains": ["legs"]}}, r"unknown chain 'legs'; chains: arm"),
        ({"ik": {"method": "magic"}}, r"ik.method: unknown value 'magic'; valid: dls, pinv"),
        ({"limits": {"velocity": 0}}, r"limits.velocity: expected a finite number > 0"),
        ({"scale": {"leg": 0.5}}, r"scale.leg: unknown chain 'leg'; chains: arm"),
        ({"foot": {"side": "left"}}, r"mini.toml: foot: expected \[\[foot\]\] tables"),
        ({"filter": {"order": 0}}, r"filter.order: expected an integer 1 <= value, got 0"),
        ({"ik": {"max_iter": True}}, r"ik.max_iter: expected an integer, got True"),
        ({"collision": {"enabled": "yes"}}, r"collision.enabled: expected true or false"),
        ({"reference": {"human": "t"}}, r"reference.human: unknown value 't'; valid: auto"),
        (
            {"contact": {"height": 0.05, "release_height": 0.01}},
            r"give height and release_height together, release_height >= height",
        ),
    ],
)
def test_bad_top_level_values_are_refused_with_the_key(
    change: dict[str, object], match: str
) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_mapping(_with(**change), path="mini.toml")


@pytest.mark.parametrize(
    ("kp_change", "match"),
    [
        (
            {"mode": "bent"},
            r"keypoint 'gripper'.mode: unknown value 'bent'; valid: direction, rigid",
        ),
        ({"parent": "elbow"}, r"keypoint 'gripper'.parent: unknown keypoint 'elbow'; keypoints"),
        ({"position_weight": -1}, r"position_weight: expected a finite number >= 0, got -1"),
        ({"human": []}, r"keypoint 'gripper'.human: expected a name or a list of names"),
        ({"colour": "red"}, r"keypoint 'gripper': unknown key 'colour'; valid keys: frame, human"),
        ({"root": True}, r"keypoint 'gripper': the root keypoint has no parent"),
    ],
)
def test_bad_keypoints_are_refused_naming_the_keypoint(
    kp_change: dict[str, object], match: str
) -> None:
    d = _with()
    d["keypoint"][1].update(kp_change)
    with pytest.raises(ConfigError, match=match):
        parse_mapping(d, path="mini.toml")


def test_two_roots_or_none_are_refused() -> None:
    d = _with()
    d["keypoint"][1] = {"frame": "gripper", "human": ["RightHand"], "root": True}
    with pytest.raises(ConfigError, match=r"exactly one keypoint must have root = true"):
        parse_mapping(d)


def test_parent_cycle_is_refused() -> None:
    d = _with()
    d["keypoint"] = [
        {"frame": "base", "human": ["Hips"], "root": True},
        {"frame": "a", "human": ["A"], "parent": "b"},
        {"frame": "b", "human": ["B"], "parent": "a"},
    ]
    with pytest.raises(ConfigError, match=r"parent cycle"):
        parse_mapping(d)


def test_marker_mappings_cannot_ask_for_rotations() -> None:
    d = _with(source="markers")
    d["keypoint"][1]["mode"] = "rigid"
    with pytest.raises(ConfigError, match=r"markers carry no rotations"):
        parse_mapping(d)


def test_resolve_picks_the_first_present_alias_and_lists_names_when_none_is() -> None:
    d = _with()
    d["keypoint"][1]["human"] = ["RightWrist", "RightHand"]
    m = parse_mapping(d)
    assert m.resolve(["RightArm", "RightHand", "RightWrist"])["gripper"] == "RightWrist"
    assert m.resolve(["RightArm", "RightHand"])["gripper"] == "RightHand"
    with pytest.raises(
        ConfigError,
        match=r"keypoint 'gripper': none of the human names .* its names: RightArm, Hips",
    ):
        m.resolve(["RightArm", "Hips"])


def test_load_mapping_reports_missing_file_and_toml_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"mapping file not found: .*nope.toml"):
        load_mapping(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("robot = \n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad.toml: TOML syntax error"):
        load_mapping(bad)


@pytest.mark.parametrize("robot", ["op3", "so101", "koch"])
def test_bundled_mappings_load_and_name_frames_of_their_robot(robot: str) -> None:
    m = bundled_mapping(robot)
    assert m.robot == robot
    r = Robot.load(robot)
    missing = [f for f in m.frames if f not in r.frame_names]
    assert missing == []
    for j in m.posture_gains:
        r.joint(j)
    r.names_to_q(m.reference_q)  # every reference joint exists
    assert bundled_mapping_path(robot).name.startswith("map_")
    # The file is plain TOML a user can copy and edit.
    tomllib.loads(bundled_mapping_path(robot).read_text(encoding="utf-8"))


def test_bundled_mapping_of_an_unknown_model_lists_models() -> None:
    with pytest.raises(
        UnknownNameError, match=r"unknown model 'nao'; models: g1, koch, op3, so101, toddlerbot"
    ):
        bundled_mapping("nao")


@pytest.mark.parametrize(
    ("clip", "expect"),
    [
        # cgspeed MotionBuilder-friendly names: LeftShoulder is the collar bone.
        (
            "cmu_02_01_walk.bvh",
            {
                "l_knee": "LeftLeg",
                "l_sho_roll_link": "LeftArm",
                "neck": "Neck",
                "r_hand": "RightHand",
            },
        ),
        # cgspeed 3dsMax-friendly names: LeftShoulder is the upper arm, LeftCollar the collar.
        (
            "cmu_131_01_walk_3dsmax.bvh",
            {
                "l_knee": "LeftKnee",
                "l_sho_roll_link": "LeftShoulder",
                "neck": "lowerneck",
                "r_hand": "RightWrist",
            },
        ),
    ],
)
def test_op3_mapping_resolves_both_cmu_namings(
    mocap_dir: Path, clip: str, expect: dict[str, str]
) -> None:
    names = read_bvh(mocap_dir / clip).joint_names
    resolved = bundled_mapping("op3").resolve(names)
    assert {k: resolved[k] for k in expect} == expect
    segs = bundled_mapping("op3").resolve_segments(names)
    assert segs["l_foot"] in ("LeftFoot", "LeftAnkle")


def test_a_frame_serves_two_keypoints_by_name_with_an_offset() -> None:
    """A sole as a point on the ankle body: a second keypoint on the same frame, named,
    with an offset; parents, chains and feet refer to it by name."""
    d = _with()
    d["keypoint"].append(
        {
            "name": "tip",
            "frame": "gripper",
            "offset": [0.0, 0.0, -0.02],
            "human": ["RightHand"],
            "parent": "gripper",
            "mode": "offset",
        }
    )
    m = parse_mapping(d, path="mini.toml")
    tip = m.keypoint("tip")
    assert tip.frame == "gripper" and tip.offset == (0.0, 0.0, -0.02)
    assert m.names == ("upper_arm_link", "gripper", "tip")
    assert m.frames == ("upper_arm_link", "gripper", "gripper")
    assert m.keypoint("gripper").name == "gripper" and m.keypoint("gripper").offset is None


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (
            {"offset": [0.1, 0.2]},
            r"keypoint 'gripper'.offset: expected a list of 3 numbers in metres",
        ),
        ({"offset": [0.1, "a", 0.0]}, r"keypoint 'gripper'.offset: expected a number"),
        ({"name": ""}, r"keypoint #2.name: expected a non-empty string"),
    ],
)
def test_bad_names_and_offsets_are_refused(change: dict[str, object], match: str) -> None:
    d = _with()
    d["keypoint"][1].update(change)
    with pytest.raises(ConfigError, match=match):
        parse_mapping(d, path="mini.toml")


def test_a_keypoint_name_used_twice_is_refused_with_the_fix() -> None:
    d = _with()
    d["keypoint"].append({"frame": "gripper", "human": ["RightHand"], "parent": "gripper"})
    with pytest.raises(ConfigError, match="keypoint name used twice; give one of them a name"):
        parse_mapping(d, path="mini.toml")


def test_collision_table() -> None:
    m = parse_mapping(
        _with(collision={"margin": 0.03, "pairs": [[["gripper"], ["base", "shoulder"]]]}),
        path="mini.toml",
    )
    assert m.collision.margin == 0.03 and m.collision.enabled
    assert m.collision.pairs == ((("gripper",), ("base", "shoulder")),)
    with pytest.raises(ConfigError, match=r"collision.pairs\[0\]: expected \[bodies_a, bodies_b\]"):
        parse_mapping(_with(collision={"pairs": [["gripper"]]}), path="mini.toml")
    with pytest.raises(ConfigError, match="collision: unknown key 'radius'"):
        parse_mapping(_with(collision={"radius": 1.0}), path="mini.toml")


def test_direction_table() -> None:
    assert parse_mapping(_with(), path="mini.toml").direction_weight == 0.0
    assert parse_mapping(_with(direction={"weight": 1.5}), path="mini.toml").direction_weight == 1.5
    with pytest.raises(ConfigError, match=r"direction.weight: expected a finite number >= 0"):
        parse_mapping(_with(direction={"weight": -1.0}), path="mini.toml")
    with pytest.raises(ConfigError, match="direction: unknown key 'gain'"):
        parse_mapping(_with(direction={"gain": 1.0}), path="mini.toml")
    m = parse_mapping(_with(direction={"weight": 1.0, "scales": {"trunk": 2.0}}), path="mini.toml")
    assert m.direction_scales == {"trunk": 2.0}
    with pytest.raises(
        ConfigError, match=r"direction.scales: unknown value 'neck'; valid: upper_arm"
    ):
        parse_mapping(_with(direction={"scales": {"neck": 2.0}}), path="mini.toml")


def test_bundled_humanoid_mappings_track_limb_directions() -> None:
    """The G1 and ToddlerBot mappings turn the limb-direction task on; op3's leaves it
    off (its arms cannot hang along the person's without entering its body)."""
    assert bundled_mapping("g1").direction_weight > 0
    assert bundled_mapping("toddlerbot").direction_weight > 0
    assert bundled_mapping("op3").direction_weight == 0


def test_contact_thresholds_come_in_pairs() -> None:
    with pytest.raises(ConfigError, match="give height and release_height together"):
        parse_mapping(_with(contact={"height": 0.02}), path="mini.toml")
