"""Calibration: radians <-> ticks, range guard, own and LeRobot files, homing on the bus."""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_ik import models
from robot_ik.drivers.calibration import CommandOutOfRange, JointCalibration, ServoCalibration
from robot_ik.drivers.calibration_procedures import (
    half_turn_homing,
    record_ranges,
    write_calibration,
)
from robot_ik.drivers.calibration_toml import (
    dumps_calibration,
    load_calibration,
    parse_calibration,
    save_calibration,
)
from robot_ik.drivers.feetech import FeetechBus
from robot_ik.drivers.joint_bus import JointBus
from robot_ik.drivers.lerobot_calibration import (
    from_lerobot,
    load_lerobot_calibration,
    save_lerobot_calibration,
    to_lerobot,
)
from robot_ik.drivers.servo_map import ServoMap, load_servo_map
from robot_ik.drivers.sim.emulator import SimBus, config_from_servo_map
from robot_ik.errors import ConfigError, UnknownNameError

FAST = settings(max_examples=50, deadline=None)


@pytest.fixture(scope="module")
def so101_map() -> ServoMap:
    return load_servo_map(models.servo_map_path("so101"))


joint_cals = st.builds(
    lambda d, z, a, b, off: JointCalibration("j", 1, d, z, min(a, b, z), max(a, b, z), off, 4096),
    st.sampled_from([1, -1]),
    st.integers(0, 4095),
    st.integers(0, 4095),
    st.integers(0, 4095),
    st.integers(-2047, 2047),
)


@FAST
@given(joint_cals, st.floats(0, 1))
def test_ticks_round_trip_inside_range(j: JointCalibration, u: float) -> None:
    lo, hi = j.rad_range
    q = lo + u * (hi - lo)
    ticks = j.ticks_from_rad(q)
    assert j.range_min <= ticks <= j.range_max
    assert abs(j.rad_from_ticks(ticks) - q) <= j.rad_per_tick / 2 + 1e-12


@FAST
@given(joint_cals, st.floats(1e-3, 10))
def test_outside_range_is_refused(j: JointCalibration, beyond: float) -> None:
    lo, hi = j.rad_range
    for q in (lo - beyond - j.rad_per_tick, hi + beyond + j.rad_per_tick):
        with pytest.raises(CommandOutOfRange, match=r"joint 'j': command .* outside"):
            j.ticks_from_rad(q)


def test_out_of_range_message_names_joint_value_and_range(so101_map: ServoMap) -> None:
    cal = ServoCalibration.from_servo_map(so101_map)
    j = cal.by_joint("elbow_flex")
    lo, hi = j.rad_range
    with pytest.raises(
        CommandOutOfRange, match=r"'elbow_flex': command 3\.5 rad outside .*\["
    ) as e:
        cal.to_ticks({"shoulder_pan": 0.0, "elbow_flex": 3.5})
    assert e.value.valid == (lo, hi)
    with pytest.raises(CommandOutOfRange, match="nan"):
        cal.to_ticks({"elbow_flex": math.nan})
    with pytest.raises(UnknownNameError, match="unknown calibrated joint 'elbow'"):
        cal.to_ticks({"elbow": 0.0})


@FAST
@given(st.floats(-1.5, 1.5), st.floats(0.01, 1.5), st.floats(0, 1))
def test_restricted_range_never_exceeds_limits(lo: float, width: float, u: float) -> None:
    j = JointCalibration("j", 1, -1, 2048, 0, 4095)
    hi = lo + width
    r = ServoCalibration("r", (j,)).restricted_to({"j": (lo, hi)}).joints[0]
    for t in (r.range_min, r.range_max, round(r.range_min + u * (r.range_max - r.range_min))):
        assert lo - 1e-9 <= r.rad_from_ticks(t) <= hi + 1e-9


def test_restricted_range_without_overlap_is_an_error() -> None:
    j = JointCalibration("j", 1, 1, 2048, 2048, 2100)
    with pytest.raises(ConfigError, match=r"range 2048\.\.2100 ticks does not overlap"):
        ServoCalibration("r", (j,)).restricted_to({"j": (-1.0, -0.5)})


def test_own_format_round_trip(tmp_path: Path, so101_map: ServoMap) -> None:
    cal = ServoCalibration.from_servo_map(so101_map)
    cal = ServoCalibration(
        cal.robot,
        tuple(
            replace(j, homing_offset=k * 37 - 100, direction=-1) for k, j in enumerate(cal.joints)
        ),
    )
    path = tmp_path / "cal.toml"
    save_calibration(cal, path)
    assert load_calibration(path) == cal
    text = dumps_calibration(cal).replace("range_min = ", "range_lo = ", 1)
    import tomllib

    with pytest.raises(
        ConfigError,
        match=r"^x\.toml: joint\.shoulder_pan: unknown key 'range_lo'; valid keys: id, homing",
    ):
        parse_calibration(tomllib.loads(text), source="x.toml")
    text = re.sub(r"range_min = \d+", "range_min = true", dumps_calibration(cal), count=1)
    with pytest.raises(ConfigError, match=r"\.range_min: expected an integer, got True"):
        parse_calibration(tomllib.loads(text), source="x.toml")
    with pytest.raises(ConfigError, match=r"calibration not found: .*missing"):
        load_calibration(tmp_path / "missing.toml")


# The shape of a LeRobot SO-101 follower calibration file (values as measured on an arm).
_LEROBOT_ROWS = (  # motor, id, drive_mode, homing_offset, range_min, range_max
    ("shoulder_pan", 1, 0, -1470, 758, 3292),
    ("shoulder_lift", 2, 0, 157, 941, 3206),
    ("elbow_flex", 3, 0, 1105, 960, 3138),
    ("wrist_flex", 4, 1, -2022, 890, 3231),
    ("wrist_roll", 5, 0, -1024, 0, 4095),
    ("gripper", 6, 0, 1329, 2031, 3539),
)
LEROBOT_SO101 = {
    m: {"id": i, "drive_mode": d, "homing_offset": h, "range_min": lo, "range_max": hi}
    for m, i, d, h, lo, hi in _LEROBOT_ROWS
}


def test_lerobot_round_trip_and_mapping(tmp_path: Path, so101_map: ServoMap) -> None:
    path = tmp_path / "so101.json"
    path.write_text(json.dumps(LEROBOT_SO101))
    cal = load_lerobot_calibration(path, so101_map)
    wf = cal.by_joint("wrist_flex")
    assert wf.direction == -so101_map.by_joint("wrist_flex").direction  # drive_mode 1
    assert (wf.homing_offset, wf.range_min, wf.range_max) == (-2022, 890, 3231)
    assert wf.zero_ticks == so101_map.by_joint("wrist_flex").zero_ticks
    out = tmp_path / "again.json"
    save_lerobot_calibration(cal, out, servo_map=so101_map)
    assert json.loads(out.read_text()) == LEROBOT_SO101
    assert to_lerobot(from_lerobot(LEROBOT_SO101, so101_map), so101_map) == LEROBOT_SO101
    bad = {"elbow": {**LEROBOT_SO101["elbow_flex"], "id": 9}}
    with pytest.raises(ConfigError, match=r"motor 'elbow' \(id 9\) matches no joint of so101"):
        from_lerobot(bad, so101_map)


def test_bad_lerobot_files_name_the_motor_and_the_field(
    tmp_path: Path, so101_map: ServoMap
) -> None:
    two = {**LEROBOT_SO101, "gripper": {**LEROBOT_SO101["gripper"], "drive_mode": 2}}
    with pytest.raises(
        ConfigError, match=r"^x\.json: gripper\.drive_mode: expected an integer 0 <= value <= 1"
    ):
        from_lerobot(two, so101_map, source="x.json")
    text = {**LEROBOT_SO101, "gripper": {**LEROBOT_SO101["gripper"], "range_min": "2031"}}
    with pytest.raises(ConfigError, match=r"gripper\.range_min: expected an integer, got '2031'"):
        from_lerobot(text, so101_map)
    gone = {"gripper": {k: v for k, v in LEROBOT_SO101["gripper"].items() if k != "id"}}
    with pytest.raises(ConfigError, match=r"gripper: missing key 'id'"):
        from_lerobot(gone, so101_map)
    path = tmp_path / "so101.json"
    path.write_text('{"gripper": {"id": 6,}}')
    with pytest.raises(ConfigError, match=r"so101\.json: JSON syntax error at line 1"):
        load_lerobot_calibration(path, so101_map)
    with pytest.raises(ConfigError, match=r"calibration not found: .*nope\.json"):
        load_lerobot_calibration(tmp_path / "nope.json", so101_map)
    with pytest.raises(ConfigError, match=r"a LeRobot calibration file ends in \.json"):
        load_lerobot_calibration(tmp_path / "so101.toml", so101_map)


def test_lerobot_koch_file() -> None:
    koch = load_servo_map(models.servo_map_path("koch"))
    doc = {
        s.joint: {"id": s.id, "drive_mode": 0, "homing_offset": 0, "range_min": s.min_ticks,
                  "range_max": s.max_ticks}
        for s in koch.servos
    }  # fmt: skip
    cal = from_lerobot(doc, koch)
    assert to_lerobot(cal, koch) == doc


@pytest.fixture(scope="module")
def sim(so101_map: ServoMap) -> Iterator[SimBus]:
    s = SimBus(config_from_servo_map(so101_map))
    try:
        s.start()
        yield s
    finally:
        s.stop()


def test_homing_ranges_and_guard_on_the_bus(sim: SimBus, so101_map: ServoMap) -> None:
    sim.reset()
    ids = list(so101_map.ids)
    for sid in ids:
        sim.move(sid, 1500 + 100 * sid)  # the arm held at its middle pose, shafts anywhere
    nominal = ServoCalibration.from_servo_map(so101_map)
    with FeetechBus(sim.path, timeout_margin=0.05) as bus:
        bus.scan(ids)
        homed = half_turn_homing(bus, nominal)
        assert bus.sync_read_positions(ids) == dict.fromkeys(ids, 2047)
        assert [j.homing_offset for j in homed.joints] == [1500 + 100 * s - 2047 for s in ids]
        sweep = iter(range(-400, 401, 200))

        def move_by_hand(ticks: dict[int, int]) -> bool:
            step = next(sweep, None)
            if step is None:
                return True
            sim.move(1, 1600 + step)  # only shoulder_pan moves
            return False

        ranged = record_ranges(bus, homed, done=move_by_hand, joints=["shoulder_pan"])
        pan = ranged.by_joint("shoulder_pan")
        assert (pan.range_min, pan.range_max) == (2047 - 400, 2047 + 400)
        assert ranged.by_joint("elbow_flex") == homed.by_joint("elbow_flex")
        write_calibration(bus, ranged)
        assert bus.read("Min_Position_Limit", [1]) == {1: 1647}
        arm = JointBus(bus, ranged)
        bus.set_torque(ids, True)
        arm.command({"shoulder_pan": 0.1})
        with pytest.raises(CommandOutOfRange, match="shoulder_pan"):
            arm.command({"elbow_flex": 0.0, "shoulder_pan": 1.0})
        goals = bus.read("Goal_Position", ids)  # through the pty, after the sync writes
        assert goals[1] == pan.ticks_from_rad(0.1)  # the refused command sent nothing
        assert goals[3] == 2047
        elbow = homed.by_joint("elbow_flex")
        assert abs(arm.read()["elbow_flex"] - elbow.rad_from_ticks(2047)) < 1e-9
        q = arm.read_positions()
        assert arm.joint_names == so101_map.joints and q.shape == (6,)
        with pytest.raises(CommandOutOfRange, match="gripper"):
            arm.write_goals(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 9.0]))
        arm.set_torque(False)
        assert not any(s["torque"] for s in sim.state()["servos"].values())


def test_bus_for_protocol_refuses_an_unknown_protocol() -> None:
    from robot_ik.drivers import bus_for_protocol
    from robot_ik.errors import InputError

    with pytest.raises(InputError, match=r"unknown protocol 'can'; protocols: dynamixel, feetech"):
        bus_for_protocol("can", "/dev/null")
    assert type(bus_for_protocol("feetech", "/dev/null")).__name__ == "FeetechBus"


def test_lerobot_drive_mode_1_on_dynamixel_means_the_same_joint_angle(tmp_path: Path) -> None:
    """A Koch file with ``drive_mode`` 1 loads exactly; written to the servos it sets the
    firmware's reverse mode (as LeRobot does), and the same joint command then turns the
    shaft to the same physical place as with ``drive_mode`` 0: the radians mean the
    same pose whichever way the firmware counts."""
    from robot_ik.drivers.dynamixel import DynamixelBus

    koch = load_servo_map(models.servo_map_path("koch"))
    ids = list(koch.ids)
    shafts = {}
    for drive_mode in (0, 1):
        doc = {}
        for s in koch.servos:
            rev = drive_mode and s.joint == "elbow_flex"
            lo, hi = (4096 - s.max_ticks, 4096 - s.min_ticks) if rev else (s.min_ticks, s.max_ticks)
            doc[s.joint] = {"id": s.id, "drive_mode": int(rev), "homing_offset": 0,
                            "range_min": lo, "range_max": hi}  # fmt: skip
        path = tmp_path / f"koch_{drive_mode}.json"
        path.write_text(json.dumps(doc))
        cal = load_lerobot_calibration(path, koch)
        assert to_lerobot(cal, koch) == doc
        with SimBus(config_from_servo_map(koch)) as sim, DynamixelBus(sim.path) as bus:
            bus.scan(ids)
            write_calibration(bus, cal, servo_map=koch)
            assert bus.read("Drive_Mode", [3]) == {3: drive_mode}
            arm = JointBus(bus, cal)
            bus.set_torque(ids, True)
            arm.command({"elbow_flex": 0.3})
            deadline = time.monotonic() + 30
            while abs(arm.read()["elbow_flex"] - 0.3) > 0.002:
                assert time.monotonic() < deadline, "the elbow did not reach 0.3 rad"
            shafts[drive_mode] = sim.state()["servos"][3]["shaft"]
            bus.set_torque(ids, False)
    assert shafts[0] == pytest.approx(shafts[1], abs=1)
    assert shafts[0] == pytest.approx(2048 + 0.3 * 4096 / (2 * math.pi), abs=1)


@FAST
@given(
    st.lists(joint_cals, min_size=1, max_size=8),
    st.data(),
)
def test_tick_scale_is_the_joints_own_conversion(joints: list[JointCalibration], data) -> None:
    """The vectorised conversions (JointBus's hot path) give the scalar ones' ticks and
    radians, and refuse what they refuse, naming the same joint."""
    joints = [replace(j, joint=f"j{k}", id=k + 1) for k, j in enumerate(joints)]
    cal = ServoCalibration("r", tuple(joints))
    scale = cal.tick_scale()
    inside = [
        j.rad_range[0] + data.draw(st.floats(0, 1)) * (j.rad_range[1] - j.rad_range[0])
        for j in joints
    ]
    assert scale.to_ticks(np.array(inside)) == [
        j.ticks_from_rad(q) for j, q in zip(joints, inside, strict=True)
    ]
    ticks = [data.draw(st.integers(j.range_min, j.range_max)) for j in joints]
    want = [j.rad_from_ticks(t) for j, t in zip(joints, ticks, strict=True)]
    assert scale.to_rad(ticks).tolist() == want  # bit for bit
    bad = data.draw(st.integers(0, len(joints) - 1))
    wrong = list(inside)
    wrong[bad] = data.draw(st.sampled_from([math.nan, math.inf, joints[bad].rad_range[1] + 1.0]))
    with pytest.raises(CommandOutOfRange, match=rf"joint 'j{bad}'"):
        scale.to_ticks(np.array(wrong))
