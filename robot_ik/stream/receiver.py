"""``UdpReceiver``: a background listener that keeps only the newest good frame.

(:class:`FrameReceiver` holds the thread and the counters; :class:`UdpReceiver` and
:class:`robot_ik.stream.vmc.VmcReceiver` only decode datagrams.)

A control loop running at its own fixed rate calls :meth:`UdpReceiver.latest`,
which never blocks: it returns the newest accepted frame. Everything else is
counted in a :class:`ReceiverStats` snapshot: frames superseded before anyone
read them (``stale``) and every dropped datagram by reason (malformed, oversized,
replayed, unauthenticated, forged). A bad datagram never raises out of the
thread and never replaces the newest good frame.

Security: the listener binds 127.0.0.1 by default; a non-loopback
address needs ``allow_remote=True`` *and* a key. With a key, every datagram must
carry a valid HMAC-SHA256 tag, whatever address is bound; the tag is checked
before the content is parsed, so untagged garbage counts as ``unauthenticated``
rather than ``malformed``. The replay check
(sequence number strictly newer than the last accepted one, timestamp not older
than the newest accepted by more than ``max_age``) runs only after
authentication, so an unauthenticated datagram cannot poison it.
"""

from __future__ import annotations

import dataclasses
import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from robot_ik.errors import InputError
from robot_ik.stream.address import DEFAULT_ADDRESS, UdpAddress
from robot_ik.stream.auth import check_key
from robot_ik.stream.codec import check_codec, decode
from robot_ik.stream.errors import DropReason, StreamError, StreamPacketError, StreamSecurityError
from robot_ik.stream.frame import StreamFrame

log = logging.getLogger(__name__)

DEFAULT_MAX_SIZE = 32768
"""Largest datagram accepted by default [bytes]."""
MAX_UDP_PAYLOAD = 65507
"""Largest IPv4 UDP payload [bytes]."""
_POLL_S = 0.05
SESSION_JUMP_RATE = 10_000.0
"""A sequence gap larger than this rate [frames/s] times the seconds since the previous
frame (plus one second) is a new sender session, not lost frames [Hz]."""
_RCVBUF = 1 << 20


@dataclass(frozen=True)
class ReceiverStats:
    """Counters of a receiver at one instant.

    Attributes:
        datagrams: datagrams read from the socket.
        accepted: frames that became the newest frame.
        stale: accepted frames replaced by a newer one before :meth:`UdpReceiver.latest`
            returned them.
        ignored: valid datagrams that carried no frame (VMC status messages).
        missed: frames that never arrived, from the gaps in the sequence numbers of
            consecutive accepted frames (lost in the network, or dropped here).
        restarts: sender sessions begun after the first one: a jump in the sequence
            numbers no loss could explain (more than :data:`SESSION_JUMP_RATE` frames
            per second since the previous frame, one second of slack). A sender starts
            each session from the wall clock, so its first frame jumps by about a
            million per second since the last session began; that jump is not loss.
        malformed: dropped: not a valid frame (garbage, truncation, NaN, bad names).
        oversized: dropped: larger than ``max_size``.
        replayed: dropped: sequence number not newer, or timestamp too old.
        unauthenticated: dropped: the receiver has a key and the datagram no tag.
        forged: dropped: the tag does not verify under the receiver's key.
        last_seq: sequence number of the newest accepted frame (``None`` before one).
        last_arrival: ``time.monotonic()`` when it arrived [s] (``None`` before one).
    """

    datagrams: int = 0
    accepted: int = 0
    stale: int = 0
    ignored: int = 0
    missed: int = 0
    restarts: int = 0
    malformed: int = 0
    oversized: int = 0
    replayed: int = 0
    unauthenticated: int = 0
    forged: int = 0
    last_seq: int | None = None
    last_arrival: float | None = None

    @property
    def dropped(self) -> int:
        """All dropped datagrams, every reason together."""
        return sum(self.count(r) for r in DropReason)

    def count(self, reason: DropReason) -> int:
        """The counter of one drop reason."""
        return int(getattr(self, DropReason(reason).value))


class FrameReceiver:
    """Base of the listeners: a UDP socket read by a background thread, the newest frame kept.

    Subclasses validate their arguments, then call :meth:`_start`, and implement
    :meth:`_decode` (one datagram -> a frame, ``None`` for a valid datagram that
    carries no frame, or :class:`StreamPacketError` to drop it).
    """

    codec: str
    _addr: UdpAddress

    def _start(
        self,
        addr: UdpAddress,
        *,
        max_size: int,
        max_age: float,
        on_frame: Callable[[StreamFrame], None] | None,
    ) -> None:
        if not 1 <= int(max_size) <= MAX_UDP_PAYLOAD:
            raise InputError(f"max_size {max_size} is not in 1..{MAX_UDP_PAYLOAD} bytes")
        self.max_size = int(max_size)
        if not max_age >= 0:
            raise InputError(f"max_age must be >= 0 [s]; got {max_age!r}")
        self.max_age = float(max_age)
        self._on_frame = on_frame
        sock = socket.socket(addr.family, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF)
            sock.bind(addr.sockaddr)
            sock.settimeout(_POLL_S)
        except OSError as exc:
            sock.close()
            raise StreamError(f"cannot listen on {addr}: {exc.strerror or exc}") from None
        self._sock = sock
        self._addr = UdpAddress(addr.sockaddr[0], sock.getsockname()[1])
        self._cond = threading.Condition()
        self._stats = ReceiverStats()
        self._frame: StreamFrame | None = None
        self._read = True
        self._last_ts: float | None = None
        self.new_frame = threading.Event()
        """Set when a frame is accepted, cleared by :meth:`latest`."""
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, name=f"{type(self).__name__} {self._addr}", daemon=True
        )
        self._thread.start()

    def _decode(self, data: bytes, now: float) -> StreamFrame | None:
        raise NotImplementedError

    @property
    def authenticated(self) -> bool:
        """Whether every datagram must carry a valid HMAC tag."""
        return False

    # ---------------------------------------------------------------- public
    @property
    def address(self) -> str:
        """The bound address, ``udp://HOST:PORT`` with the real port."""
        return str(self._addr)

    @property
    def running(self) -> bool:
        """Whether the receiver thread is alive."""
        return self._thread.is_alive()

    @property
    def stats(self) -> ReceiverStats:
        """A snapshot of the counters."""
        with self._cond:
            return self._stats

    def latest(self) -> StreamFrame | None:
        """The newest accepted frame (``None`` before the first); never blocks."""
        with self._cond:
            self._read = True
            self.new_frame.clear()
            return self._frame

    def wait_for(self, predicate: Callable[[ReceiverStats], bool], timeout: float) -> bool:
        """Block until ``predicate(stats)`` holds or ``timeout`` [s] passes; whether it held.

        The predicate is re-checked after every datagram the thread handles.
        """
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self._stats), timeout)

    def reset(self) -> None:
        """Forget the replay state (last sequence number and timestamp) and the newest frame.

        For a new sender session whose sequence numbers start over.
        """
        with self._cond:
            self._frame = None
            self._read = True
            self._last_ts = None
            self._stats = _replace(self._stats, last_seq=None, last_arrival=None)
            self.new_frame.clear()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread (joined within ``timeout`` [s]) and close the socket; idempotent."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
            if self._thread.is_alive():
                log.warning("receiver thread on %s did not stop within %.1f s", self._addr, timeout)
        self._sock.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        name = type(self).__name__
        return f"{name}({self.address!r}, codec={self.codec!r}, auth={self.authenticated})"

    # ---------------------------------------------------------------- thread
    def _run(self) -> None:
        errors = 0
        while not self._stop.is_set():
            try:
                data = self._sock.recv(self.max_size + 1)
            except TimeoutError:
                continue
            except OSError as exc:
                if self._stop.is_set():
                    break
                errors += 1
                (log.warning if errors == 1 else log.debug)(
                    "receive error on %s: %s", self._addr, exc
                )
                self._stop.wait(_POLL_S)  # never spin on a persistent socket error
                continue
            now = time.monotonic()
            try:
                self._handle(data, now)
            except Exception:  # a bug must not kill the listener; count and go on
                log.exception("unexpected error handling a datagram on %s", self._addr)
                self._drop(DropReason.MALFORMED)

    def _drop(self, reason: DropReason, detail: str = "") -> None:
        with self._cond:
            s = self._stats
            self._stats = _replace(
                s, datagrams=s.datagrams + 1, **{reason.value: s.count(reason) + 1}
            )
            self._cond.notify_all()
        log.debug("dropped %s datagram on %s %s", reason.value, self._addr, detail)

    def _handle(self, data: bytes, now: float) -> None:
        if len(data) > self.max_size:
            self._drop(DropReason.OVERSIZED, f"({len(data)} > {self.max_size} bytes)")
            return
        try:
            decoded = self._decode(data, now)
        except StreamPacketError as exc:
            self._drop(exc.reason, f"({exc})")
            return
        if decoded is None:
            with self._cond:
                self._stats = _replace(
                    self._stats,
                    datagrams=self._stats.datagrams + 1,
                    ignored=self._stats.ignored + 1,
                )
                self._cond.notify_all()
            return
        frame = decoded
        with self._cond:
            s = self._stats
            replay = (
                s.last_seq is not None
                and self._last_ts is not None
                and (frame.seq <= s.last_seq or frame.timestamp < self._last_ts - self.max_age)
            )
            if not replay:
                stale = s.stale + (0 if self._read else 1)
                gap = 0 if s.last_seq is None else frame.seq - s.last_seq - 1
                restart = s.last_arrival is not None and gap > SESSION_JUMP_RATE * (
                    now - s.last_arrival + 1.0
                )
                self._stats = _replace(
                    s,
                    datagrams=s.datagrams + 1,
                    accepted=s.accepted + 1,
                    stale=stale,
                    missed=s.missed + (0 if restart else gap),
                    restarts=s.restarts + restart,
                    last_seq=frame.seq,
                    last_arrival=now,
                )
                self._frame = frame
                self._read = False
                self._last_ts = (
                    frame.timestamp
                    if self._last_ts is None
                    else max(frame.timestamp, self._last_ts)
                )
                self.new_frame.set()
                self._cond.notify_all()
        if replay:
            self._drop(DropReason.REPLAYED, f"(seq {frame.seq}, last {s.last_seq})")
            return
        if self._on_frame is not None:
            try:
                self._on_frame(frame)
            except Exception:
                log.exception("on_frame callback failed for frame %d", frame.seq)


class UdpReceiver(FrameReceiver):
    """Listen for frames on a UDP socket in a background thread.

    Use as a context manager (the thread is joined and the socket closed on exit,
    also on exceptions)::

        with UdpReceiver("udp://127.0.0.1:9870") as rx:
            frame = rx.latest()          # newest frame or None, never blocks

    Args:
        address: ``udp://HOST:PORT`` to bind; port 0 picks a free port (see
            :attr:`address` for the one bound).
        codec: ``"json"``, ``"binary"`` or ``"auto"`` (tell them apart per datagram).
        key: shared HMAC key (see :func:`robot_ik.stream.load_key`); when given,
            every datagram must carry a valid tag.
        allow_remote: permit binding a non-loopback address (needs ``key`` too).
        max_size: largest datagram accepted [bytes], at most 65507.
        max_age: a frame whose timestamp is older than the newest accepted one by
            more than this is dropped as replayed [s] (0 means timestamps must not
            go backwards).
        on_frame: called in the receiver thread with every accepted frame (for
            recording); must be quick, and its exceptions are logged, not raised.

    Raises:
        StreamSecurityError: for a non-loopback address without ``allow_remote``
            and a key.
        StreamAddressError: for a malformed address.
        StreamError: when the socket cannot be bound.
    """

    def __init__(
        self,
        address: str = DEFAULT_ADDRESS,
        *,
        codec: str = "auto",
        key: bytes | str | None = None,
        allow_remote: bool = False,
        max_size: int = DEFAULT_MAX_SIZE,
        max_age: float = 0.5,
        on_frame: Callable[[StreamFrame], None] | None = None,
    ) -> None:
        addr = UdpAddress.parse(address)
        self.codec = check_codec(codec, receive=True)
        self._key = None if key is None else check_key(key)
        if not addr.is_loopback:
            missing = [
                what
                for what, ok in (("allow_remote=True", allow_remote), ("a key", key is not None))
                if not ok
            ]
            if missing:
                raise StreamSecurityError(
                    f"refusing to listen on non-loopback address {address!r} without "
                    f"{' and '.join(missing)}: remote listeners need an explicit opt-in and "
                    "HMAC authentication (bind udp://127.0.0.1:PORT for local streams)"
                )
        self._start(addr, max_size=max_size, max_age=max_age, on_frame=on_frame)
        log.info(
            "listening for %s frames on %s (auth %s)", codec, self._addr, "on" if key else "off"
        )

    @property
    def authenticated(self) -> bool:
        """Whether every datagram must carry a valid HMAC tag."""
        return self._key is not None

    def _decode(self, data: bytes, now: float) -> StreamFrame | None:
        return decode(data, codec=self.codec, key=self._key, received_at=now)


def _replace(s: ReceiverStats, **changes: int | float | None) -> ReceiverStats:
    return dataclasses.replace(s, **changes)  # type: ignore[arg-type]
