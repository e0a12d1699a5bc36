"""DynamixelBus: Protocol 2.0 servos through the ROBOTIS ``dynamixel_sdk``.

The SDK is used unmodified. Two of its traits are worked around through its
own extension points:

* Its packet timeout is the reply's wire time plus a fixed 34 ms. The port
  handler here is a subclass whose ``setPacketTimeout`` (the method the SDK
  calls with the expected reply length) adds the bus's computed slack instead.
* ``GroupSyncRead`` discards each reply's status error byte, so a hardware
  alert would go unseen. The bus calls the packet handler's own
  ``syncReadTx`` / ``readRx`` and checks every error byte. The control loop's
  Sync Write and Fast Sync Read packets are built and parsed by
  :mod:`~robot_ik.drivers.sync_packets` (a reply that is not a clean chain's
  goes on to the SDK's ``fastSyncReadRx``).

A third trait needs no workaround but is worth knowing: ``txPacket`` discards
the result of ``addStuffing``, so instruction packets whose data holds
``FF FF FD`` go out unstuffed (the emulator accepts both forms, collapsing
only a doubled ``FD`` as the SDK's own ``removeStuffing`` does).

Fast Sync Read (instruction 0x8A, one status packet for all servos) is used
when every servo's model supports it, unless ``fast_sync_read=False``, and
while the firmware answers it: a chain that answers plain Sync Read but, three
transactions in a row, not Fast Sync Read (firmware from before the
instruction) is read with Sync Read from then on.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any

import dynamixel_sdk as dxl

from robot_ik.drivers.bus import Plan
from robot_ik.drivers.errors import BusCorruptPacket, BusError, ServoHardwareError, ServoRejected
from robot_ik.drivers.port_io import WireTimedPortMixin
from robot_ik.drivers.sdk_bus import SdkPortBus
from robot_ik.drivers.sync_packets import DynamixelPackets, Replies
from robot_ik.drivers.tables import DXL_STATUS_ALERT

log = logging.getLogger(__name__)
VALID_BAUDRATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)


class WireTimedPortHandler(WireTimedPortMixin, dxl.PortHandler):
    """``dynamixel_sdk.PortHandler`` with wire-time timeouts, blocking reads and an
    input-clearing ``clearPort`` (the SDK's only drains output, so a late reply
    would be taken as the answer to the next request).

    See :class:`robot_ik.drivers.port_io.WireTimedPortMixin`.
    """


class DynamixelBus(SdkPortBus):
    """A Protocol 2.0 bus of Dynamixel X-series servos.

    Args:
        port: serial device path.
        baudrate: [bit/s].
        fast_sync_read: use Fast Sync Read (None: when every servo's model supports
            it and the chain answers it).
        **kwargs: see :class:`robot_ik.drivers.bus.ServoBus`.
    """

    protocol = "dynamixel"
    default_model = "XL430-W250"
    port_handler = WireTimedPortHandler
    sdk = dxl
    sdk_name = "dynamixel_sdk"
    valid_baudrates = VALID_BAUDRATES

    def __init__(self, port: str, *, fast_sync_read: bool | None = None, **kwargs: Any) -> None:
        super().__init__(port, **kwargs)
        self.fast_sync_read = fast_sync_read
        # Auto mode (fast_sync_read=None): id sets whose last Fast Sync Read failed,
        # their count of plain Sync Reads answering instead, and those given up on.
        self._fast_failed: set[frozenset[int]] = set()
        self._fast_strikes: dict[frozenset[int], int] = {}
        self._no_fast: set[frozenset[int]] = set()
        self._ph = dxl.PacketHandler(2.0)
        self._packets = DynamixelPackets()

    def _sdk_ping(self, sid: int) -> tuple[int, int, int]:
        return tuple(self._ph.ping(self._p, sid))

    def _sdk_read(self, sid: int, address: int, size: int) -> tuple[bytes, int, int]:
        data, result, error = self._ph.readTxRx(self._p, sid, address, size)
        return bytes(data), result, error

    def _sdk_write(self, sid: int, address: int, data: bytes) -> tuple[int, int]:
        result, error = self._ph.writeTxRx(self._p, sid, address, len(data), list(data))
        return result, error

    def _use_fast(self, ids: list[int]) -> bool:
        if self.fast_sync_read is not None:
            return self.fast_sync_read
        if self._no_fast or self._fast_failed:  # a set of ids only when there is one to find
            key = frozenset(ids)
            if key in self._no_fast or key in self._fast_failed:
                return False
        return all(self.model_of(i).fast_sync_read for i in ids)

    def _sdk_sync_read(self, address: int, size: int, ids: list[int]) -> tuple[Replies, int]:
        fast = self._use_fast(ids)
        out, result = self._sync_read(address, size, ids, fast)
        if self.fast_sync_read is None:
            self._learn_fast(frozenset(ids), fast, result == dxl.COMM_SUCCESS)
        return out, result

    def _fast_read_wanted(self, ids: list[int]) -> bool:
        return self._use_fast(ids)

    def _fast_read_answered(self, ids: list[int], ok: bool) -> None:
        if self.fast_sync_read is None and not (ok and not self._fast_strikes):
            self._learn_fast(frozenset(ids), True, ok)

    def _fast_read_settled(self, ids: list[int]) -> bool:
        return self.fast_sync_read is not None or not self._fast_strikes

    def _fallback_replies(self, plan: Plan) -> tuple[Replies, int]:
        return self._fast_replies(plan.register.size, plan.ids)

    def _learn_fast(self, key: frozenset[int], fast: bool, ok: bool) -> None:
        """Auto mode: does this chain answer Fast Sync Read? A failed Fast Sync Read is
        retried as a plain Sync Read; when that answers where Fast Sync Read did not,
        three transactions in a row, the chain's firmware is taken not to know it
        (the whole read times out then, e.g. XL330 before firmware v46)."""
        if fast:
            if ok:
                self._fast_strikes.pop(key, None)
            else:
                self._fast_failed.add(key)
            return
        if key not in self._fast_failed:
            return
        self._fast_failed.discard(key)
        if not ok:
            return  # both failed: a lost reply, not a missing instruction
        self._fast_strikes[key] = strikes = self._fast_strikes.get(key, 0) + 1
        if strikes >= 3:
            self._no_fast.add(key)
            log.warning(
                "servos %s answer Sync Read but not Fast Sync Read (older firmware?); "
                "using Sync Read for them",
                sorted(key),
            )

    def _sync_read(
        self, address: int, size: int, ids: list[int], fast: bool
    ) -> tuple[Replies, int]:
        if not fast:
            result = self._ph.syncReadTx(self._p, address, size, list(ids), len(ids), False)
            if result != dxl.COMM_SUCCESS:
                return {}, result
            return self._read_replies(ids, size)
        result = self._send(self._packets.sync_read(address, size, ids, fast=True))
        if result != dxl.COMM_SUCCESS:
            return {}, result
        return self._receive_sync(ids, size, lambda: self._fast_replies(size, ids))

    def _fast_replies(self, size: int, ids: list[int]) -> tuple[Replies, int]:
        """The one status packet of a Fast Sync Read, through the SDK's ``fastSyncReadRx``."""
        raw, result, _ = self._ph.fastSyncReadRx(self._p, dxl.BROADCAST_ID, (size + 4) * len(ids))
        if result != dxl.COMM_SUCCESS:
            return {}, result
        raw = bytes(raw)
        if len(raw) < (size + 4) * len(ids):
            # the SDK returns success and no data for a status packet of another ID
            # (a late plain Sync Read reply): a wrong packet, not an answer
            return {}, dxl.COMM_RX_CORRUPT
        out: Replies = {}
        for k in range(len(ids)):
            off = k * (size + 4)
            error, sid = raw[off], raw[off + 1]
            if sid not in ids or sid in out:
                return out, dxl.COMM_RX_CORRUPT
            out[sid] = (raw[off + 2 : off + 2 + size], error)
        return out, dxl.COMM_SUCCESS

    def _status_problem(self, sid: int, error: int, what: str) -> BusError | None:
        if error & DXL_STATUS_ALERT:
            reg = self.model_of(sid).register("Hardware_Error_Status")
            data, result, _ = self._sdk_read(sid, reg.address, reg.size)
            bits = reg.decode(data) if result == dxl.COMM_SUCCESS else 0
            return ServoHardwareError(sid, bits, protocol=self.protocol)
        if error & 0x7F:
            return ServoRejected(sid, error & 0x7F, what)
        return None

    def reboot(self, sid: int) -> None:
        """Reboot servo ``sid`` (clears a hardware error; torque comes back off)."""
        self._check_id(sid)
        what = f"reboot id {sid}"

        def go() -> None:
            self._arm_timeout(0, 1)
            result, error = self._ph.reboot(self._p, sid)
            if self._result_kind(result) != "ok":
                raise self._fail(result, what)
            self._check_status(sid, error & 0x7F, what)

        self._transact(what, go)
        self._torque_ids.discard(sid)

    def scan(self, ids: Iterable[int] | None = None) -> dict[int, int]:
        """As :meth:`ServoBus.scan`; without ``ids``, one broadcast ping (about 0.8 s)."""
        if ids is not None:
            return super().scan(ids)
        if not self._open:
            raise BusError(f"bus on {self.port} is not open; use 'with bus:' or bus.open()")
        found, result = self._ph.broadcastPing(self._p)
        if result not in (dxl.COMM_SUCCESS, dxl.COMM_RX_TIMEOUT):
            raise BusCorruptPacket(f"broadcast ping: {self._result_text(result)}")
        out = {sid: int(v[0]) for sid, v in sorted(found.items())}
        for sid, number in out.items():
            self._learn_model_number(sid, number)
        return out

    @staticmethod
    def request_size(n_params: int) -> int:
        """FF FF FD 00 ID LEN_L LEN_H INST params CRC_L CRC_H (no stuffing counted)."""
        return 10 + n_params

    @staticmethod
    def status_size(n_data: int) -> int:
        """FF FF FD 00 ID LEN_L LEN_H 55 ERR data CRC_L CRC_H."""
        return 11 + n_data
