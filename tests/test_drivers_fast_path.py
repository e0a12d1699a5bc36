"""The control loop's fast path (one exchange on the port's descriptor) on bad replies.

The servo side of a pty is played here, byte for byte, by :class:`ScriptedChain`: a
thread that decodes each request with the emulator's own codecs and answers every
request that awaits a reply with the next scripted bytes (a clean chain's replies,
noise, a cut-off reply, silence, or the port vanishing). The bus and the vendor SDKs
run unmodified; the fast path's first try and the SDK's retries meet the same bytes.
Waiting is on the chain's events with generous timeouts, never on sleeps.
"""

from __future__ import annotations

import os
import random
import select
import termios
import threading
import tty
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from robot_ik import models
from robot_ik.drivers.bus import ServoBus
from robot_ik.drivers.calibration import CommandOutOfRange, ServoCalibration
from robot_ik.drivers.dynamixel import DynamixelBus
from robot_ik.drivers.errors import (
    BusCorruptPacket,
    BusDisconnected,
    BusError,
    BusTimeout,
    ServoHardwareError,
)
from robot_ik.drivers.feetech import FeetechBus
from robot_ik.drivers.joint_bus import JointBus
from robot_ik.drivers.servo_map import load_servo_map
from robot_ik.drivers.sim import dxl_codec, sts_codec
from robot_ik.drivers.tables import model_by_name
from robot_ik.errors import InputError

IDS = [1, 2, 3, 4, 5, 6]
VALUES = {1: 100, 2: -5, 3: 2048, 4: 4095, 5: 0, 6: -300}
MODEL = {"feetech": "STS3215", "dynamixel": "XL430-W250"}
#: Scripted answer that closes the servo side of the pty (the adapter vanishes).
VANISH = object()
# A generous fixed margin: the machine is shared; timing is the benchmark's business.
KW = {"timeout_margin": 0.05, "retries": 2}


def clean_reply(
    protocol: str, values: dict[int, int], errors: dict[int, int] | None = None
) -> bytes:
    """What a healthy chain answers to a Sync Read (Dynamixel: Fast Sync Read) of
    ``Present_Position`` of ``values``'s ids."""
    reg = model_by_name(MODEL[protocol]).register("Present_Position")
    errors = errors or {}
    if protocol == "feetech":
        return b"".join(
            sts_codec.encode_status(sid, errors.get(sid, 0), reg.encode(v))
            for sid, v in values.items()
        )
    items = [(errors.get(sid, 0), sid, reg.encode(v)) for sid, v in values.items()]
    return dxl_codec.encode_fast_sync_status(items)


def status(protocol: str, sid: int, data: bytes) -> bytes:
    """One servo's status packet (the reply to a READ)."""
    if protocol == "feetech":
        return sts_codec.encode_status(sid, 0, data)
    return dxl_codec.encode_status(sid, 0, data)


class ScriptedChain:
    """The servo side of a pty, answering requests from a script.

    Requests without a reply (Sync Write) are recorded only; every other request
    takes the next scripted answer: bytes to write, None (silence) or
    :data:`VANISH` (the pty's master side is closed). A request past the end of
    the script is left unanswered.
    """

    def __init__(self, protocol: str, script: list[object]) -> None:
        self.protocol, self.script = protocol, list(script)
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self._slave: int | None = slave  # held until the bus has opened the path
        self.requests: list[int] = []  # instruction of each request
        self.params: list[bytes] = []  # and its parameters
        self.answered = threading.Semaphore(0)  # one release per scripted answer
        self._stop = threading.Event()
        self._decoder = sts_codec.Decoder() if protocol == "feetech" else dxl_codec.Decoder()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def release_slave(self) -> None:
        """Close the test's own handle of the slave side (the bus holds it now)."""
        if self._slave is not None:
            os.close(self._slave)
            self._slave = None

    def _serve(self) -> None:
        while not self._stop.is_set() and self.master >= 0:
            if not select.select([self.master], [], [], 0.05)[0]:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            for pkt in self._decoder.feed(data):
                self.requests.append(pkt.instruction)
                self.params.append(pkt.params)
                if pkt.instruction == 0x83 or not self.script:  # Sync Write: no reply
                    continue
                self._answer(self.script.pop(0))

    def _answer(self, answer: object) -> None:
        if answer is VANISH:
            os.close(self.master)
            self.master = -1
        elif isinstance(answer, bytes):
            os.write(self.master, answer)
        self.answered.release()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.release_slave()
        if self.master >= 0:
            os.close(self.master)
            self.master = -1


BUSES: dict[str, type[ServoBus]] = {"feetech": FeetechBus, "dynamixel": DynamixelBus}
Run = Callable[..., tuple[ServoBus, ScriptedChain]]


@pytest.fixture(params=["feetech", "dynamixel"])
def protocol(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def open_bus(protocol: str, chain: ScriptedChain, **extra: object) -> ServoBus:
    kwargs = {"fast_sync_read": True} if protocol == "dynamixel" else {}
    bus = BUSES[protocol](chain.path, **kwargs, **KW, **extra).open()
    chain.release_slave()
    return bus


@pytest.fixture
def run(protocol: str) -> Iterator[Run]:
    """``run(script)``: a bus on a :class:`ScriptedChain` playing ``script``; both are
    closed after the test."""
    opened: list[tuple[ServoBus, ScriptedChain]] = []

    def start(script: list[object], **extra: object) -> tuple[ServoBus, ScriptedChain]:
        chain = ScriptedChain(protocol, script)
        try:
            bus = open_bus(protocol, chain, **extra)
        except BaseException:
            chain.close()
            raise
        opened.append((bus, chain))
        return bus, chain

    try:
        yield start
    finally:
        for bus, chain in opened:
            bus.close()
            chain.close()


def test_a_clean_chain_is_read_on_the_fast_path(protocol: str, run: Run) -> None:
    bus, _ = run([clean_reply(protocol, VALUES)] * 2)
    assert bus.sync_read_positions(IDS) == VALUES  # negative values too (sign-magnitude)
    assert bus.sync_read_positions(IDS) == VALUES
    assert bus.stats.transactions == 2 and bus.stats.retries == 0
    assert bus.reply_timer.samples == 2  # each first-try reply is a sample


def test_noise_is_retried_and_the_next_clean_reply_taken(protocol: str, run: Run) -> None:
    reply = clean_reply(protocol, VALUES)
    noise = bytes(random.Random(7).randrange(256) for _ in reply)
    bus, _ = run([noise, reply])
    assert bus.sync_read_positions(IDS) == VALUES
    assert bus.stats.retries == 1
    assert bus.stats.timeouts + bus.stats.corrupt == 1
    assert bus.reply_timer.samples == 0  # Karn's rule: a retried read gives no sample


def test_a_bad_checksum_every_time_raises_corrupt_packet(protocol: str, run: Run) -> None:
    reply = bytearray(clean_reply(protocol, VALUES))
    reply[-1] ^= 0xFF  # the last servo's checksum (Dynamixel: the packet CRC)
    bus, _ = run([bytes(reply)] * 3)
    with pytest.raises(BusCorruptPacket, match=r"sync read 'Present_Position'.*after 3 tries"):
        bus.sync_read_positions(IDS)
    assert bus.stats.corrupt == 3


def test_a_cut_off_reply_is_retried(protocol: str, run: Run) -> None:
    reply = clean_reply(protocol, VALUES)
    bus, _ = run([reply[:-3], reply])
    assert bus.sync_read_positions(IDS) == VALUES
    assert bus.stats.retries == 1
    assert bus.stats.timeouts + bus.stats.corrupt == 1


def test_silence_every_time_raises_timeout(protocol: str, run: Run) -> None:
    bus, chain = run([None] * 3)
    with pytest.raises(BusTimeout, match=r"sync read 'Present_Position'.*after 3 tries"):
        bus.sync_read_positions(IDS)
    assert bus.stats.timeouts == 3
    assert len(chain.requests) == 3


def test_bytes_after_a_clean_reply_go_to_the_sdks_parser(protocol: str, run: Run) -> None:
    """A reply longer than a healthy chain's is not parsed on the fast path; the SDK's
    parser reads the clean packets in front of the extra bytes."""
    bus, _ = run([clean_reply(protocol, VALUES) + b"\x00\x01"])
    assert bus.sync_read_positions(IDS) == VALUES
    assert bus.stats.retries == 0


@pytest.mark.parametrize("protocol", ["feetech"])
def test_a_status_error_on_the_fast_path_is_never_dropped(protocol: str, run: Run) -> None:
    """Feetech: error bits in one servo's reply raise ServoHardwareError for that servo
    (Dynamixel's alert bit makes the bus read Hardware_Error_Status, see test_drivers_bus)."""
    bus, _ = run([clean_reply(protocol, VALUES, {4: 0x20})])
    with pytest.raises(ServoHardwareError, match=r"servo 4 reports hardware error 0x20"):
        bus.sync_read_positions(IDS)


def test_the_port_vanishing_during_the_wait_is_a_disconnect(protocol: str, run: Run) -> None:
    bus, chain = run([VANISH])
    with pytest.raises(BusDisconnected, match="after 3 tries"):
        bus.sync_read_positions(IDS)
    assert chain.requests == [0x82 if protocol == "feetech" else 0x8A]  # the fast path's
    with pytest.raises(BusDisconnected):  # and the sync write, on the fast path too
        bus.sync_write_positions({1: 2048, 2: 2048})


def test_a_sync_write_is_one_packet_on_the_wire(protocol: str, run: Run) -> None:
    bus, chain = run([clean_reply(protocol, VALUES)])
    bus.sync_write_positions({1: 1000, 2: 3000})
    assert bus.sync_read_positions(IDS) == VALUES
    assert chain.answered.acquire(timeout=10)
    assert chain.requests[0] == 0x83  # the Sync Write went first, with no reply awaited
    assert bus.stats.transactions == 2


def test_sdk_transactions_after_the_fast_path_read_with_vmin_zero(protocol: str, run: Run) -> None:
    """The fast path waits with VMIN at the reply size; the SDK's own reads (here a
    READ of one register) get the port back as pyserial set it, VMIN 0."""
    reg = model_by_name(MODEL[protocol]).register("Present_Position")
    bus, _ = run([clean_reply(protocol, VALUES), status(protocol, 2, reg.encode(-5))])
    assert bus.sync_read_positions(IDS) == VALUES
    fd = bus._port.descriptor()  # type: ignore[attr-defined]
    assert termios.tcgetattr(fd)[6][termios.VMIN] == len(clean_reply(protocol, VALUES))
    assert bus.read_one("Present_Position", 2) == -5
    assert termios.tcgetattr(fd)[6][termios.VMIN] == 0


@pytest.mark.parametrize("protocol", ["feetech", "dynamixel"])
def test_the_first_fast_path_read_of_a_fresh_wire_timed_emulator_does_not_time_out(
    protocol: str,
) -> None:
    """Regression (a healthy bus's first transaction after an emulator started once
    failed after 3 tries): the fast path's first reads wait with the reply timer's
    conservative start margin, so a freshly started wire-timed emulator answers the
    very first Sync Read in time."""
    from robot_ik.drivers.sim.emulator import EmulatorConfig, SimBus

    servos = tuple((i, MODEL[protocol], 2048.0) for i in IDS)
    for _ in range(3):
        cfg = EmulatorConfig(protocol, servos, wire_timed=True, return_delay=0)
        kwargs = {"fast_sync_read": True} if protocol == "dynamixel" else {}
        with SimBus(cfg) as sim, BUSES[protocol](sim.path, return_delay=0.0, **kwargs) as bus:
            assert bus.margin is not None and bus.margin >= 0.05
            assert bus.sync_read_positions(IDS) == dict.fromkeys(IDS, 2048)
            assert bus.stats.timeouts == 0 and bus.stats.transactions == 1


# -- the tick as one transaction: Sync Write and Sync Read in one write ------------
GOALS = {1: 1000, 2: 3000, 3: 2048, 4: 10, 5: 4000, 6: 2047}


def read_instruction(protocol: str) -> int:
    return 0x82 if protocol == "feetech" else 0x8A


def goal_params(protocol: str, goals: dict[int, int]) -> bytes:
    """The parameters of the Sync Write of ``goals`` to Goal_Position (the SDK's layout)."""
    reg = model_by_name(MODEL[protocol]).register("Goal_Position")
    head = bytes((reg.address, reg.size))
    if protocol == "dynamixel":
        head = reg.address.to_bytes(2, "little") + reg.size.to_bytes(2, "little")
    return head + b"".join(bytes((sid,)) + reg.encode(v) for sid, v in goals.items())


def test_write_read_sends_both_packets_and_reads_the_replies(protocol: str, run: Run) -> None:
    bus, chain = run([clean_reply(protocol, VALUES)] * 2)
    assert bus.sync_write_read_positions(GOALS, IDS) == VALUES
    assert bus.sync_write_read_positions(GOALS, IDS) == VALUES
    assert chain.requests == [0x83, read_instruction(protocol)] * 2
    assert chain.params[0] == goal_params(protocol, GOALS)
    assert bus.stats.transactions == 2 and bus.stats.retries == 0
    # one sample a clean reply: taken at once when the reply came sooner than the wire
    # allows (the scripted chain answers at once), else still in the tick plan's batch of 8
    # (a loaded host answers later; asserting on the taken ones alone failed there)
    ticks = bus._position_ticks.values()  # type: ignore[attr-defined]
    assert bus.reply_timer.samples + sum(int(t.ints[I_SAMPLES]) for t in ticks) == 2


def test_write_read_noise_is_retried_whole(protocol: str, run: Run) -> None:
    """A failed try sends the goals again with the read (a goal written twice is the
    same goal), and the retry gives the reply timer no sample (Karn's rule)."""
    reply = clean_reply(protocol, VALUES)
    noise = bytes(random.Random(11).randrange(256) for _ in reply)
    bus, chain = run([noise, reply])
    assert bus.sync_write_read_positions(GOALS, IDS) == VALUES
    assert chain.requests == [0x83, read_instruction(protocol)] * 2
    assert chain.params[2] == goal_params(protocol, GOALS)
    assert bus.stats.retries == 1 and bus.reply_timer.samples == 0


def test_write_read_cut_off_reply_then_bad_checksums_raise(protocol: str, run: Run) -> None:
    reply = clean_reply(protocol, VALUES)
    bad = bytearray(reply)
    bad[-1] ^= 0xFF
    bus, _ = run([reply[:-3], bytes(bad), bytes(bad)])
    with pytest.raises(
        (BusCorruptPacket, BusTimeout), match=r"sync read .Present_Position.*after 3 tries"
    ):
        bus.sync_write_read_positions(GOALS, IDS)
    assert bus.stats.retries == 2


def test_write_read_silence_raises_timeout(protocol: str, run: Run) -> None:
    bus, chain = run([None] * 3)
    with pytest.raises(BusTimeout, match=r"'Present_Position'.*after 3 tries"):
        bus.sync_write_read_positions(GOALS, IDS)
    assert bus.stats.timeouts == 3
    assert chain.requests == [0x83, read_instruction(protocol)] * 3


def test_write_read_the_port_vanishing_is_a_disconnect(protocol: str, run: Run) -> None:
    bus, chain = run([VANISH])
    with pytest.raises(BusDisconnected, match="after 3 tries"):
        bus.sync_write_read_positions(GOALS, IDS)
    assert chain.requests == [0x83, read_instruction(protocol)]


@pytest.mark.parametrize("protocol", ["feetech"])
def test_write_read_status_error_is_never_dropped(protocol: str, run: Run) -> None:
    bus, _ = run([clean_reply(protocol, VALUES, {2: 0x08})])
    with pytest.raises(ServoHardwareError, match=r"servo 2 reports hardware error 0x08"):
        bus.sync_write_read_positions(GOALS, IDS)


def test_write_read_bad_goal_is_refused_before_anything_is_sent(protocol: str, run: Run) -> None:
    bus, chain = run([clean_reply(protocol, VALUES)])
    with pytest.raises(InputError, match="Goal_Position"):
        bus.sync_write_read_positions({**GOALS, 3: 2**40}, IDS)
    with pytest.raises(InputError, match="read-only"):
        bus.write_read("Present_Position", GOALS, "Present_Position", IDS)
    assert bus.sync_read_positions(IDS) == VALUES  # the chain's first request is this read
    assert chain.requests == [read_instruction(protocol)]


@pytest.mark.parametrize("protocol", ["feetech"])  # so101's servos
def test_joint_bus_write_read_refuses_out_of_range_commands_before_sending(
    protocol: str, run: Run
) -> None:
    """``JointBus.write_read`` (the teleoperation loop's tick) checks every joint
    against the calibration first: CommandOutOfRange, nothing on the wire."""
    smap = load_servo_map(models.servo_map_path("so101", must_exist=True))
    cal = ServoCalibration.from_servo_map(smap)
    bus, chain = run([clean_reply("feetech", dict.fromkeys(cal.ids, 2048))])
    arm = JointBus(bus, cal)
    q = np.zeros(len(arm.joint_names))
    q[0] = 100.0  # [rad]: far outside any range
    with pytest.raises(CommandOutOfRange):
        arm.write_read(q)
    assert chain.requests == []
    present = arm.write_read(np.zeros(len(arm.joint_names)))
    assert chain.requests == [0x83, 0x82]
    np.testing.assert_allclose(present, arm.calibration.tick_scale().to_rad([2048] * len(cal.ids)))


def test_a_reply_in_before_its_wire_time_makes_the_next_exchange_flush(
    protocol: str, run: Run
) -> None:
    """Regression guard of the skipped ``tcflush``: a reply complete before it could
    have crossed the wire was waiting before its request (a late answer to an earlier
    one); the exchange after it drops unread input first, so a stale reply never
    shifts the replies after it. At 57,600 baud the chain's instant answers are all
    that early."""
    later = {sid: v + 1 for sid, v in VALUES.items()}
    bus, chain = run([clean_reply(protocol, VALUES), clean_reply(protocol, later)], baudrate=57600)
    assert bus.sync_write_read_positions(GOALS, IDS) == VALUES
    port = bus._port  # type: ignore[attr-defined]
    assert port.stray_input  # instant: in before half its wire time
    stale = clean_reply(protocol, {sid: 0 for sid in IDS})
    os.write(chain.master, stale)  # a late reply arrives between two ticks
    fd = port.descriptor()
    assert select.select([fd], [], [], 10)[0]  # it is in (VMIN: all of it)
    assert bus.sync_write_read_positions(GOALS, IDS) == later  # flushed, not taken


@pytest.mark.parametrize("protocol", ["feetech", "dynamixel"])
def test_the_flush_is_skipped_only_after_a_clean_exchange_on_the_wire(protocol: str) -> None:
    """On the wire-timed emulator replies come no sooner than the wire allows: after a
    clean exchange the next one skips its ``tcflush``; any SDK transaction (which may
    leave a late reply) brings it back."""
    from robot_ik.drivers.sim.emulator import EmulatorConfig, SimBus

    servos = tuple((i, MODEL[protocol], 2048.0) for i in IDS)
    cfg = EmulatorConfig(protocol, servos, wire_timed=True, return_delay=0)
    kwargs = {"fast_sync_read": True} if protocol == "dynamixel" else {}
    with SimBus(cfg) as sim, BUSES[protocol](sim.path, return_delay=0.0, **kwargs) as bus:
        port = bus._port  # type: ignore[attr-defined]
        goals = dict.fromkeys(IDS, 2048)
        assert bus.sync_write_read_positions(goals, IDS) == dict.fromkeys(IDS, 2048)
        assert not port.stray_input
        assert bus.read_one("Present_Position", 3) == 2048  # through the SDK
        assert port.stray_input
        assert bus.sync_write_read_positions(goals, IDS) == dict.fromkeys(IDS, 2048)
        assert not port.stray_input


# -- the tick as one compiled call (tick_kernel) --------------------------------
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from robot_ik.drivers import tick_kernel  # noqa: E402
from robot_ik.drivers.control_tick import I_SAMPLES, S_DRY, TickPlan  # noqa: E402
from robot_ik.drivers.sync_packets import SyncReadTemplate, SyncWriteTemplate  # noqa: E402


def offline_plan(
    protocol: str, ids: list[int]
) -> tuple[TickPlan, SyncWriteTemplate, SyncReadTemplate]:
    """A tick plan of Goal_Position / Present_Position on ``ids``, made without a bus."""
    model = model_by_name(MODEL[protocol])
    goal, present = model.register("Goal_Position"), model.register("Present_Position")
    writer = SyncWriteTemplate(protocol, goal.address, goal.size, ids, code=goal.wire_code)
    reader = SyncReadTemplate(protocol, present.address, present.size, ids, code=present.wire_code)
    plan = TickPlan(protocol, goal, present, ids, templates=(writer, reader), scale=None, epoch=0)
    return plan, writer, reader


chains = st.lists(st.integers(0, 252), min_size=1, max_size=8, unique=True)


@settings(max_examples=60, deadline=None)
@given(protocol=st.sampled_from(["feetech", "dynamixel"]), ids=chains, data=st.data())
def test_the_compiled_packets_and_parse_equal_the_python_ones(
    protocol: str, ids: list[int], data: st.DataObject
) -> None:
    """Byte for byte: the kernel's Sync Write + Sync Read request is the templates' (the
    SDK's bytes, tests/test_drivers_sync_packets.py), and its parse of a clean reply
    gives the values the template's parse and ``Register.from_wire`` give."""
    plan, writer, reader = offline_plan(protocol, ids)
    goal = model_by_name(MODEL[protocol]).register("Goal_Position")
    lo, hi = goal.value_range
    goals = data.draw(st.lists(st.integers(lo, hi), min_size=len(ids), max_size=len(ids)))
    plan.ticks[:] = goals
    packet = writer.packet(goal.to_wire(goals))
    status = plan.kernel(-1, *plan.args)
    if b"\xff\xff\xfd" in packet[7:-2] and protocol == "dynamixel":
        assert status == tick_kernel.S_STUFFING  # the Python path stuffs it
    else:
        assert status == S_DRY and plan.request() == packet + reader.request
    present = model_by_name(MODEL[protocol]).register("Present_Position")
    lo, hi = present.value_range
    values = data.draw(st.lists(st.integers(lo, hi), min_size=len(ids), max_size=len(ids)))
    reply = clean_reply(protocol, dict(zip(ids, values, strict=True)))
    ints, buf, expect, table, out = plan.ints, plan.reply, plan.expect, plan.table, plan.present
    buf[: len(reply)] = np.frombuffer(reply, np.uint8)
    assert tick_kernel._clean(ints, buf, expect, table)
    tick_kernel._unpack(ints, buf, out)
    parsed = reader.parse(reply)
    assert parsed is not None
    assert out.tolist() == present.from_wire(parsed[1]) == values


@settings(max_examples=60, deadline=None)
@given(protocol=st.sampled_from(["feetech", "dynamixel"]), flip=st.integers(0, 10_000))
def test_the_compiled_parse_refuses_every_changed_byte(protocol: str, flip: int) -> None:
    """Any one byte of a clean reply changed (header, ID, length, status, value or
    checksum) is not a clean reply to the kernel either: the Python path gets it."""
    plan, _, reader = offline_plan(protocol, IDS)
    reply = bytearray(clean_reply(protocol, VALUES))
    at = flip % len(reply)
    reply[at] ^= 1 + flip % 255
    ints, buf, expect, table = plan.ints, plan.reply, plan.expect, plan.table
    buf[: len(reply)] = np.frombuffer(bytes(reply), np.uint8)
    assert not tick_kernel._clean(ints, buf, expect, table)
    assert reader.parse(bytes(reply)) is None or reader.parse(bytes(reply))[0] != (0,) * 6


def arm_plan(bus: ServoBus) -> TickPlan:
    plan = bus.tick_plan("Goal_Position", "Present_Position", IDS)
    assert plan is not None
    return plan


def goal_array() -> np.ndarray:
    return np.array([GOALS[sid] for sid in IDS], dtype=np.int64)


def test_the_compiled_tick_takes_a_clean_chain(protocol: str, run: Run) -> None:
    bus, chain = run([clean_reply(protocol, VALUES)] * 2)
    plan = arm_plan(bus)
    out = bus.try_tick(plan, goal_array())
    assert out is not None and out.tolist() == [VALUES[sid] for sid in IDS]
    assert bus.tick(plan, goal_array()).tolist() == [VALUES[sid] for sid in IDS]
    assert chain.requests == [0x83, read_instruction(protocol)] * 2
    assert chain.params[0] == goal_params(protocol, GOALS)
    assert bus.stats.transactions == 2 and bus.stats.retries == 0
    # one sample a clean reply: taken at once when the reply came sooner than the wire
    # allows (the scripted chain answers at once), else still in the plan's batch of 8
    # (a loaded host answers later; asserting on the taken ones alone failed there)
    assert bus.reply_timer.samples + int(plan.ints[I_SAMPLES]) == 2


def test_the_compiled_tick_hands_noise_to_the_python_path(protocol: str, run: Run) -> None:
    reply = clean_reply(protocol, VALUES)
    noise = bytes(random.Random(11).randrange(256) for _ in reply)
    bus, chain = run([noise, reply])
    assert bus.tick(arm_plan(bus), goal_array()).tolist() == [VALUES[sid] for sid in IDS]
    assert chain.requests == [0x83, read_instruction(protocol)] * 2  # retried whole
    assert bus.stats.retries == 1 and bus.reply_timer.samples == 0  # Karn's rule


def test_the_compiled_tick_bad_checksums_raise_corrupt(protocol: str, run: Run) -> None:
    bad = bytearray(clean_reply(protocol, VALUES))
    bad[-1] ^= 0xFF
    bus, _ = run([bytes(bad)] * 3)
    with pytest.raises(BusCorruptPacket, match=r"sync read 'Present_Position'.*after 3 tries"):
        bus.tick(arm_plan(bus), goal_array())
    assert bus.stats.corrupt == 3 and bus.stats.transactions == 3


def test_the_compiled_tick_completes_a_cut_off_reply_or_retries(protocol: str, run: Run) -> None:
    reply = clean_reply(protocol, VALUES)
    bus, _ = run([reply[:-3], reply])
    assert bus.tick(arm_plan(bus), goal_array()).tolist() == [VALUES[sid] for sid in IDS]
    assert bus.stats.retries == 1 and bus.stats.timeouts + bus.stats.corrupt == 1


def test_the_compiled_tick_silence_raises_timeout(protocol: str, run: Run) -> None:
    bus, chain = run([None] * 3)
    with pytest.raises(BusTimeout, match=r"'Present_Position'.*after 3 tries"):
        bus.tick(arm_plan(bus), goal_array())
    assert bus.stats.timeouts == 3
    assert chain.requests == [0x83, read_instruction(protocol)] * 3


def test_the_compiled_tick_gives_extra_bytes_to_the_sdks_parser(protocol: str, run: Run) -> None:
    bus, _ = run([clean_reply(protocol, VALUES) + b"\x00\x01"] * 2)
    plan = arm_plan(bus)
    assert bus.tick(plan, goal_array()).tolist() == [VALUES[sid] for sid in IDS]
    assert bus.stats.retries == 0
    assert bus._port.stray_input  # type: ignore[attr-defined]  # the next tick flushes


@pytest.mark.parametrize("protocol", ["feetech"])
def test_the_compiled_tick_never_drops_a_status_error(protocol: str, run: Run) -> None:
    bus, _ = run([clean_reply(protocol, VALUES, {2: 0x08})])
    with pytest.raises(ServoHardwareError, match=r"servo 2 reports hardware error 0x08"):
        bus.tick(arm_plan(bus), goal_array())


def test_the_compiled_tick_port_vanishing_is_a_disconnect(protocol: str, run: Run) -> None:
    bus, chain = run([VANISH])
    with pytest.raises(BusDisconnected, match="after 3 tries"):
        bus.tick(arm_plan(bus), goal_array())
    assert chain.requests == [0x83, read_instruction(protocol)]


def test_the_compiled_tick_refuses_bad_goals_before_sending(protocol: str, run: Run) -> None:
    bus, chain = run([clean_reply(protocol, VALUES)])
    plan = arm_plan(bus)
    bad = goal_array()
    bad[3] = 2**40
    assert bus.try_tick(plan, bad) is None  # nothing sent: the Python path refuses
    with pytest.raises(InputError, match="Goal_Position"):
        bus.tick(plan, bad)
    with pytest.raises(InputError, match="needs 6 goals"):
        bus.tick(plan, goal_array()[:3])
    assert chain.requests == []
    assert bus.stats.transactions == 0


@pytest.mark.parametrize("protocol", ["feetech"])  # so101's servos
def test_joint_bus_compiled_tick_refuses_out_of_range_and_nan(protocol: str, run: Run) -> None:
    """``JointBus.write_read`` runs the compiled tick in radians: a joint outside its
    calibrated range or NaN is refused (CommandOutOfRange) with nothing on the wire,
    and the radians read back are the calibration's own conversion."""
    smap = load_servo_map(models.servo_map_path("so101", must_exist=True))
    cal = ServoCalibration.from_servo_map(smap)
    reply = clean_reply("feetech", {sid: 2000 + sid for sid in cal.ids})
    bus, chain = run([reply])
    arm = JointBus(bus, cal)
    scale = cal.tick_scale()
    for bad in (100.0, float("nan")):
        q = np.zeros(len(arm.joint_names))
        q[2] = bad
        with pytest.raises(CommandOutOfRange):
            arm.write_read(q)
    assert chain.requests == []
    q = np.linspace(-0.2, 0.2, len(arm.joint_names))
    present = arm.write_read(q)
    np.testing.assert_array_equal(present, scale.to_rad([2000 + sid for sid in cal.ids]))
    ticks = scale.to_ticks(q)
    assert chain.params[0] == goal_params("feetech", dict(zip(cal.ids, ticks, strict=True)))


@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_the_compiled_radians_equal_the_tick_scale(data: st.DataObject) -> None:
    """The kernel's radians -> ticks (and refusal) and ticks -> radians are
    ``TickScale.to_ticks`` / ``to_rad`` to the bit."""
    smap = load_servo_map(models.servo_map_path("so101", must_exist=True))
    scale = ServoCalibration.from_servo_map(smap).tick_scale()
    rows = scale.rows()
    n = rows.shape[1]
    q = np.array(data.draw(st.lists(st.floats(-4.0, 4.0), min_size=n, max_size=n)))
    ticks = np.zeros(n, dtype=np.int64)
    ok = tick_kernel._ticks_of_rad(q, rows, ticks)
    try:
        expected = scale.to_ticks(q)
    except CommandOutOfRange:
        assert not ok
    else:
        assert ok and ticks.tolist() == expected
        back = (ticks - rows[0]) * rows[1] * rows[2]
        np.testing.assert_array_equal(back, scale.to_rad(expected))


def test_importing_the_drivers_does_not_import_numba() -> None:
    """The compiled tick is imported (and compiled or loaded) on the first tick plan only:
    ``import robot_ik.drivers`` and the emulator stay free of numba."""
    import subprocess
    import sys

    code = (
        "import sys, robot_ik.drivers, robot_ik.drivers.sim.emulator, "
        "robot_ik.drivers.feetech, robot_ik.drivers.dynamixel, robot_ik.drivers.joint_bus; "
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("protocol", ["feetech", "dynamixel"])
def test_compiled_ticks_on_the_wire_hand_their_samples_over_in_batches(protocol: str) -> None:
    """On the wire-timed emulator (replies no sooner than the wire allows) the ticks
    take their steady case: no flush, the reply timer's samples handed over every
    ``N_SAMPLES`` ticks, each tick one transaction and one ``read`` of the whole reply
    (Feetech's 6 status packets arrive one receive each; the wait ends only when all
    are in, VMIN at the reply size); an SDK transaction in between sends the next tick
    through the full set-up again, and it is still right."""
    from robot_ik.drivers.control_tick import I_NREAD, N_SAMPLES
    from robot_ik.drivers.sim.emulator import EmulatorConfig, SimBus

    servos = tuple((i, MODEL[protocol], 2048.0) for i in IDS)
    cfg = EmulatorConfig(protocol, servos, wire_timed=True, return_delay=0)
    kwargs = {"fast_sync_read": True} if protocol == "dynamixel" else {}
    with SimBus(cfg) as sim, BUSES[protocol](sim.path, return_delay=0.0, **kwargs) as bus:
        port = bus._port  # type: ignore[attr-defined]
        plan = arm_plan(bus)
        goals = np.full(len(IDS), 2048, dtype=np.int64)
        before = bus.reply_timer.samples
        for k in range(N_SAMPLES + 1):
            assert bus.tick(plan, goals).tolist() == [2048] * len(IDS)
            assert plan.port is port and not port.stray_input, f"tick {k}"
            assert plan.ints[I_NREAD] == plan.reply_size, f"tick {k}"
        assert bus.reply_timer.samples == before + N_SAMPLES
        assert bus.stats.transactions == N_SAMPLES + 1 and bus.stats.retries == 0
        assert bus.read_one("Present_Position", 3) == 2048  # through the SDK
        assert port.stray_input and termios.tcgetattr(port.descriptor())[6][termios.VMIN] == 0
        assert bus.tick(plan, goals).tolist() == [2048] * len(IDS)
        assert plan.port is port and not port.stray_input


def test_the_compiled_tick_redoes_a_failed_write_in_python(protocol: str, run: Run) -> None:
    """A ``write`` the kernel could not make (here the bus's descriptor is made one that
    refuses writes) sent nothing: the Python path issues it again for its typed error (a
    lost port), the bus reopens the port and the retry sends the goals and the read once
    more; what went out before is not repeated."""
    reply = clean_reply(protocol, VALUES)
    bus, chain = run([reply, reply])
    bus.timeout_margin = "auto"  # the learned margin: ticks take their steady case
    plan = arm_plan(bus)
    assert bus.tick(plan, goal_array()).tolist() == [VALUES[sid] for sid in IDS]
    port = bus._port  # type: ignore[attr-defined]
    assert plan.port is port
    port.stray_input = False  # as after a clean tick: the kernel's own write comes first
    keeper = os.open(chain.path, os.O_RDWR | os.O_NOCTTY)  # the chain lives on meanwhile
    null = os.open(os.devnull, os.O_RDONLY)
    try:
        os.dup2(null, port.descriptor())  # write() on it fails (EBADF)
        assert bus.tick(plan, goal_array()).tolist() == [VALUES[sid] for sid in IDS]
    finally:
        os.close(null)
        os.close(keeper)
    assert bus.stats.reconnects == 1 and bus.stats.retries == 1
    assert chain.requests == [0x83, read_instruction(protocol)] * 2  # nothing from the failed one


def test_a_tick_on_a_bus_not_open_is_refused_as_any_transaction() -> None:
    bus = FeetechBus("/dev/null")
    plan = arm_plan(bus)
    with pytest.raises(BusError, match="not open"):
        bus.tick(plan, goal_array())
