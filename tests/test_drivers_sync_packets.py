"""The control loop's packets (robot_ik.drivers.sync_packets) against the vendor SDKs' own.

The SDKs are the oracle: their packet handlers build the Sync Write / Sync Read
packets into a port handler that keeps the bytes (a subclass of the SDK's own
``PortHandler``, the extension point the bus uses too), and parse replies
served from a byte buffer. No SDK code is replaced.
"""

from __future__ import annotations

from typing import Any

import dynamixel_sdk as dxl
import pytest
import scservo_sdk as scs
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_ik.drivers.sim import dxl_codec, sts_codec
from robot_ik.drivers.sync_packets import (
    DynamixelPackets,
    FeetechPackets,
    SyncReadTemplate,
    SyncWriteTemplate,
)
from robot_ik.drivers.tables import Register, model_by_name
from robot_ik.errors import InputError

SETTINGS = settings(max_examples=200, deadline=None)


def _capturing(base: type) -> Any:
    """A port handler of SDK ``base`` that keeps what is written and serves ``feed``."""

    class Capture(base):  # type: ignore[misc, valid-type]
        def __init__(self, feed: bytes = b"") -> None:
            super().__init__("/dev/null")  # never opened
            self.sent = bytearray()
            self.feed = bytearray(feed)

        def clearPort(self) -> None:
            pass

        def writePort(self, packet: Any) -> int:
            self.sent += bytes(packet)
            return len(packet)

        def readPort(self, length: int) -> bytes:
            out = bytes(self.feed[:length])
            del self.feed[:length]
            return out

        def setPacketTimeout(self, packet_length: int) -> None:
            pass

        def isPacketTimeout(self) -> bool:
            return not self.feed  # all served: nothing more will come

    return Capture


DxlPort = _capturing(dxl.PortHandler)
StsPort = _capturing(scs.PortHandler)


def ids_and_data(size: int) -> st.SearchStrategy[dict[int, bytes]]:
    """``{servo id: size bytes}`` for 1-12 distinct ids."""
    return st.dictionaries(
        st.integers(0, 252), st.binary(min_size=size, max_size=size), min_size=1, max_size=12
    )


@SETTINGS
@given(data=st.binary(max_size=300), start=st.integers(0, 0xFFFF))
def test_dynamixel_crc_is_the_sdks(data: bytes, start: int) -> None:
    sdk = dxl.PacketHandler(2.0)
    assert dxl_codec.crc16(data, start) == sdk.updateCRC(start, list(data), len(data))
    assert dxl_codec.crc16(memoryview(data)) == sdk.updateCRC(0, list(data), len(data))


@SETTINGS
@given(size=st.sampled_from([1, 2, 4]), address=st.integers(0, 700), draw=st.data())
def test_dynamixel_sync_write_is_the_sdks_packet(size: int, address: int, draw: Any) -> None:
    data = draw.draw(ids_and_data(size))
    params = [b for sid, value in data.items() for b in (sid, *value)]
    sdk, port = dxl.PacketHandler(2.0), DxlPort()
    assert sdk.syncWriteTxOnly(port, address, size, params, len(params)) == dxl.COMM_SUCCESS
    ours = DynamixelPackets().sync_write(address, size, data)
    if b"\xff\xff\xfd" not in bytes(port.sent)[7:-2]:
        assert ours == bytes(port.sent)
    else:  # the SDK drops its own stuffing: compare with its addStuffing and CRC
        stuffed = sdk.addStuffing(list(port.sent))
        crc = sdk.updateCRC(0, stuffed, len(stuffed) - 2)
        assert ours == bytes(stuffed[:-2]) + bytes((crc & 0xFF, crc >> 8))


def test_dynamixel_sync_write_stuffs_a_header_in_its_data() -> None:
    """Goals whose bytes hold FF FF FD get the FD that Protocol 2.0 requires (the SDK's
    ``txPacket`` drops the result of its own ``addStuffing``)."""
    data = {1: b"\xff\xff\xfd\x00", 7: b"\x00\xff\xff\xfd"}
    ours = DynamixelPackets().sync_write(116, 4, data)
    packet = dxl_codec.Decoder().feed(ours)[0]
    assert packet.params == bytes((116, 0, 4, 0, 1, *data[1], 7, *data[7]))
    sdk, port = dxl.PacketHandler(2.0), DxlPort()
    params = [b for sid, value in data.items() for b in (sid, *value)]
    sdk.syncWriteTxOnly(port, 116, 4, params, len(params))
    stuffed = sdk.addStuffing(list(port.sent))
    crc = sdk.updateCRC(0, stuffed, len(stuffed) - 2)
    assert ours == bytes(stuffed[:-2]) + bytes((crc & 0xFF, crc >> 8)) != bytes(port.sent)


@SETTINGS
@given(
    size=st.sampled_from([1, 2, 4]),
    address=st.integers(0, 700),
    ids=st.lists(st.integers(0, 252), min_size=1, max_size=12, unique=True),
    fast=st.booleans(),
)
def test_dynamixel_sync_read_is_the_sdks_packet(
    size: int, address: int, ids: list[int], fast: bool
) -> None:
    sdk, port = dxl.PacketHandler(2.0), DxlPort()
    assert sdk.syncReadTx(port, address, size, ids, len(ids), fast) == dxl.COMM_SUCCESS
    packets = DynamixelPackets()
    assert packets.sync_read(address, size, ids, fast=fast) == bytes(port.sent)
    assert packets.sync_read(address, size, ids, fast=fast) == bytes(port.sent)  # made once


@SETTINGS
@given(size=st.sampled_from([1, 2, 4]), draw=st.data())
def test_fast_sync_read_reply_parses_as_the_sdk_parses_it(size: int, draw: Any) -> None:
    data = draw.draw(ids_and_data(size))
    errors = {sid: draw.draw(st.sampled_from([0, 0, 0x80, 0x01])) for sid in data}
    ids = list(data)
    reply = dxl_codec.encode_fast_sync_status([(errors[i], i, data[i]) for i in ids])
    assert len(reply) == DynamixelPackets.reply_size(size, len(ids))
    flip = draw.draw(st.none() | st.integers(0, len(reply) - 1))
    if flip is not None:
        reply = reply[:flip] + bytes((reply[flip] ^ 0x10,)) + reply[flip + 1 :]
    ours = DynamixelPackets().parse_replies(bytearray(reply), ids, size)
    raw, result, _ = dxl.PacketHandler(2.0).fastSyncReadRx(
        DxlPort(reply), dxl.BROADCAST_ID, (size + 4) * len(ids)
    )
    if flip is None:
        assert ours == {i: (data[i], errors[i]) for i in ids}
    if ours is not None:  # whatever is accepted here, the SDK reads the same
        assert result == dxl.COMM_SUCCESS
        blocks = [bytes(raw[k : k + size + 4]) for k in range(0, len(raw), size + 4)]
        assert {b[1]: (b[2 : 2 + size], b[0]) for b in blocks} == ours


@SETTINGS
@given(size=st.sampled_from([1, 2]), address=st.integers(0, 255), draw=st.data())
def test_feetech_sync_write_is_the_sdks_packet(size: int, address: int, draw: Any) -> None:
    data = draw.draw(ids_and_data(size))
    params = [b for sid, value in data.items() for b in (sid, *value)]
    sdk, port = scs.PacketHandler(0), StsPort()
    assert sdk.syncWriteTxOnly(port, address, size, params, len(params)) == scs.COMM_SUCCESS
    assert FeetechPackets.sync_write(address, size, data) == bytes(port.sent)


@SETTINGS
@given(
    size=st.sampled_from([1, 2]),
    address=st.integers(0, 255),
    ids=st.lists(st.integers(0, 252), min_size=1, max_size=12, unique=True),
)
def test_feetech_sync_read_is_the_sdks_packet(size: int, address: int, ids: list[int]) -> None:
    sdk, port = scs.PacketHandler(0), StsPort()
    assert sdk.syncReadTx(port, address, size, ids, len(ids)) == scs.COMM_SUCCESS
    assert FeetechPackets().sync_read(address, size, ids) == bytes(port.sent)


@SETTINGS
@given(size=st.sampled_from([1, 2]), draw=st.data())
def test_feetech_replies_parse_as_the_sdk_parses_them(size: int, draw: Any) -> None:
    data = draw.draw(ids_and_data(size))
    errors = {sid: draw.draw(st.sampled_from([0, 0, 0x20, 0x01])) for sid in data}
    ids = list(data)
    reply = b"".join(sts_codec.encode_status(i, errors[i], data[i]) for i in ids)
    assert len(reply) == FeetechPackets.reply_size(size, len(ids))
    flip = draw.draw(st.none() | st.integers(0, len(reply) - 1))
    if flip is not None:
        reply = reply[:flip] + bytes((reply[flip] ^ 0x04,)) + reply[flip + 1 :]
    ours = FeetechPackets().parse_replies(bytearray(reply), ids, size)
    if flip is None:
        assert ours == {i: (data[i], errors[i]) for i in ids}
    if ours is not None:  # whatever is accepted here, the SDK reads the same
        sdk, port = scs.PacketHandler(0), StsPort(reply)
        for i in ids:
            got, result, error = sdk.readRx(port, i, size)
            assert result == scs.COMM_SUCCESS
            assert (bytes(got), error) == ours[i]


def _int_registers() -> list[tuple[str, Register]]:
    """(protocol, register) of every register of the STS3215 and the XL330-M288."""
    return [
        (m.protocol, reg)
        for m in (model_by_name("STS3215"), model_by_name("XL330-M288"))
        for reg in m.registers.values()
    ]


@SETTINGS
@given(pair=st.sampled_from(_int_registers()), draw=st.data())
def test_int_templates_are_the_register_codec_on_the_wire(
    pair: tuple[str, Register], draw: Any
) -> None:
    """The fast path packs and unpacks values with ``Register.to_wire`` / ``from_wire``
    and the register's struct code; the bytes equal the per-value ``encode`` path,
    and a reply parses back to the values ``decode`` gives."""
    protocol, reg = pair
    lo, hi = reg.value_range
    ids = draw.draw(st.lists(st.integers(0, 252), min_size=1, max_size=8, unique=True))
    values = [draw.draw(st.integers(lo, hi)) for _ in ids]
    args = (protocol, reg.address, reg.size, ids)
    packets = FeetechPackets() if protocol == "feetech" else DynamixelPackets()
    by_bytes = packets.sync_write(
        reg.address, reg.size, {i: reg.encode(v) for i, v in zip(ids, values, strict=True)}
    )
    ours = SyncWriteTemplate(*args, code=reg.wire_code).packet(reg.to_wire(values))
    assert ours == by_bytes
    if protocol == "feetech":
        reply = b"".join(
            sts_codec.encode_status(i, 0, reg.encode(v)) for i, v in zip(ids, values, strict=True)
        )
    else:
        reply = dxl_codec.encode_fast_sync_status(
            [(0, i, reg.encode(v)) for i, v in zip(ids, values, strict=True)]
        )
    parsed = SyncReadTemplate(*args, code=reg.wire_code).parse(reply)
    assert parsed is not None
    assert reg.from_wire(parsed[1]) == values == [reg.decode(reg.encode(v)) for v in values]


def test_to_wire_names_the_bad_value_as_encode_does() -> None:
    reg = model_by_name("STS3215").register("Goal_Position")
    with pytest.raises(InputError, match=r"value 40000 for register Goal_Position outside"):
        reg.to_wire([100, 40000])
    with pytest.raises(InputError, match=r"value 1.5 for register Goal_Position"):
        reg.to_wire([100, 1.5])  # type: ignore[list-item]
