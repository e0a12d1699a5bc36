"""FeetechBus: STS/SMS servos (STS3215) through Feetech's ``scservo_sdk``.

The SDK is used unmodified; its traits are handled here:

* Packet timeout: the port handler subclass adds the bus's computed slack to
  the reply's wire time instead of the SDK's fixed 34 ms.
* Stale data: the SDK's ``clearPort`` only flushes *output*, so a late reply
  stays in the input buffer and is taken as the answer to the next request;
  and ``GroupSyncRead.getData`` hands back the previous values of servos whose
  reply failed. The port handler subclass clears the input buffer before each
  request, and the bus reads the replies of the current request itself: the
  control loop's Sync Read / Sync Write packets are built and parsed by
  :mod:`~robot_ik.drivers.sync_packets` (anything but a clean chain's replies
  goes on to the packet handler's own ``readRx``).
* Endianness: the SDK keeps byte order in a module global (``SCS_SETEND``);
  every value is encoded and decoded here from the register table, and the
  global is set back to little-endian (STS) before a ping, whose model
  number the SDK decodes itself.
* ``ping`` sends PING and then a READ of the model number (two transactions).
"""

from __future__ import annotations

import logging
from typing import Any

import scservo_sdk as scs
from scservo_sdk import scservo_def

from robot_ik.drivers.bus import Plan
from robot_ik.drivers.errors import BusError, ServoHardwareError
from robot_ik.drivers.port_io import WireTimedPortMixin
from robot_ik.drivers.sdk_bus import SdkPortBus
from robot_ik.drivers.sync_packets import FeetechPackets, Replies

log = logging.getLogger(__name__)
VALID_BAUDRATES = (
    4800, 9600, 14400, 19200, 38400, 57600, 115200, 128000, 250000, 500000, 1_000_000,
)  # fmt: skip


class WireTimedPortHandler(WireTimedPortMixin, scs.PortHandler):
    """``scservo_sdk.PortHandler`` with wire-time timeouts, blocking reads and an
    input-clearing ``clearPort`` (the SDK's only flushes output, so a late reply
    would be taken as the answer to the next request).

    See :class:`robot_ik.drivers.port_io.WireTimedPortMixin`.
    """


class FeetechBus(SdkPortBus):
    """A bus of Feetech STS servos (SCS/STS protocol, little-endian, sign-magnitude)."""

    protocol = "feetech"
    default_model = "STS3215"
    port_handler = WireTimedPortHandler
    sdk = scs
    sdk_name = "scservo_sdk"
    valid_baudrates = VALID_BAUDRATES

    def __init__(self, port: str, **kwargs: Any) -> None:
        super().__init__(port, **kwargs)
        self._ph = scs.PacketHandler(0)  # 0: little-endian (STS); sets the SDK global
        self._packets = FeetechPackets()

    def _sdk_ping(self, sid: int) -> tuple[int, int, int]:
        if scservo_def.SCS_GETEND() != 0:
            log.warning("scservo_sdk byte order was set to big-endian elsewhere; resetting")
            scservo_def.SCS_SETEND(0)
        return tuple(self._ph.ping(self._p, sid))

    def _sdk_read(self, sid: int, address: int, size: int) -> tuple[bytes, int, int]:
        data, result, error = self._ph.readTxRx(self._p, sid, address, size)
        return bytes(data), result, error

    def _sdk_write(self, sid: int, address: int, data: bytes) -> tuple[int, int]:
        result, error = self._ph.writeTxRx(self._p, sid, address, len(data), list(data))
        return result, error

    def _sdk_sync_read(
        self, address: int, size: int, ids: list[int]
    ) -> tuple[dict[int, tuple[bytes, int]], int]:
        result = self._send(self._packets.sync_read(address, size, ids))
        if result != scs.COMM_SUCCESS:
            return {}, result
        return self._receive_sync(ids, size, lambda: self._read_replies(ids, size))

    def _fallback_replies(self, plan: Plan) -> tuple[Replies, int]:
        return self._read_replies(plan.ids, plan.register.size)

    def _status_problem(self, sid: int, error: int, what: str) -> BusError | None:
        if error:
            return ServoHardwareError(sid, error, protocol=self.protocol)
        return None

    @staticmethod
    def request_size(n_params: int) -> int:
        """FF FF ID LEN INST params CHK."""
        return 6 + n_params

    @staticmethod
    def status_size(n_data: int) -> int:
        """FF FF ID LEN ERR data CHK."""
        return 6 + n_data
