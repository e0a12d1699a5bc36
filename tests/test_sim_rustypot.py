"""Conformance of ``robot-ik sim-bus`` with a client nobody here wrote: rustypot.

rustypot (Pollen Robotics) implements Dynamixel Protocol 2.0 and Feetech STS in
Rust, independently of both vendor SDKs and of this project; LeRobot's motor
buses run on it. Each test talks to a real ``robot-ik sim-bus`` process on a
pty, as a user's CI would: so101 (Feetech STS3215) and koch (Dynamixel XL430 +
XL330). Every test puts back what it changed, also when it fails.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

import robot_ik.models as models
from robot_ik.drivers.servo_map import ServoMap, load_servo_map
from robot_ik.drivers.tables import model_by_name

rp = pytest.importorskip("rustypot", reason="rustypot (a dev dependency) is not installed")

BAUD = 1_000_000
RETRIES = 3  # per call: the machine is shared, timing is the benchmark's business
#: A speed every servo of the protocol takes and whose register value LeRobot,
#: rustypot and the makers' tables agree on.
OTHER_BAUD = {"feetech": 500_000, "dynamixel": 57_600}


def definition(model: str) -> Any:
    controller = {"STS3215": rp.Sts3215PyController, "XL330-M288": rp.Xl330PyController}
    return controller.get(model, rp.Xl430PyController).definition()  # XL430 / XM430 table


class Emulator:
    """A running ``robot-ik sim-bus --robot ROBOT`` and what it emulates."""

    def __init__(self, robot: str, link: Path) -> None:
        self.robot = robot
        self.link = str(link)
        self.smap: ServoMap = load_servo_map(models.servo_map_path(robot))
        self.protocol = self.smap.protocol
        self.ids = list(self.smap.ids)
        self.defs = {s.id: definition(s.model) for s in self.smap.servos}
        self.numbers = {s.id: model_by_name(s.model).model_number for s in self.smap.servos}
        argv = [sys.executable, "-m", "robot_ik", "sim-bus", "--robot", robot, "--link", self.link]
        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], 60)
        line = self.proc.stdout.readline() if ready else ""
        if not line.startswith(f"{self.link} -> "):
            self.stop()
            raise AssertionError(f"sim-bus did not start: {line!r}")

    def bus(self, timeout: float = 0.1) -> Any:
        """A rustypot bus on the link, its reply timeout ``timeout`` [s]."""
        return rp.Bus(self.link, BAUD, timeout, self.defs)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def emulator(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[[str], Emulator]]:
    """``emulator(robot)``: one sim-bus process per robot for the module."""
    running: dict[str, Emulator] = {}

    def get(robot: str) -> Emulator:
        if robot not in running:
            running[robot] = Emulator(robot, tmp_path_factory.mktemp(robot) / "tty")
        return running[robot]

    try:
        yield get
    finally:
        for emu in running.values():
            emu.stop()


def wait_for(cond: Callable[[], bool], what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"{what}: not within {timeout} s"


BOTH = pytest.mark.parametrize("robot", ["so101", "koch"])


@BOTH
def test_ping_and_broadcast_scan(emulator: Callable[[str], Emulator], robot: str) -> None:
    emu = emulator(robot)
    first = emu.defs[emu.ids[0]]
    with emu.bus() as bus:
        # a fresh emulator on a host loaded by other jobs can miss a first ping's 0.1 s
        # (each ID is pinged once): wait until the chain answers a whole scan
        wait_for(lambda: bus.scan(first, emu.ids) == emu.numbers, "every servo answers")
        assert bus.scan(first, [*emu.ids, max(emu.ids) + 1]) == emu.numbers
        assert bus.broadcast_scan(first) == emu.numbers


@BOTH
def test_sync_read_write_and_torque(emulator: Callable[[str], Emulator], robot: str) -> None:
    emu = emulator(robot)
    with emu.bus() as bus:
        start = bus.sync_read_register(emu.ids, "present_position", RETRIES)
        goals = [p + 100 * (k % 2 * 2 - 1) for k, p in enumerate(start)]
        try:
            assert bus.set_torque(emu.ids, True, RETRIES) == {}
            assert bus.sync_read_register(emu.ids, "torque_enable", RETRIES) == [1] * len(emu.ids)
            bus.sync_write_register(emu.ids, "goal_position", goals)
            wait_for(
                lambda: bus.sync_read_register(emu.ids, "present_position", RETRIES) == goals,
                "the servos reach their goals",
            )
            bus.sync_write_register(emu.ids, "goal_position", start)
            wait_for(
                lambda: bus.sync_read_register(emu.ids, "present_position", RETRIES) == start,
                "the servos come back",
            )
        finally:
            assert bus.set_torque(emu.ids, False, RETRIES) == {}
        assert bus.sync_read_register(emu.ids, "torque_enable", RETRIES) == [0] * len(emu.ids)


@BOTH
def test_eeprom_is_locked_while_torque_is_on(
    emulator: Callable[[str], Emulator], robot: str
) -> None:
    emu = emulator(robot)
    sid = emu.ids[0]
    with emu.bus() as bus:
        try:
            bus.set_torque([sid], True, RETRIES)
            status = bus.write_register_with_error(sid, "homing_offset", 10, RETRIES)
            if emu.protocol == "dynamixel":
                assert emu.defs[sid].refuses(status)  # access error
            assert bus.read_register(sid, "homing_offset", RETRIES) == 0  # not stored
            bus.set_torque([sid], False, RETRIES)
            bus.write_register(sid, "homing_offset", 10, RETRIES)
            assert bus.read_register(sid, "homing_offset", RETRIES) == 10
        finally:
            bus.set_torque([sid], False, RETRIES)
            bus.write_register(sid, "homing_offset", 0, RETRIES)


@BOTH
def test_id_change(emulator: Callable[[str], Emulator], robot: str) -> None:
    """LeRobot's setup flow: give a servo a new ID; it answers there at once."""
    emu = emulator(robot)
    old, new = emu.ids[-1], max(emu.ids) + 1
    d = emu.defs[old]
    with emu.bus() as bus:
        bus.change_id(d, old, new)
        try:
            assert bus.scan(d, [old, new]) == {new: emu.numbers[old]}
        finally:
            if bus.scan(d, [new]):
                bus.change_id(d, new, old)
        assert bus.scan(d, [old, new]) == {old: emu.numbers[old]}


@BOTH
def test_baud_change(emulator: Callable[[str], Emulator], robot: str) -> None:
    """A servo set to another speed answers only at that speed (rustypot sets the port's
    speed through termios2 / BOTHER); the others stay at the chain's speed."""
    emu = emulator(robot)
    sid, other = emu.ids[0], emu.ids[1]
    d = emu.defs[sid]
    rate = OTHER_BAUD[emu.protocol]
    with emu.bus() as bus:
        bus.change_baudrate(d, sid, rate)
        try:
            assert bus.scan(d, [sid, other]) == {other: emu.numbers[other]}
            bus.set_baudrate(rate)
            assert bus.scan(d, [sid, other]) == {sid: emu.numbers[sid]}
        finally:
            bus.set_baudrate(rate)
            if bus.scan(d, [sid]):
                bus.change_baudrate(d, sid, BAUD)
            bus.set_baudrate(BAUD)
        assert bus.scan(d, [sid, other]) == {i: emu.numbers[i] for i in (sid, other)}


def test_dynamixel_extended_position(emulator: Callable[[str], Emulator]) -> None:
    """Operating mode 4 takes multi-turn goals beyond the position limits, which
    position mode (3) refuses."""
    emu = emulator("koch")
    sid = emu.ids[2]
    with emu.bus() as bus:
        start = bus.read_register(sid, "present_position", RETRIES)
        far = start + 2 * 4096 + 100
        try:
            bus.set_torque([sid], True, RETRIES)
            status = bus.write_register_with_error(sid, "goal_position", far, RETRIES)
            assert emu.defs[sid].refuses(status)  # position mode: data limit error
            bus.set_torque([sid], False, RETRIES)
            bus.write_register(sid, "operating_mode", 4, RETRIES)
            bus.set_torque([sid], True, RETRIES)
            assert bus.write_register_with_error(sid, "goal_position", far, RETRIES) == 0
            wait_for(
                lambda: bus.read_register(sid, "present_position", RETRIES) == far,
                "two turns and a bit",
            )
            bus.write_register(sid, "goal_position", start, RETRIES)
            wait_for(lambda: bus.read_register(sid, "present_position", RETRIES) == start, "back")
        finally:
            bus.set_torque([sid], False, RETRIES)
            bus.write_register(sid, "operating_mode", 3, RETRIES)


def test_dynamixel_reverse_drive_mode(emulator: Callable[[str], Emulator]) -> None:
    """With Drive_Mode bit 0 set, a goal 200 ticks up turns the shaft 200 ticks down:
    seen over the bus by clearing the bit again (torque off) and reading the position."""
    emu = emulator("koch")
    sid = emu.ids[3]
    # Regression: on a loaded host this failed once (its log was not kept). The checks
    # read each position once, right after a write, with a 0.1 s reply timeout: a host
    # pause past it fails the read, or leaves a late reply that a client which does not
    # drop unread input takes as the next answer. A 1 s timeout, and every expected
    # position waited for (30 s) rather than read once, keep a pause from deciding it.
    with emu.bus(timeout=1.0) as bus:

        def reads(value: int) -> Callable[[], bool]:
            return lambda: bus.read_register(sid, "present_position", RETRIES) == value

        start = bus.read_register(sid, "present_position", RETRIES)  # shaft, normal mode
        try:
            bus.write_register(sid, "drive_mode", 1, RETRIES)
            wait_for(reads(4096 - start), "the position mirrored")
            mirrored = 4096 - start
            bus.set_torque([sid], True, RETRIES)
            bus.write_register(sid, "goal_position", mirrored + 200, RETRIES)
            wait_for(reads(mirrored + 200), "the reversed servo reaches its goal")
            bus.set_torque([sid], False, RETRIES)
            bus.write_register(sid, "drive_mode", 0, RETRIES)
            wait_for(reads(start - 200), "the shaft turned the other way")
        finally:
            bus.set_torque([sid], False, RETRIES)
            bus.write_register(sid, "drive_mode", 0, RETRIES)
            bus.set_torque([sid], True, RETRIES)
            bus.write_register(sid, "goal_position", start, RETRIES)
            wait_for(reads(start), "back")
            bus.set_torque([sid], False, RETRIES)
