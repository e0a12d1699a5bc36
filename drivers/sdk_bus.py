"""The part of a bus that runs on a vendor SDK: its port handler and packet handler,
and the control loop's fast path beside them (the bus's own Sync Read / Sync Write
packets, :mod:`~robot_ik.drivers.sync_packets`, on the port's descriptor)."""

from __future__ import annotations

import termios
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, ClassVar

import numpy as np

from robot_ik.drivers.bus import Plan, ServoBus
from robot_ik.drivers.calibration import TickScale
from robot_ik.drivers.control_tick import (
    I_EXTRA,
    I_NREAD,
    I_SAMPLES,
    I_SENT,
    S_NOTE,
    S_OK,
    S_REFUSED,
    S_SHORT,
    S_STUFFING,
    S_UNCLEAN,
    S_WRITE_FAILED,
    T_BYTE,
    T_DUE,
    T_MARGIN,
    T_REPLY,
    T_REPLY_AT,
    T_SAMPLES,
    T_START,
    T_WIRE_FREE,
    TickPlan,
)
from robot_ik.drivers.errors import BusError
from robot_ik.drivers.sync_packets import (
    Replies,
    SyncReadTemplate,
    SyncTemplates,
    SyncWriteTemplate,
)
from robot_ik.drivers.tables import Register
from robot_ik.errors import InputError


class SdkPortBus(ServoBus):
    """The part of a vendor-SDK bus that opens and closes the SDK's port handler.

    Subclasses name their SDK's port-handler subclass (one with
    :class:`WireTimedPortMixin`) and the baud rates the SDK accepts.
    """

    port_handler: ClassVar[type]
    sdk: ClassVar[Any]  # the SDK module: its COMM_* result codes
    sdk_name: ClassVar[str]
    valid_baudrates: ClassVar[tuple[int, ...]]
    _port: Any = None
    _ph: Any = None  # the SDK's packet handler, made by the subclass
    _packets: Any = None  # the control loop's packets (sync_packets), made by the subclass

    def _sdk_open(self) -> None:
        port = self.port_handler(self.port)
        if port.getCFlagBaud(self.baudrate) <= 0:
            raise InputError(
                f"baud rate {self.baudrate} not supported by {self.sdk_name}; "
                f"rates: {', '.join(map(str, self.valid_baudrates))}"
            )
        port.setBaudRate(self.baudrate)  # opens the serial port
        self._port = port

    def _sdk_close(self) -> None:
        if self._port is not None:
            self._port.stray_input = True  # no tick takes its steady case on it again
            if self._port.is_open:
                self._port.closePort()

    @property
    def _p(self) -> Any:
        if self._port is None:
            raise BusError(f"bus on {self.port} is not open")
        return self._port

    def _sdk_set_slack(self, slack_ms: float | None, margin_ms: float = 0.0) -> None:
        port = self._port  # open: inside a transaction
        port.slack_ms, port.margin_ms, port.expected_ms = slack_ms, margin_ms, None

    def _sdk_reply_lateness(self) -> float | None:
        port = self._port  # open: inside a transaction
        late = port.lateness_ms()
        port.expected_ms = None  # one sample per exchange
        return None if late is None else late / 1000

    def _sdk_forget_reply(self) -> None:
        self._port.expected_ms = None

    def _read_replies(self, ids: Iterable[int], size: int) -> tuple[Replies, int]:
        """One status packet per servo, through the packet handler's own ``readRx``
        (``GroupSyncRead`` would drop the status error bytes)."""
        out: Replies = {}
        for sid in ids:
            data, result, error = self._ph.readRx(self._p, sid, size)
            if result != self.sdk.COMM_SUCCESS:
                return out, result
            out[sid] = (bytes(data), error)
        return out, self.sdk.COMM_SUCCESS

    def _sdk_sync_write(self, address: int, size: int, data: dict[int, bytes]) -> int:
        return self._send(self._packets.sync_write(address, size, data), replies=False)

    def _send(self, packet: bytes, *, replies: bool = True) -> int:
        """Write one instruction packet built here, as the SDK's ``txPacket`` does: unread
        input dropped first (unless no reply will be read: the next request drops it),
        a short write is ``COMM_TX_FAIL``. A reply that came after its timeout can
        come at any time later, even after the retry has been answered: the input is
        dropped before every request that awaits replies."""
        port = self._port  # open: inside a transaction
        if replies:
            port.clearPort()
        if port.writePort(packet) != len(packet):
            return int(self.sdk.COMM_TX_FAIL)
        return int(self.sdk.COMM_SUCCESS)

    def _receive_sync(
        self,
        ids: list[int],
        size: int,
        fallback: Callable[[], tuple[Replies, int]],
    ) -> tuple[Replies, int]:
        """The replies to a Sync Read sent with :meth:`_send`: parsed here when they are
        exactly a healthy chain's, else by the SDK (``fallback``) from the same bytes."""
        port = self._port  # open: inside a transaction
        reply = self._packets.reply_size(size, len(ids))
        port.setPacketTimeout(reply)
        buf = port.read_reply(reply)
        out = self._packets.parse_replies(buf, ids, size)
        if out is not None:
            return out, int(self.sdk.COMM_SUCCESS)
        port.unread(buf)
        return fallback()

    # -- the control loop's fast path ----------------------------------------
    def _fast_templates(self, register: Register, ids: list[int]) -> SyncTemplates:
        """The Sync Read and (for a writable register) Sync Write of ``register`` on
        ``ids``, values packed and unpacked with the register's own struct code."""
        args = (self.protocol, register.address, register.size, ids)
        code = register.wire_code
        writer = SyncWriteTemplate(*args, code=code) if register.access == "RW" else None
        return SyncTemplates(SyncReadTemplate(*args, code=code), writer)

    def _fast_read_wanted(self, ids: list[int]) -> bool:
        """Whether the chain is read with the template's Sync Read now."""
        return True

    def _fast_read_answered(self, ids: list[int], ok: bool) -> None:
        """What one fast-path Sync Read told about the chain (``ok``: it answered)."""

    def _fallback_replies(self, plan: Plan) -> tuple[Replies, int]:
        """The replies of a fast-path Sync Read through the SDK's own parser, from the
        bytes handed back to the port (:meth:`WireTimedPortMixin.unread`)."""
        raise NotImplementedError

    def _fast_sync_read(self, plan: Plan, *, retry: bool = False) -> dict[int, int] | None:
        """One Sync Read through :meth:`WireTimedPortMixin.exchange`: parsed with the
        template's ``Struct`` when the replies are a healthy chain's, else by the SDK
        from the same bytes. The reply timer gets the first try's lateness."""
        return self._fast_exchange(plan, b"", retry=retry)

    def _fast_write_read(
        self, wplan: Plan, wire: list[int], rplan: Plan, *, retry: bool = False
    ) -> dict[int, int] | None:
        """The Sync Write of ``wire`` from its template and the Sync Read of ``rplan``,
        written at once, in one :meth:`WireTimedPortMixin.exchange`."""
        writer: SyncWriteTemplate | None = wplan.fast.write
        if writer is None:
            return None
        return self._fast_exchange(rplan, writer.packet(wire), retry=retry)

    def _fast_exchange(self, plan: Plan, before: bytes, *, retry: bool) -> dict[int, int] | None:
        """One exchange of the Sync Read of ``plan``, the packet ``before`` (no reply)
        written in front of it; as :meth:`_fast_sync_read`. The first try counts
        itself as a transaction; a ``retry`` (inside :meth:`_transact`) does not."""
        port, ids, margin = self._port, plan.ids, self.margin
        if margin is None or not self._fast_read_wanted(ids):
            return None
        reader: SyncReadTemplate = plan.fast.read
        reply_ms = reader.reply_size * 10_000.0 / self.baudrate + len(ids) * self.return_delay * 1e3
        self._stats["transactions"] += not retry
        buf = port.exchange(
            before + reader.request if before else reader.request,
            reader.reply_size,
            reply_ms=reply_ms,
            margin_ms=margin * 1000,
        )
        if buf is None:  # no POSIX descriptor: the SDK's path makes this try
            self._stats["transactions"] -= not retry
            return None
        return self._fast_outcome(plan, buf, retry=retry)

    def _fast_outcome(self, plan: Plan, buf: bytes | bytearray, *, retry: bool) -> dict[int, int]:
        """The values of the Sync Read of ``plan`` from the bytes ``buf`` an exchange
        returned (the template's parse, else the SDK's parser); the first try's reply
        gives the reply timer its sample."""
        port, ids = self._port, plan.ids
        parsed = plan.fast.read.parse(buf)
        if parsed is None:
            out = self._unclean_replies(plan, buf)
            port.reply_at = time.monotonic()
        else:
            errors, raw = parsed
            self._fast_read_answered(ids, True)
            if any(errors):  # never dropped: the bus's status check names each
                for sid, error in zip(ids, errors, strict=True):
                    if error:
                        self._check_status(sid, error, plan.read_what)
            out = dict(zip(ids, plan.register.from_wire(raw), strict=True))
        if not retry:  # Karn's rule: a retry's reply may be the previous try's
            self.reply_timer.observe(port.reply_at - port.reply_due)
        return out

    def _unclean_replies(self, plan: Plan, buf: bytes | bytearray) -> dict[int, int]:
        """The values of replies ``buf`` that are not a healthy chain's, through the
        SDK's parser (silence: a timeout); raises the failure."""
        self._port.unread(buf)
        if buf:
            data, result = self._fallback_replies(plan)
        else:  # silence until the deadline: no packet for the SDK's parser either
            data, result = {}, int(self.sdk.COMM_RX_TIMEOUT)
        self._fast_read_answered(plan.ids, result == self.sdk.COMM_SUCCESS)
        return self._sync_read_values(plan, data, result, plan.read_what)

    # -- the control loop's tick as one compiled call (tick_kernel) -------------
    def tick_plan(
        self,
        write_register: str,
        read_register: str,
        ids: Iterable[int],
        *,
        scale: TickScale | None = None,
    ) -> TickPlan | None:
        wplan, rplan = self._loop_write_plan(write_register, ids), self.plan(read_register, ids)
        reg = wplan.register
        templates = (wplan.fast.write, rplan.fast.read)
        return TickPlan(
            self.protocol, reg, rplan.register, rplan.ids, templates=templates, scale=scale,
            epoch=self.plan_epoch,
        )  # fmt: skip

    def try_tick(self, tick: TickPlan, goals: Sequence[float] | np.ndarray) -> np.ndarray | None:
        port = self._port  # the steady case first: the fewest bytecodes after the wait
        if (
            tick.port is not port
            or port is None
            or port.stray_input
            or port.min_read != tick.min_read
            or tick.epoch != self._plan_epoch
            or self.timeout_margin != "auto"
            or len(goals) != tick.n
        ):
            return self._tick_set_up(tick, goals)
        times = tick.times
        times[T_WIRE_FREE], times[T_MARGIN] = port.wire_free, self.reply_timer.margin
        tick.goals[:] = goals
        status = tick.kernel(tick.fd, *tick.args)
        if status != S_OK:
            return self._tick_noted(tick, status)
        self._stats["transactions"] += 1
        return tick.out.copy()

    def _tick_set_up(
        self, tick: TickPlan, goals: Sequence[float] | np.ndarray
    ) -> np.ndarray | None:
        """:meth:`try_tick` when its steady case does not hold (the first tick on a port,
        any other transaction since, a fixed margin): every check, the port prepared
        (input dropped, ``VMIN``), the tick run, and, when it went clean, the plan bound
        to the port for the steady case."""
        port, margin = self._port, self.margin
        tick.port = None
        if tick.epoch != self._plan_epoch or margin is None or len(goals) != tick.n:
            return None
        fd = (
            port.descriptor()
            if port is not None and self._open and not self._needs_reopen
            else None
        )
        if fd is None or not self._fast_read_wanted(tick.ids):
            return None
        try:
            port.prepare_exchange(tick.reply_size)
        except (OSError, termios.error):  # nothing sent: the Python path meets it, retried
            return None
        times = tick.times
        times[T_WIRE_FREE], times[T_MARGIN] = port.wire_free, margin
        times[T_BYTE], times[T_REPLY] = port.tx_time_per_byte / 1000, self._reply_s(tick)
        tick.goals[:] = goals
        tick.fd = fd
        status = tick.kernel(fd, *tick.args)
        if status in (S_OK, S_NOTE):
            port.stray_input = False  # read exactly its reply (S_NOTE says if not)
            self._fast_read_answered(tick.ids, True)
            if self.timeout_margin == "auto" and self._fast_read_settled(tick.ids):
                tick.port = port
        if status != S_OK:
            return self._tick_noted(tick, status)
        self._stats["transactions"] += 1
        return tick.out.copy()

    def _fast_read_settled(self, ids: list[int]) -> bool:
        """Whether a clean fast-path Sync Read of ``ids`` needs no bookkeeping after it
        (:meth:`_fast_read_answered` does nothing), so ticks may skip it."""
        return True

    def _tick_noted(self, tick: TickPlan, status: int) -> np.ndarray | None:
        """A tick the kernel ended with anything but ``S_OK``: its reply-timer samples
        taken, in order (:data:`~robot_ik.drivers.control_tick.S_NOTE`: then the
        positions), or the tick handed over to the Python path."""
        ints, times, port = tick.ints, tick.times, self._port
        observe = self.reply_timer.observe
        for late in times[T_SAMPLES : T_SAMPLES + ints[I_SAMPLES]].tolist():
            observe(late)
        ints[I_SAMPLES] = 0
        if status == S_NOTE:
            self._stats["transactions"] += 1
            if ints[I_EXTRA]:  # early or long: unread input may wait; the next one flushes
                port.stray_input = True
            return tick.out.copy()
        tick.port = None
        port.wire_free = times[T_WIRE_FREE]
        return self._tick_handed_over(tick, status, tick.fd, times[T_MARGIN])

    def _reply_s(self, tick: TickPlan) -> float:
        """The wire time [s] of ``tick``'s replies and the servos' return delays."""
        return tick.reply_size * 10.0 / self.baudrate + len(tick.ids) * self.return_delay

    def _tick_handed_over(
        self, tick: TickPlan, status: int, fd: int, margin: float
    ) -> np.ndarray | None:
        """The tick the kernel stopped with ``status``, on the Python path: from the
        start if nothing was sent, else from where the kernel stopped (the failing
        system call re-issued in Python, the bytes read handed on), retried as any."""
        if status in (S_REFUSED, S_STUFFING):
            return None  # nothing sent: the caller's Python path refuses or stuffs
        port, times, ints = self._port, tick.times, tick.ints
        self._stats["transactions"] += 1
        port.request_sent(times[T_START], times[T_DUE], margin_ms=margin * 1000)
        sent = 0 if status == S_WRITE_FAILED else int(ints[I_SENT])
        got = status in (S_SHORT, S_UNCLEAN)
        data = tick.reply[: ints[I_NREAD]].tobytes() if got else None
        request, goals = tick.request(), tick.ticks.tolist()
        wplan, rplan = self.plan(tick.write.name, tick.ids), self.plan(tick.read.name, tick.ids)

        def first_try() -> dict[int, int]:
            buf = port.finish_exchange(
                fd, request, sent, tick.reply_size, reply_ms=times[T_REPLY] * 1000,
                data=data, read_at=times[T_REPLY_AT] if got else None,
            )  # fmt: skip
            return self._fast_outcome(rplan, buf, retry=False)

        wire = wplan.register.to_wire(goals)
        out = self._write_read_plans(wplan, goals, wire, rplan, first_try=first_try)
        present = [out[sid] for sid in tick.ids]
        if tick.scale is None:
            return np.array(present, dtype=np.int64)
        return tick.scale.to_rad(present)

    def _fast_sync_write(self, plan: Plan, wire: list[int]) -> bool:
        """One Sync Write from the template: the values packed, one ``write``."""
        writer: SyncWriteTemplate | None = plan.fast.write
        if writer is None:
            return False
        packet = writer.packet(wire)
        self._stats["transactions"] += 1
        if self._port.writePort(packet) != len(packet):
            raise self._fail(int(self.sdk.COMM_TX_FAIL), f"sync write {plan.label}")
        return True

    def _result_kind(self, result: int) -> str:
        if result == self.sdk.COMM_SUCCESS:
            return "ok"
        return {
            self.sdk.COMM_SUCCESS: "ok",
            self.sdk.COMM_RX_TIMEOUT: "timeout",
            self.sdk.COMM_RX_CORRUPT: "corrupt",
        }.get(result, "other")

    def _result_text(self, result: int) -> str:
        return str(self._ph.getTxRxResult(result))
