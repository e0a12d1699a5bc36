"""The real vendor SDKs (through DynamixelBus / FeetechBus) against the emulator on a pty.

No mocks: the bus talks to a separate emulator process byte for byte. One
emulator per protocol is shared by the module; tests that change servo state
put it back. Waiting is on conditions with generous deadlines, never bare
sleeps.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import dynamixel_sdk
import pytest
import scservo_sdk
from scservo_sdk import scservo_def

from robot_ik.drivers.bus import ServoBus
from robot_ik.drivers.dynamixel import DynamixelBus
from robot_ik.drivers.errors import (
    BusCorruptPacket,
    BusDisconnected,
    BusTimeout,
    EepromLocked,
    PortNotFound,
    ServoHardwareError,
    ServoRejected,
)
from robot_ik.drivers.feetech import FeetechBus
from robot_ik.drivers.sim.emulator import EmulatorConfig, SimBus
from robot_ik.drivers.tables import HARDWARE_ERROR_BITS
from robot_ik.errors import InputError, UnknownNameError

SERVOS = {
    "dynamixel": ((1, "XL430-W250", 1000.0), (2, "XL330-M288", 2000.0), (3, "XM430-W350", 3000.0)),
    "feetech": ((1, "STS3215", 1000.0), (2, "STS3215", 2000.0), (3, "STS3215", 3000.0)),
}
BUSES: dict[str, type[ServoBus]] = {"dynamixel": DynamixelBus, "feetech": FeetechBus}
IDS = [1, 2, 3]
# Generous margin: the machine is shared; timing is the benchmark's business.
KW = {"timeout_margin": 0.05, "retries": 2}


@pytest.fixture(scope="module", params=["dynamixel", "feetech"])
def sim(request: pytest.FixtureRequest) -> Iterator[SimBus]:
    s = SimBus(EmulatorConfig(request.param, SERVOS[request.param]))
    try:
        s.start()
        yield s
    finally:
        s.stop()


@pytest.fixture
def bus(sim: SimBus) -> Iterator[ServoBus]:
    sim.set_faults("")
    b = BUSES[sim.config.protocol](sim.path, **KW)
    try:
        with b:
            b.scan(IDS)
            yield b
    finally:
        sim.reset()


def wait_for(cond: Callable[[], bool], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")


def test_scan_finds_servos_and_models(bus: ServoBus, sim: SimBus) -> None:
    found = bus.scan([0, 1, 2, 3, 4])
    from robot_ik.drivers.tables import model_by_name

    assert found == {sid: model_by_name(m).model_number for sid, m, _ in SERVOS[bus.protocol]}
    assert bus.ping(2) == found[2]
    with pytest.raises(BusTimeout, match=r"ping id 9: .*no status packet.*after 3 tries"):
        bus.ping(9)


def test_read_write_and_motion(bus: ServoBus, sim: SimBus) -> None:
    assert bus.sync_read_positions(IDS) == {1: 1000, 2: 2000, 3: 3000}
    bus.set_torque(IDS, True)
    assert bus.read("Torque_Enable", IDS) == {1: 1, 2: 1, 3: 1}
    goals = {1: 1100, 2: 1900, 3: 3050}
    bus.sync_write_positions(goals)
    assert bus.read("Goal_Position", IDS) == goals
    wait_for(lambda: bus.sync_read_positions(IDS) == goals)
    assert bus.read_one("Present_Position", 2) == 1900
    ram = "LED" if bus.protocol == "dynamixel" else "Acceleration"
    bus.write(ram, {1: 1})
    assert bus.read(ram, [1]) == {1: 1}
    bus.set_torque(IDS, False)
    assert all(not s["torque"] for s in sim.state()["servos"].values())


def test_unknown_register_and_bad_values(bus: ServoBus) -> None:
    with pytest.raises(UnknownNameError, match="register 'Goal_Positon'"):
        bus.read("Goal_Positon", [1])
    with pytest.raises(InputError, match="read-only"):
        bus.write("Present_Position", {1: 5})
    with pytest.raises(InputError, match=r"servo id 300 outside 0\.\.252"):
        bus.read("Present_Position", [300])
    with pytest.raises(InputError, match="duplicate servo ids"):
        bus.read("Present_Position", [1, 1])


def test_eeprom_locked_while_torque_on(bus: ServoBus, sim: SimBus) -> None:
    bus.set_torque([1], True)
    with pytest.raises(EepromLocked, match="Homing_Offset on ids \\[1\\]: torque is on"):
        bus.write("Homing_Offset", {1: -100})
    bus.set_torque([1], False)
    bus.write("Homing_Offset", {1: -100})
    assert bus.read("Homing_Offset", [1]) == {1: -100}
    # present position reflects the offset: Dynamixel adds it, Feetech subtracts it
    expected = 900 if bus.protocol == "dynamixel" else 1100
    assert bus.read_one("Present_Position", 1) == expected
    bus.write("Homing_Offset", {1: 0})


def sdk_call(call: Callable[..., Any], *args: int) -> Any:
    """One plain-SDK transaction, repeated (up to 5 tries) while it ends in a
    communication failure (a reply later than the SDK's fixed ~34 ms timeout when a
    loaded host stalls the emulator), as a client script on a real bus would. The
    servo's own status (the error byte, the value) is never retried away: only the
    SDK's transport codes below zero are."""
    for _ in range(4):
        out = call(*args)
        first = out[0] if call.__name__.startswith("write") else out[1]
        if first >= 0:
            return out
    return call(*args)


def test_firmware_refuses_eeprom_write_with_torque_on_raw_sdk(sim: SimBus) -> None:
    """The emulator itself locks EEPROM, as seen by a plain SDK client."""
    if sim.config.protocol == "dynamixel":
        port = dynamixel_sdk.PortHandler(sim.path)
        ph = dynamixel_sdk.PacketHandler(2.0)
        assert port.openPort()
        try:
            assert sdk_call(ph.write1ByteTxRx, port, 1, 64, 1) == (dynamixel_sdk.COMM_SUCCESS, 0)
            result, error = sdk_call(ph.write4ByteTxRx, port, 1, 20, 55)  # Homing_Offset
            assert (result, error) == (dynamixel_sdk.COMM_SUCCESS, 7)  # access error
            assert sdk_call(ph.read4ByteTxRx, port, 1, 20)[0] == 0
            sdk_call(ph.write1ByteTxRx, port, 1, 64, 0)
        finally:
            port.closePort()
    else:
        port = scservo_sdk.PortHandler(sim.path)
        ph = scservo_sdk.PacketHandler(0)
        assert port.openPort()
        try:
            sdk_call(ph.write1ByteTxRx, port, 1, 40, 1)
            sdk_call(ph.write2ByteTxRx, port, 1, 31, 55)  # Homing_Offset: not stored
            assert sdk_call(ph.read2ByteTxRx, port, 1, 31)[0] == 0
            ph.write1ByteTxRx(port, 1, 40, 0)
        finally:
            port.closePort()


@pytest.mark.parametrize("sim", ["feetech"], indirect=True)
def test_sign_magnitude_on_the_wire(bus: ServoBus, sim: SimBus) -> None:
    bus.write("Homing_Offset", {2: -300})
    raw = sim.state()["servos"][2]["registers"]["Homing_Offset"]
    assert raw == -300
    port = scservo_sdk.PortHandler(sim.path)
    ph = scservo_sdk.PacketHandler(0)
    port.openPort()
    try:
        assert sdk_call(ph.read2ByteTxRx, port, 2, 31)[0] == (1 << 11) | 300
    finally:
        port.closePort()
    bus.write("Homing_Offset", {2: 0})


def test_goal_outside_position_limits(bus: ServoBus, sim: SimBus) -> None:
    bus.write("Max_Position_Limit", {1: 3000})
    bus.set_torque([1], True)
    if bus.protocol == "dynamixel":
        with pytest.raises(ServoRejected, match=r"servo 1 rejected .*Goal_Position.*data limit"):
            bus.write("Goal_Position", {1: 3500}, sync=False)
        assert bus.read("Goal_Position", [1]) == {1: 1000}
    else:
        with pytest.raises(ServoHardwareError, match=r"servo 1 .*\(angle\)"):
            bus.write("Goal_Position", {1: 3500}, sync=False)
        assert bus.read("Goal_Position", [1]) == {1: 3000}  # the firmware clamps
    bus.set_torque([1], False)
    bus.write("Max_Position_Limit", {1: 4095})


def test_hardware_error_is_never_dropped(bus: ServoBus, sim: SimBus) -> None:
    bits = HARDWARE_ERROR_BITS[bus.protocol]["overload"]
    bus.set_torque(IDS, True)
    sim.raise_hardware_error(2, bits)
    with pytest.raises(ServoHardwareError, match=r"servo 2 reports hardware error .*overload") as e:
        bus.sync_read_positions(IDS)
    assert (e.value.id, e.value.bits) == (2, bits)
    assert bus.read_hardware_errors(IDS) == {1: 0, 2: bits, 3: 0}
    bus.set_torque(IDS, False)  # torque off goes through despite the error
    if isinstance(bus, DynamixelBus):
        bus.reboot(2)
        assert bus.read_hardware_errors([2]) == {2: 0}


def test_hardware_error_fault_rule(bus: ServoBus, sim: SimBus) -> None:
    sim.set_faults("hwerror:ids=3:bits=overheat:after=2")
    bus.sync_read_positions(IDS)
    bus.sync_read_positions(IDS)
    with pytest.raises(ServoHardwareError, match=r"servo 3 .*overheat"):
        bus.sync_read_positions(IDS)


def test_dropped_reply_is_retried(bus: ServoBus, sim: SimBus) -> None:
    sim.set_faults("drop:count=1:ids=2")
    assert bus.sync_read_positions(IDS) == {1: 1000, 2: 2000, 3: 3000}
    assert bus.stats.retries == 1 and bus.stats.timeouts == 1
    assert dict(sim.state()["fired"])["drop"] == 1


def test_every_reply_dropped_raises_timeout(bus: ServoBus, sim: SimBus) -> None:
    sim.set_faults("drop:every=1")
    with pytest.raises(BusTimeout, match=r"sync read 'Present_Position' .* \(after 3 tries\)"):
        bus.sync_read_positions(IDS)
    sim.set_faults("")
    assert bus.sync_read_positions(IDS)[1] == 1000  # the loop goes on


def test_corrupt_reply(bus: ServoBus, sim: SimBus) -> None:
    sim.set_faults("corrupt:count=1")
    assert bus.read("Present_Position", IDS)[3] == 3000
    assert bus.stats.corrupt == 1
    sim.set_faults("corrupt:every=1")
    with pytest.raises(BusCorruptPacket, match="Incorrect status packet"):
        bus.read_one("Present_Position", 1)


def test_delayed_reply(bus: ServoBus, sim: SimBus) -> None:
    sim.set_faults("delay:ms=5:count=1")
    assert bus.read_one("Present_Position", 1) == 1000  # within the 50 ms margin
    assert bus.stats.retries == 0
    sim.set_faults("delay:ms=400:count=1")
    with pytest.raises(BusTimeout):
        bus.read_one("Present_Position", 1)
    sim.state()  # barrier: the emulator has sent the late reply by now
    # the late (stale) reply must not be taken as the answer to a new request,
    # neither by another servo nor by the same servo once it has moved
    assert bus.read_one("Present_Position", 2) == 2000
    sim.set_faults("delay:ms=400:count=1")
    with pytest.raises(BusTimeout):
        bus.read_one("Present_Position", 1)
    sim.state()
    sim.move(1, 1234)
    assert bus.read_one("Present_Position", 1) == 1234
    assert bus.read("Present_Position", IDS) == {1: 1234, 2: 2000, 3: 3000}


def test_late_sync_read_reply_is_never_the_answer_to_a_later_sync_read(
    bus: ServoBus, sim: SimBus
) -> None:
    """The bus's own Sync Read: replies delayed past their timeout come later, at any
    time; the next Sync Read must not take them (the servo has moved since)."""
    sim.set_faults("delay:ms=400:count=1")
    with pytest.raises(BusTimeout):
        bus.read("Present_Position", IDS)
    sim.state()  # barrier: the emulator has sent the late replies by now
    sim.move(1, 1234)
    assert bus.read("Present_Position", IDS) == {1: 1234, 2: 2000, 3: 3000}
    sim.move(1, 1000)


def test_unplug_and_replug(bus: ServoBus, sim: SimBus) -> None:
    sim.unplug()
    with pytest.raises(BusDisconnected, match="after 3 tries"):
        bus.sync_read_positions(IDS)
    sim.replug()
    assert bus.sync_read_positions(IDS) == {1: 1000, 2: 2000, 3: 3000}
    assert bus.stats.reconnects == 1


def test_disconnect_fault_rule(bus: ServoBus, sim: SimBus) -> None:
    sim.set_faults("disconnect:ms=100:count=1")
    bus.retry_policy = type(bus.retry_policy)(retries=8, backoff=0.01, factor=1.5)
    assert bus.sync_read_positions(IDS) == {1: 1000, 2: 2000, 3: 3000}
    assert bus.stats.reconnects >= 1


def test_close_disables_torque_also_on_ctrl_c(sim: SimBus) -> None:
    b = BUSES[sim.config.protocol](sim.path, **KW)
    with pytest.raises(KeyboardInterrupt), b:
        b.scan(IDS)
        b.set_torque(IDS, True)
        assert all(s["torque"] for s in sim.state()["servos"].values())
        raise KeyboardInterrupt
    assert not any(s["torque"] for s in sim.state()["servos"].values())


def test_port_not_found_lists_ports(sim: SimBus) -> None:
    b = BUSES[sim.config.protocol]("/dev/does-not-exist-42")
    with pytest.raises(PortNotFound, match=r"'/dev/does-not-exist-42' not found.*; ports: "):
        b.open()


@pytest.mark.parametrize("sim", ["feetech"], indirect=True)
def test_feetech_endianness_global_is_restored(bus: ServoBus) -> None:
    scservo_def.SCS_SETEND(1)  # another SCS (big-endian) user in the same process
    try:
        assert bus.ping(1) == 777
        assert bus.sync_read_positions([1]) == {1: 1000}
    finally:
        scservo_def.SCS_SETEND(0)


@pytest.mark.parametrize("sim", ["feetech"], indirect=True)
def test_feetech_sdk_group_sync_read_stale_data_trait(bus: ServoBus, sim: SimBus) -> None:
    """Pins the SDK trait the bus avoids: GroupSyncRead keeps old data after a failure."""
    port = scservo_sdk.PortHandler(sim.path)
    ph = scservo_sdk.PacketHandler(0)
    port.openPort()
    try:
        group = scservo_sdk.GroupSyncRead(port, ph, 56, 2)
        for sid in IDS:
            group.addParam(sid)
        assert group.txRxPacket() == scservo_sdk.COMM_SUCCESS
        sim.set_register(3, "Present_Position", 5)  # not refreshed: no torque, no motion
        sim.set_faults("drop:count=1:ids=2")
        assert group.txRxPacket() != scservo_sdk.COMM_SUCCESS
        assert group.isAvailable(3, 56, 2) and group.getData(3, 56, 2) == 3000  # stale
    finally:
        port.closePort()
    sim.set_faults("drop:count=1:ids=2")
    assert bus.sync_read_positions(IDS)[2] == 2000  # the bus retried instead


@pytest.mark.parametrize("sim", ["dynamixel"], indirect=True)
def test_dynamixel_fast_and_plain_sync_read_agree(sim: SimBus) -> None:
    for fast in (True, False):
        with DynamixelBus(sim.path, fast_sync_read=fast, **KW) as b:
            b.scan(IDS)
            assert b.sync_read_positions(IDS) == {1: 1000, 2: 2000, 3: 3000}


@pytest.mark.parametrize("sim", ["dynamixel"], indirect=True)
def test_dynamixel_broadcast_scan(sim: SimBus) -> None:
    with DynamixelBus(sim.path, **KW) as b:
        assert b.scan() == {1: 1060, 2: 1200, 3: 1020}


@pytest.mark.parametrize("sim", ["feetech"], indirect=True)
def test_feetech_broadcast_ping_raw_sdk(sim: SimBus) -> None:
    """Broadcast PING (used by LeRobot to discover Feetech IDs): every servo answers."""
    import serial

    from robot_ik.drivers.sim import sts_codec

    with serial.Serial(sim.path, 1_000_000, timeout=5) as ser:
        ser.write(sts_codec.encode(sts_codec.BROADCAST_ID, sts_codec.INST_PING))
        data = ser.read(3 * 6)
    assert [(p.id, p.instruction) for p in sts_codec.Decoder().feed(data)] == [
        (1, 0),
        (2, 0),
        (3, 0),
    ]


@pytest.mark.parametrize("protocol", ["dynamixel", "feetech"])
def test_wire_timed_emulator_serves_a_control_loop(protocol: str) -> None:
    cfg = EmulatorConfig(protocol, SERVOS[protocol], wire_timed=True, return_delay=0)
    with SimBus(cfg) as s, BUSES[protocol](s.path, return_delay=0.0, **KW) as b:
        b.scan(IDS)
        b.set_torque(IDS, True)
        for k in range(20):
            b.sync_write_positions({i: 1500 + k for i in IDS})
            assert set(b.sync_read_positions(IDS)) == set(IDS)
        wait_for(lambda: b.sync_read_positions(IDS) == dict.fromkeys(IDS, 1519))


@pytest.mark.parametrize("sim", ["dynamixel"], indirect=True)
def test_dynamixel_falls_back_when_firmware_lacks_fast_sync_read(sim: SimBus) -> None:
    """A servo with old firmware stays silent to Fast Sync Read (the whole read times
    out); the bus reads that chain with plain Sync Read after three such reads."""
    try:
        sim.set_register(2, "Firmware_Version", 40)
        with DynamixelBus(sim.path, **KW) as b:
            b.scan(IDS)
            for k in range(6):
                assert b.read("Present_Position", IDS) == {1: 1000, 2: 2000, 3: 3000}
                assert b.stats.timeouts == min(k + 1, 3)  # one lost Fast Sync Read each
            timeouts = b.stats.timeouts
            for _ in range(3):  # servos 1 and 3 still answer Fast Sync Read
                assert b.read("Present_Position", [1, 3]) == {1: 1000, 3: 3000}
            assert b.stats.timeouts == timeouts
        with DynamixelBus(sim.path, fast_sync_read=True, **KW) as forced:
            forced.scan(IDS)
            with pytest.raises(BusTimeout, match="after 3 tries"):
                forced.read("Present_Position", IDS)
    finally:
        sim.reset()


@pytest.mark.parametrize("sim", ["dynamixel"], indirect=True)
def test_dynamixel_byte_stuffing_end_to_end(sim: SimBus) -> None:
    """A value whose bytes hold FF FF FD is stuffed by the SDK and by the emulator."""
    value = 0x00FDFFFF  # little-endian bytes FF FF FD 00
    try:
        for fast in (True, False):
            with DynamixelBus(sim.path, fast_sync_read=fast, **KW) as b:
                b.scan(IDS)
                b.write("Profile_Velocity", {2: value}, sync=False)
                assert b.read_one("Profile_Velocity", 2) == value
                b.write("Profile_Velocity", {1: value, 3: value})  # sync write
                assert b.read("Profile_Velocity", IDS) == {1: value, 2: value, 3: value}
                b.write("Profile_Velocity", dict.fromkeys(IDS, 0))
    finally:
        sim.reset()


SAFE_RAM = {
    "dynamixel": ["LED", "Profile_Velocity", "Profile_Acceleration", "Goal_PWM", "Goal_Velocity"],
    "feetech": ["Acceleration", "Goal_Velocity", "Goal_Time", "Torque_Limit"],
}


def test_register_values_survive_the_wire(sim: SimBus) -> None:
    """Property: any value of a RAM register, written through the SDK, reads back the same."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from robot_ik.drivers.tables import model_by_name

    protocol = sim.config.protocol
    model = model_by_name(SERVOS[protocol][0][1])
    with BUSES[protocol](sim.path, **KW) as b:
        b.scan(IDS)

        @settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
        @given(st.sampled_from(SAFE_RAM[protocol]), st.data())
        def check(name: str, data: st.DataObject) -> None:
            lo, hi = model.register(name).value_range
            values = {sid: data.draw(st.integers(lo, hi)) for sid in IDS}
            b.write(name, values)
            assert b.read(name, IDS) == values
            assert b.read_one(name, 2) == values[2]

        try:
            check()
        finally:
            sim.reset()
