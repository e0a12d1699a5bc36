"""The control loop's packets, built and parsed with :mod:`struct` over one buffer.

A control loop sends the same two instructions at every tick: a Sync Write of
the goals and a Sync Read of the present positions. The vendor SDKs build each
packet in a Python list, byte by byte (Dynamixel's ``updateCRC`` even rebuilds
its 256-entry table on every call), and parse each reply one byte at a time;
at 1 Mbaud that Python code takes most of the client's CPU. Here everything
that does not change between ticks is made once per (address, size, ids,
value format), in a template the bus keeps with its register plan:

* :class:`SyncWriteTemplate`: the packet with its header and IDs in place; a
  tick packs the values (one ``Struct.pack_into``) and computes the checksum
  of the parameters only (Dynamixel: the CRC state after the header is kept).
* :class:`SyncReadTemplate`: the request itself (the same packet at every tick)
  and one ``Struct`` that unpacks every header, status byte, value and checksum
  of a healthy chain's replies at once.

A reply is accepted here only when it is exactly what a healthy chain sends
(every packet in place and in order, checksums right); anything else is handed
back to the SDK's own parser
(:meth:`robot_ik.drivers.port_io.WireTimedPortMixin.unread`), so lost, late,
corrupt and foreign replies keep the SDK's handling.

Values are packed with a :mod:`struct` code: a register's
(:attr:`robot_ik.drivers.tables.Register.wire_code`, ints) or ``"<size>s"``
(raw bytes, for :class:`FeetechPackets` / :class:`DynamixelPackets`, which take
and give bytes).

Checksums: Feetech ``~(ID + LEN + INST + sum(PARAM)) & 0xFF`` (``sum`` over the
bytes); Dynamixel Protocol 2.0 CRC-16 (polynomial 0x8005), table-driven. Both
are the emulator's own (:mod:`robot_ik.drivers.sim.sts_codec`,
:mod:`robot_ik.drivers.sim.dxl_codec`): one implementation of each protocol's
framing, checked against the vendor SDKs' packet bytes in the tests.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from robot_ik.drivers.sim import dxl_codec, sts_codec

#: Replies as the bus uses them: ``{id: (data, status error byte)}``.
Replies = dict[int, tuple[bytes, int]]
#: A parsed clean reply: (status error bytes, values), both in the request's id order.
Parsed = tuple[tuple[int, ...], tuple[Any, ...]]
V = TypeVar("V")


class _Cache(Generic[V]):
    """A small bounded memo, owned by one packet builder (never module state)."""

    def __init__(self, limit: int = 64) -> None:
        self.limit = limit
        self.items: dict[tuple[Any, ...], V] = {}

    def get(self, key: tuple[Any, ...], make: Callable[[], V]) -> V:
        """The value kept for ``key``, or ``make()``'s, kept (all dropped at the limit)."""
        value = self.items.get(key)
        if value is None:
            if len(self.items) >= self.limit:
                self.items.clear()
            value = self.items[key] = make()
        return value


class SyncWriteTemplate:
    """The Sync Write packet of fixed (address, size, ids): values packed per tick.

    Args:
        protocol: ``"feetech"`` or ``"dynamixel"``.
        address: first register address.
        size: bytes per servo.
        ids: servo IDs, in packet order.
        code: :mod:`struct` code of one value (``"H"``, ``"i"``, ``"2s"`` ...).
    """

    def __init__(
        self, protocol: str, address: int, size: int, ids: Sequence[int], *, code: str
    ) -> None:
        n = len(ids)
        self.protocol, self.address, self.size = protocol, address, size
        self.ids = tuple(ids)
        self._struct = struct.Struct("<" + ("B" + code) * n)
        self._args: list[Any] = [x for sid in ids for x in (sid, 0)]
        plen = n * (1 + size)
        if protocol == "feetech":
            head = bytes((0xFF, 0xFF, sts_codec.BROADCAST_ID, plen + 4))
            head += bytes((sts_codec.INST_SYNC_WRITE, address, size))
            self._crc = 0
        else:
            length = plen + 7
            head = dxl_codec.HEADER + bytes((dxl_codec.BROADCAST_ID, length & 0xFF, length >> 8))
            head += bytes((dxl_codec.INST_SYNC_WRITE,)) + _word(address) + _word(size)
            self._crc = dxl_codec.crc16(head)
        self._head = len(head)
        self._buf = bytearray(head) + bytearray(plen + (1 if protocol == "feetech" else 2))

    def packet(self, values: Sequence[Any]) -> bytes:
        """The packet carrying ``values`` (one per id, in :attr:`ids` order).

        Raises:
            struct.error: a value the code cannot pack (the bus range-checks first).
        """
        args, buf = self._args, self._buf
        args[1::2] = values
        self._struct.pack_into(buf, self._head, *args)
        if self.protocol == "feetech":
            buf[-1] = ~sum(memoryview(buf)[2:-1]) & 0xFF
            return bytes(buf)
        end = len(buf) - 2
        if buf.find(b"\xff\xff\xfd", 7, end) >= 0:  # stuffing due: the general encoder
            return dxl_codec.encode(dxl_codec.BROADCAST_ID, dxl_codec.INST_SYNC_WRITE, buf[8:end])
        crc = dxl_codec.crc16(memoryview(buf)[self._head : end], self._crc)
        buf[end], buf[end + 1] = crc & 0xFF, crc >> 8
        return bytes(buf)


class SyncReadTemplate:
    """The Sync Read request of fixed (address, size, ids) and the parser of its replies.

    Feetech: one status packet per servo, ``FF FF ID LEN ERR DATA CHK``.
    Dynamixel: the one status packet of Fast Sync Read (0x8A),
    ``FF FF FD 00 FE LEN_L LEN_H 55 (ERR ID DATA CRC)...`` whose last CRC is the
    packet's (the inner ones are not checked, as the SDK does not check them).

    Args:
        protocol: ``"feetech"`` or ``"dynamixel"``.
        address: first register address.
        size: bytes per servo.
        ids: servo IDs, in request order (a clean reply keeps it).
        code: :mod:`struct` code of one value.
    """

    def __init__(
        self, protocol: str, address: int, size: int, ids: Sequence[int], *, code: str
    ) -> None:
        n = len(ids)
        self.protocol, self.ids, self.size = protocol, tuple(ids), size
        if protocol == "feetech":
            self.request = sts_codec.encode(
                sts_codec.BROADCAST_ID, sts_codec.INST_SYNC_READ, bytes((address, size, *ids))
            )
            self.reply_size = n * (6 + size)
            self._struct = struct.Struct("<" + ("4sB" + code + "B") * n)
            self._heads = tuple(bytes((0xFF, 0xFF, sid, size + 2)) for sid in ids)
            self._spans = [(k * (6 + size) + 2, (k + 1) * (6 + size) - 1) for k in range(n)]
        else:
            params = _word(address) + _word(size) + bytes(ids)
            self.request = dxl_codec.encode(
                dxl_codec.BROADCAST_ID, dxl_codec.INST_FAST_SYNC_READ, params
            )
            self.reply_size = 8 + n * (size + 4)
            length = self.reply_size - 7
            head = dxl_codec.HEADER + bytes((dxl_codec.BROADCAST_ID, length & 0xFF, length >> 8))
            self._head = head + bytes((dxl_codec.INST_STATUS,))
            self._crc = dxl_codec.crc16(self._head)
            self._struct = struct.Struct("<8s" + ("BB" + code + "H") * n)

    def parse(self, buf: bytes | bytearray) -> Parsed | None:
        """(status error bytes, values) of a healthy chain's replies in ``buf``; None for
        anything else (a wrong length, header, ID, order or checksum)."""
        if len(buf) != self.reply_size:
            return None
        fields = self._struct.unpack(buf)
        if self.protocol == "feetech":
            errors = fields[1::4]
            if fields[0::4] != self._heads or max(errors) > 0x7F:
                return None
            sums = [~sum(buf[a:b]) & 0xFF for a, b in self._spans]
            return (errors, fields[2::4]) if tuple(sums) == fields[3::4] else None
        if fields[0] != self._head or fields[2::4] != self.ids:
            return None
        if dxl_codec.crc16(memoryview(buf)[8:-2], self._crc) != fields[-1]:
            return None
        return fields[1::4], fields[3::4]


@dataclass(frozen=True)
class SyncTemplates:
    """The fast-path packets of one (register, ids): its Sync Read, and its Sync Write
    when the register is writable."""

    read: SyncReadTemplate
    write: SyncWriteTemplate | None


class _SyncReads:
    """The Sync Read side both protocols' packet builders share: one template per
    (address, size, ids) on bytes values, and the parse of a healthy chain's replies."""

    protocol: str

    def __init__(self) -> None:
        self._reads: _Cache[SyncReadTemplate] = _Cache()

    def read_template(self, address: int, size: int, ids: Sequence[int]) -> SyncReadTemplate:
        """The (Fast, on Dynamixel) Sync Read of ``ids`` on bytes values (made once per
        address, size, ids)."""
        return self._reads.get(
            (address, size, *ids),
            lambda: SyncReadTemplate(self.protocol, address, size, ids, code=f"{size}s"),
        )

    def parse_replies(
        self, buf: bytes | bytearray, ids: Sequence[int], size: int
    ) -> Replies | None:
        """The replies in ``buf`` if it holds exactly a healthy chain's reply (Feetech: one
        clean status packet per servo, in order; Dynamixel: one Fast Sync Read reply with
        each listed servo once, in order, packet CRC right); None otherwise (the SDK's
        parser takes over)."""
        return _replies(self.read_template(0, size, ids).parse(buf), ids)


class FeetechPackets(_SyncReads):
    """Sync Write / Sync Read packets of the Feetech SCS/STS protocol, on bytes values.

    Layout (Feetech memory-table documentation)::

        FF FF FE LEN 83 ADDR SIZE (ID DATA...)... CHK     Sync Write
        FF FF FE LEN 82 ADDR SIZE ID... CHK               Sync Read
        FF FF ID LEN ERR DATA... CHK                      each servo's reply
    """

    protocol = "feetech"

    @staticmethod
    def sync_write(address: int, size: int, data: Mapping[int, bytes]) -> bytes:
        """The Sync Write packet of ``{id: size data bytes}``."""
        template = SyncWriteTemplate("feetech", address, size, list(data), code=f"{size}s")
        return template.packet(list(data.values()))

    def sync_read(self, address: int, size: int, ids: Sequence[int]) -> bytes:
        """The Sync Read request (the same packet at every tick: made once)."""
        return self.read_template(address, size, ids).request

    @staticmethod
    def reply_size(size: int, n: int) -> int:
        """Bytes of the ``n`` replies to a Sync Read of ``size`` bytes."""
        return n * (6 + size)


class DynamixelPackets(_SyncReads):
    """Sync Write / Fast Sync Read packets of Dynamixel Protocol 2.0, on bytes values.

    Layout (ROBOTIS e-manual, Protocol 2.0)::

        FF FF FD 00 FE LEN_L LEN_H 83 ADDR_L ADDR_H SIZE_L SIZE_H (ID DATA...)... CRC_L CRC_H
        FF FF FD 00 FE LEN_L LEN_H 8A ADDR_L ADDR_H SIZE_L SIZE_H ID... CRC_L CRC_H
        FF FF FD 00 FE LEN_L LEN_H 55 (ERR ID DATA CRC)... : one Fast Sync Read reply

    Instruction packets are byte-stuffed (an ``FD`` after each ``FF FF FD`` of the
    payload), as the protocol requires; the SDK's ``txPacket`` discards its own
    stuffing, so its packets differ from these only where stuffing was due.
    """

    protocol = "dynamixel"

    def __init__(self) -> None:
        super().__init__()
        self._requests: _Cache[bytes] = _Cache()
        self._writes: _Cache[SyncWriteTemplate] = _Cache()

    def sync_write(self, address: int, size: int, data: Mapping[int, bytes]) -> bytes:
        """The Sync Write packet of ``{id: size data bytes}``."""
        template = self._writes.get(
            (address, size, *data),
            lambda: SyncWriteTemplate(self.protocol, address, size, list(data), code=f"{size}s"),
        )
        return template.packet(list(data.values()))

    def sync_read(self, address: int, size: int, ids: Sequence[int], *, fast: bool) -> bytes:
        """The (Fast) Sync Read request (the same packet at every tick: made once)."""
        if fast:
            return self.read_template(address, size, ids).request
        return self._requests.get(
            (address, size, *ids), lambda: _plain_sync_read(address, size, ids)
        )

    @staticmethod
    def reply_size(size: int, n: int) -> int:
        """Bytes of the one Fast Sync Read reply for ``n`` servos of ``size`` bytes."""
        return 8 + n * (size + 4)


def _replies(parsed: Parsed | None, ids: Sequence[int]) -> Replies | None:
    """``{id: (data, error)}`` of a parse on bytes values."""
    if parsed is None:
        return None
    errors, values = parsed
    return {sid: (values[k], errors[k]) for k, sid in enumerate(ids)}


def _plain_sync_read(address: int, size: int, ids: Sequence[int]) -> bytes:
    """The Protocol 2.0 (plain) Sync Read request of ``ids``."""
    params = _word(address) + _word(size) + bytes(ids)
    return dxl_codec.encode(dxl_codec.BROADCAST_ID, dxl_codec.INST_SYNC_READ, params)


def _word(value: int) -> bytes:
    """Two bytes, little-endian."""
    return bytes((value & 0xFF, (value >> 8) & 0xFF))
