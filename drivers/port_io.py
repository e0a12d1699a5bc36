"""Raw POSIX I/O for the vendor SDKs' port handlers.

:class:`WireTimedPortMixin` is mixed into a subclass of each SDK's own
``PortHandler``: the SDK keeps calling the methods it defines, and they time,
wait for, read and write the serial port with one system call each. The bus's
own control-loop transaction (:meth:`WireTimedPortMixin.exchange`) runs on the
same descriptor without the SDK: ``tcflush``, ``write``, ``select``, ``read``.
"""

from __future__ import annotations

import os
import select
import termios
import time
from typing import Any

import serial


class WireTimedPortMixin:
    """Port-handler behaviour shared by both SDKs' ``PortHandler`` subclasses.

    The SDKs call these methods of their own port handler (extension points, the
    SDK code itself is unchanged):

    * ``setPacketTimeout(n)``: the reply's wire time plus ``slack_ms`` [ms]
      computed by the bus, instead of the fixed ``2 x 16 + 2`` ms (``None``
      keeps the SDK's).
    * ``readPort(n)``: when nothing is buffered, wait for input with ``select``
      (at most until the packet deadline, 1 ms at a time) instead of returning
      at once, so the SDK's receive loop does not spin a CPU core at 100 %.
      On POSIX it reads the descriptor pyserial opened (non-blocking) directly:
      one ``read`` of all that has arrived, kept for the SDK's next calls, where
      ``Serial.read`` costs a ``select`` and two timer objects per call, and the
      SDKs call it two or three times per status packet. Errors keep pyserial's
      meaning: a port that is readable but returns no bytes is gone
      (``SerialException``).
    * ``writePort(packet)``: one ``write`` on that descriptor; pyserial's
      ``Serial.write`` adds a ``select`` per call to wait for writability.
    * ``clearPort()``: drop unread *input* before each instruction packet.
      Both SDKs' ``clearPort`` only drains output (``tcdrain``), so a reply
      that arrived after its timeout would be taken as the answer to the next
      request. Draining output first is not needed: the next packet queues
      behind it.
    * ``getCurrentTime()`` / ``isPacketTimeout()``: the SDKs' deadline rule on the
      monotonic clock (theirs read the wall clock, which can step).

    The bus's own Sync Read (:mod:`~robot_ik.drivers.sync_packets`) goes through
    :meth:`exchange` (or, on a port without a POSIX descriptor, :meth:`read_reply`)
    and hands what it cannot parse back with :meth:`unread`.
    """

    slack_ms: float | None = None
    margin_ms: float = 0.0  # the part of slack_ms that is margin, not wire time
    #: Expected wire time [ms] of the exchange armed last (None: none armed).
    expected_ms: float | None = None
    block_reads: bool = True
    #: How long before the replies' wire time is over :meth:`read_reply` wakes [ms]
    #: (a sleep can overrun by the kernel's timer slack, 50 us by default).
    wake_early_ms: float = 0.2
    #: When the packets this port wrote have left the wire [monotonic s].
    wire_free: float = 0.0
    #: When the last byte of the replies awaited by :meth:`exchange` is due [monotonic s].
    reply_due: float = 0.0
    #: When the exchange armed last gives up waiting [monotonic s].
    reply_deadline: float = 0.0
    #: When :meth:`exchange` last returned what came [monotonic s].
    reply_at: float = 0.0
    #: Whether unread input may be waiting: False only after an exchange read exactly
    #: the reply size and nothing touched the port since (:meth:`exchange` then
    #: skips its ``tcflush``).
    stray_input: bool = True
    _pending: bytearray | None = None  # bytes read from the port, not yet asked for
    #: The terminal's ``VMIN`` now (pyserial opens it with 0; :meth:`set_min_read`).
    min_read: int = 0
    ser: Any
    packet_start_time: float
    packet_timeout: float
    tx_time_per_byte: float

    def setPacketTimeout(self, packet_length: int) -> None:
        if self.slack_ms is None:
            super().setPacketTimeout(packet_length)  # type: ignore[misc]
            return
        self.packet_start_time = time.monotonic() * 1000.0
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.slack_ms
        self.expected_ms = self.packet_timeout - self.margin_ms

    def getCurrentTime(self) -> float:
        """A monotonic clock [ms] (the SDKs' is the wall clock, which can step)."""
        return time.monotonic() * 1000.0

    def isPacketTimeout(self) -> bool:
        """The SDKs' rule (past the deadline: clear it, say so) on the monotonic clock."""
        if time.monotonic() * 1000.0 - self.packet_start_time > self.packet_timeout:
            self.packet_timeout = 0
            return True
        return False

    def lateness_ms(self) -> float | None:
        """How late [ms] the exchange armed last ends now, past its wire time."""
        if self.expected_ms is None:
            return None
        return time.monotonic() * 1000.0 - self.packet_start_time - self.expected_ms

    def clearPort(self) -> None:
        self.ser.reset_input_buffer()
        if self._pending:
            self._pending.clear()
        self.stray_input = True  # the SDK's transaction can leave a late reply
        self.set_min_read(0)  # the SDK's reads wait for any byte

    def set_min_read(self, count: int) -> None:
        """Set the terminal's ``VMIN`` to ``count`` (at most 255), if it is not that now.

        On Linux's terminal line discipline, ``select`` reports a descriptor with
        ``VMIN = n`` and ``VTIME = 0`` readable only once ``n`` bytes are in (a read
        still returns what is there at once, the descriptor being non-blocking): a
        wait for a chain's replies then wakes the process once, when the last one is
        in, not once per reply. Where ``select`` ignores ``VMIN`` it wakes earlier,
        which costs wake-ups, not correctness.
        """
        count = min(255, count)
        fd = self.descriptor()
        if count == self.min_read or fd is None:
            return
        attrs = termios.tcgetattr(fd)
        attrs[6][termios.VMIN], attrs[6][termios.VTIME] = count, 0
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        self.min_read = count

    def exchange(
        self, request: bytes, reply_size: int, *, reply_ms: float, margin_ms: float
    ) -> bytes | bytearray | None:
        """Send ``request`` and collect up to ``reply_size`` bytes, on the descriptor
        itself: unread input dropped (``tcflush``), one ``write``, then ``select``
        (with ``VMIN`` at the reply size, see :meth:`set_min_read`) and ``read``
        until the bytes are in or the deadline passes.

        ``request`` may be several packets, written at once (a Sync Write, which has
        no reply, before the Sync Read). The ``tcflush`` is skipped while
        :attr:`stray_input` is False: the exchange before this one read exactly
        its reply, no sooner than the wire allows, and the bus parsed it clean,
        so nothing is waiting (a stray byte that came since would spoil this
        reply, which then goes to the SDK's parser and is retried, as noise on
        the wire would). A reply in before half its wire time was already
        waiting when the request went out: the answer to an earlier request
        that came after its timeout. It is taken, as it would have been after a
        flush just before it came, and the next exchange flushes, so a late
        reply never shifts the replies after it.

        The wire is half duplex: the request goes out when the packets written before
        it have left (:attr:`wire_free`), the replies take ``reply_ms`` [ms] after it
        (return delays and their bytes); :attr:`reply_due` is when the last byte is
        due and the deadline is ``margin_ms`` [ms] later (also the SDK's packet
        timeout, for the SDK's parser if the bytes go back to it, :meth:`unread`).
        The wait is on the descriptor, not a timer: it ends when the last byte is in
        (a sleep through the replies' wire time overran by 100-150 us on a loaded
        host, and cost as much CPU as the wake-ups it saved).

        Returns:
            The bytes that came (fewer at a timeout or when the request could not
            all be written, more when something extra came with them), or None if
            the port has no POSIX descriptor (the caller takes the SDK's path).

        Raises:
            serial.SerialException: the port is gone (readable without data).
            OSError: the descriptor failed (a vanished device).
        """
        fd = self.descriptor()
        if fd is None:
            return None
        self.prepare_exchange(reply_size)
        start = time.monotonic()
        try:
            sent = os.write(fd, request)  # all of it, unless the output buffer is full
        except BlockingIOError:
            sent = 0
        self.wire_free = max(start, self.wire_free) + len(request) * self.tx_time_per_byte / 1000
        self.request_sent(start, self.wire_free + reply_ms / 1000.0, margin_ms=margin_ms)
        return self.finish_exchange(fd, request, sent, reply_size, reply_ms=reply_ms)

    def prepare_exchange(self, reply_size: int) -> None:
        """Before the request of an exchange awaiting ``reply_size`` bytes: bytes held
        for the SDK dropped, unread input too while :attr:`stray_input`, ``VMIN`` at the
        reply size; :attr:`stray_input` then stays True until the exchange has read
        exactly its reply."""
        if self._pending:
            self._pending.clear()
        fd = self.descriptor()
        if self.stray_input and fd is not None:
            termios.tcflush(fd, termios.TCIFLUSH)
        self.stray_input = True
        if self.min_read != min(255, reply_size):
            self.set_min_read(reply_size)

    def request_sent(self, start: float, due: float, *, margin_ms: float) -> None:
        """The request of an exchange went out at ``start`` [monotonic s], its replies'
        last byte is due at ``due`` [monotonic s], the deadline ``margin_ms`` [ms] later
        (also the SDK's packet timeout, should its parser get the bytes)."""
        self.reply_due, self.reply_deadline = due, due + margin_ms / 1000.0
        self.packet_start_time = start * 1000.0
        self.packet_timeout = (due - start) * 1000.0 + margin_ms

    def finish_exchange(
        self,
        fd: int,
        request: bytes,
        sent: int,
        reply_size: int,
        *,
        reply_ms: float,
        data: bytes | None = None,
        read_at: float | None = None,
    ) -> bytes | bytearray:
        """The rest of :meth:`exchange` after ``sent`` bytes of ``request`` were written
        (:meth:`request_sent` called): the rest written, then the wait and the reads.
        ``data``: what a read already gave (at ``read_at`` [monotonic s]); None: wait
        for it first. The compiled tick (:mod:`~robot_ik.drivers.tick_kernel`) hands
        over here, so every failing system call is re-issued in Python, which raises
        its typed error."""
        if sent != len(request):
            sent = max(0, sent)
            sent += self._write_fd(fd, request[sent:])
            if sent != len(request):
                return b""  # a request cut short gets no reply
        deadline = self.reply_deadline
        if data is None:
            if not select.select((fd,), (), (), max(0.0, deadline - time.monotonic()))[0]:
                return b""
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                data = b""
            read_at = None
        if len(data) >= reply_size:  # the good path: one wake-up, one read
            # A reply complete before half its wire time was waiting before the
            # request (a late answer to an earlier one): flush before the next.
            self.reply_at = now = time.monotonic() if read_at is None else read_at
            early = now < self.reply_due - reply_ms / 2000.0
            self.stray_input = early or len(data) != reply_size
            return data
        if not data:  # readable, yet nothing there
            data = self._read_ready(fd)  # raises if the port is gone
        rest = self._read_rest(fd, bytearray(data), reply_size, deadline)
        self.reply_at = time.monotonic()
        return rest

    def _read_rest(self, fd: int, buf: bytearray, size: int, deadline: float) -> bytearray:
        """``buf`` completed to ``size`` bytes from ``fd`` until ``deadline`` [monotonic s]."""
        while len(buf) < size:
            self.set_min_read(size - len(buf))  # where select did not wait for them all
            left = deadline - time.monotonic()
            if left <= 0 or not select.select((fd,), (), (), left)[0]:
                break
            buf += self._read_ready(fd)
        return buf

    def _read_ready(self, fd: int) -> bytes:
        """What has arrived on ``fd``, which ``select`` reported readable."""
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return b""
        if not data:
            raise serial.SerialException(
                f"{self.ser.port}: readable but returned no data (device disconnected?)"
            )
        return data

    def descriptor(self) -> int | None:
        """The descriptor pyserial opened (None: not open, or not a POSIX port; pyserial
        sets ``fd`` to None when it closes the port)."""
        fd = getattr(self.ser, "fd", None)
        return fd if type(fd) is int else None

    def writePort(self, packet: Any) -> int:
        now = time.monotonic()
        self.wire_free = max(now, self.wire_free) + len(packet) * self.tx_time_per_byte / 1000.0
        fd = self.descriptor()
        if fd is None:
            return int(self.ser.write(packet))
        data = packet if isinstance(packet, bytes) else bytes(packet)
        try:
            done = os.write(fd, data)  # all of it, unless the output buffer is full
        except BlockingIOError:
            done = 0
        return done if done == len(data) else done + self._write_fd(fd, data[done:])

    @staticmethod
    def _write_fd(fd: int, packet: bytes) -> int:
        """Write ``packet`` on ``fd`` while the output buffer is full: the bytes written
        (fewer if the port stays full for a second; the SDK reports a short write)."""
        data, done = memoryview(packet), 0
        while done < len(data):
            try:
                done += os.write(fd, data[done:])
            except BlockingIOError:
                if not select.select([], [fd], [], 1.0)[1]:
                    break
        return done

    def readPort(self, length: int) -> bytes:
        fd = self.descriptor()
        if fd is None:
            return self._read_serial(length)
        if self._pending is None:
            self._pending = bytearray()
        pending = self._pending
        if not pending:  # one read takes all that has arrived (the SDKs ask 2-3 times a packet)
            pending += self._read_fd(fd)
        out = bytes(pending[:length])
        del pending[:length]
        return out

    def read_reply(self, size: int) -> bytearray:
        """Up to ``size`` bytes: what arrives until there are ``size`` or the packet
        deadline passes (bytes beyond ``size`` stay for the next read).

        Until the wire time of ``size`` bytes since the request (less
        :attr:`wake_early_ms`) they cannot all be there: the port sleeps through
        it, so the replies of a chain cost one or two wake-ups, not one each.
        """
        now = time.monotonic() * 1000.0
        left_ms = self.tx_time_per_byte * size - self.wake_early_ms - (now - self.packet_start_time)
        if left_ms > 0:
            time.sleep(left_ms / 1000)
        if self._pending is None:
            self._pending = bytearray()
        pending, fd = self._pending, self.descriptor()
        while len(pending) < size:
            pending += self._read_fd(fd) if fd is not None else self._read_serial(size)
            if len(pending) < size and self.isPacketTimeout():
                break
        out = pending[:size]
        del pending[:size]
        return out

    def unread(self, data: bytes | bytearray) -> None:
        """Put ``data`` back in front of the unread input (for the SDK's parser)."""
        if self._pending is None:
            self._pending = bytearray()
        self._pending[:0] = data
        self.stray_input = True
        self.set_min_read(0)  # the SDK's reads wait for any byte

    def _read_fd(self, fd: int) -> bytes:
        """What has arrived on ``fd``, waiting for it until the packet deadline."""
        try:
            data = os.read(fd, 4096)  # pyserial sets VMIN=0: b"" when nothing is buffered
        except BlockingIOError:
            data = b""
        if data or not self.block_reads:
            return data
        remaining_ms = self.packet_timeout - (time.monotonic() * 1000.0 - self.packet_start_time)
        if remaining_ms <= 0 or not select.select([fd], [], [], min(remaining_ms, 1.0) / 1000)[0]:
            return b""
        return self._read_ready(fd)

    def _read_serial(self, length: int) -> bytes:
        """Through pyserial (ports without a POSIX descriptor)."""
        data: bytes = self.ser.read(length)
        if data or not self.block_reads or not hasattr(self.ser, "fileno"):
            return data
        remaining_ms = self.packet_timeout - (time.monotonic() * 1000.0 - self.packet_start_time)
        if remaining_ms > 0:
            select.select([self.ser.fileno()], [], [], min(remaining_ms, 1.0) / 1000)
            data = self.ser.read(length)
        return data
