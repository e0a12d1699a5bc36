"""One control tick of a servo bus, compiled (numba): Sync Write out, Sync Read back.

:func:`control_tick` does the good path of :meth:`robot_ik.drivers.bus.ServoBus.write_read`
on the port's descriptor in machine code: goal angles [rad] to ticks (optional), the
values range-checked and packed into the Sync Write template, its checksum (Feetech
sum or Dynamixel CRC-16), one ``write`` of the Sync Write and the Sync Read request
(unread input was dropped before, when any may be waiting:
:meth:`~robot_ik.drivers.port_io.WireTimedPortMixin.prepare_exchange`), one
``ppoll`` until the replies' last byte is due plus the margin, one ``read``, the replies
checked byte for byte (headers, IDs, status bytes, checksums) and unpacked into ticks
(and radians). After a wake-up from the wait, the interpreter runs only the few
bytecodes of its caller (:meth:`robot_ik.drivers.bus.ServoBus.try_tick`), not the
few hundred of the Python path, which after each blocking wait run with cold caches.

It returns a status code; anything but :data:`S_OK` hands the tick to the Python path
at the point where the kernel stopped (the bytes read so far in ``reply``), which
re-issues the failing system call in Python for its typed error: the C calls here
cannot see ``errno``. Nothing is sent before every value has been checked.

The C functions are declared by name (``ExternalFunction``, resolved in the process's
own C library), so ``cache=True`` keeps the compiled code on disk across processes.
Pointers are passed as ``intp`` (``array.ctypes.data``): the same register as a
pointer on the LP64 ABIs numba targets. Every buffer belongs to the caller's plan.

The status codes and the layouts of the integer parameters ``ints`` and the times
``times`` are the ``S_*``, ``I_*`` and ``T_*`` constants of
:mod:`~robot_ik.drivers.control_tick`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, types

from robot_ik.drivers.control_tick import (
    I_AT_END,
    I_AT_EXPECT,
    I_AT_PRESENT,
    I_AT_Q,
    I_AT_Q_OUT,
    I_AT_REPLY,
    I_AT_SCALE,
    I_AT_TABLE,
    I_AT_TICKS,
    I_EXTRA,
    I_N,
    I_NREAD,
    I_PROTOCOL,
    I_RADIANS,
    I_RENC,
    I_REPLY,
    I_ROFF,
    I_RSIGN,
    I_RSIZE,
    I_RSTRIDE,
    I_SAMPLES,
    I_SCRATCH,
    I_SENT,
    I_TIMER,
    I_TOTAL,
    I_WENC,
    I_WHI,
    I_WLEN,
    I_WLO,
    I_WOFF,
    I_WSIGN,
    I_WSIZE,
    N_INTS,
    N_SAMPLES,
    N_TIMES,
    S_DRY,
    S_NOTE,
    S_OK,
    S_REFUSED,
    S_SHORT,
    S_STUFFING,
    S_UNCLEAN,
    S_WAIT_ENDED,
    S_WRITE_FAILED,
    S_WRITE_SHORT,
    T_BYTE,
    T_DUE,
    T_MARGIN,
    T_REPLY,
    T_REPLY_AT,
    T_SAMPLES,
    T_START,
    T_WIRE_FREE,
)

#: The layout of :mod:`~robot_ik.drivers.control_tick` this source was written for: its
#: constants are compiled in and numba's cache is keyed on this file only, so a new layout
#: there is a change here too (TickPlan checks the two agree).
KERNEL_LAYOUT = 1

_write: Any = types.ExternalFunction("write", types.intp(types.intc, types.intp, types.uintp))
_read: Any = types.ExternalFunction("read", types.intp(types.intc, types.intp, types.uintp))
_ppoll: Any = types.ExternalFunction(
    "ppoll", types.intc(types.intp, types.uintp, types.intp, types.intp)
)
_timerfd_settime: Any = types.ExternalFunction(
    "timerfd_settime", types.intc(types.intc, types.intc, types.intp, types.intp)
)
_timerfd_create: Any = types.ExternalFunction("timerfd_create", types.intc(types.intc, types.intc))
_close: Any = types.ExternalFunction("close", types.intc(types.intc))
_clock_gettime: Any = types.ExternalFunction("clock_gettime", types.intc(types.intc, types.intp))
CLOCK_MONOTONIC = 1  # Linux; time.monotonic() reads the same clock
POLLIN, POLLERR, POLLHUP = 0x1, 0x8, 0x10
TFD_TIMER_ABSTIME = 1
TFD_NONBLOCK_CLOEXEC = 0o4000 | 0o2000000


@njit(cache=True)
def _now(ints: np.ndarray) -> float:
    """``time.monotonic()`` [s], through the scratch slots of ``ints``."""
    _clock_gettime(CLOCK_MONOTONIC, ints.ctypes.data + 8 * I_SCRATCH)
    return ints[I_SCRATCH] + ints[I_SCRATCH + 1] * 1e-9


@njit(cache=True)
def _crc16(buf: np.ndarray, start: int, stop: int, table: np.ndarray) -> int:
    """Dynamixel Protocol 2.0 CRC-16 (polynomial 0x8005) of ``buf[start:stop]``."""
    crc = 0
    for k in range(start, stop):
        crc = ((crc << 8) & 0xFF00) ^ table[((crc >> 8) ^ buf[k]) & 0xFF]
    return crc


@njit(cache=True)
def _ticks_of_rad(q: np.ndarray, scale: np.ndarray, ticks: np.ndarray) -> bool:
    """``ticks = rint(zero + direction * q / rad_per_tick)`` (the operations of
    ``TickScale.to_ticks`` in its order); False if one is outside ``[lo, hi]`` or NaN.
    ``scale`` rows: zero, direction, rad_per_tick, lo, hi."""
    for k in range(q.size):
        t = np.rint(scale[0, k] + scale[1, k] * q[k] / scale[2, k])
        if not (t >= scale[3, k] and t <= scale[4, k]):
            return False
        ticks[k] = int(t)
    return True


@njit(cache=True)
def _pack(ints: np.ndarray, packet: np.ndarray, ticks: np.ndarray, table: np.ndarray) -> int:
    """The values into the Sync Write template and its checksum: S_OK, S_REFUSED or
    S_STUFFING (the packet is then incomplete and nothing may be sent)."""
    size, off, wlen = ints[I_WSIZE], ints[I_WOFF], ints[I_WLEN]
    for k in range(ints[I_N]):
        v = ticks[k]
        if v < ints[I_WLO] or v > ints[I_WHI]:
            return S_REFUSED
        if ints[I_WENC] == 2 and v < 0:
            v = -v | (1 << ints[I_WSIGN])
        at = off + k * (1 + size)
        for b in range(size):
            packet[at + b] = (v >> (8 * b)) & 0xFF
    if ints[I_PROTOCOL] == 0:
        total = 0
        for k in range(2, wlen - 1):
            total += packet[k]
        packet[wlen - 1] = ~total & 0xFF
        return S_OK
    for k in range(7, wlen - 4):
        if packet[k] == 0xFF and packet[k + 1] == 0xFF and packet[k + 2] == 0xFD:
            return S_STUFFING
    crc = _crc16(packet, 0, wlen - 2, table)
    packet[wlen - 2], packet[wlen - 1] = crc & 0xFF, crc >> 8
    return S_OK


@njit(cache=True)
def _clean(ints: np.ndarray, reply: np.ndarray, expect: np.ndarray, table: np.ndarray) -> bool:
    """Whether ``reply`` holds exactly a healthy chain's replies: every byte that
    ``expect[1]`` marks equal to ``expect[0]`` (headers, IDs, lengths, zero status
    bytes) and the checksums right (Feetech: each packet's; Dynamixel: the packet's CRC)."""
    n_bytes = ints[I_REPLY]
    for k in range(n_bytes):
        if expect[1, k] and reply[k] != expect[0, k]:
            return False
    if ints[I_PROTOCOL] == 1:
        crc = _crc16(reply, 0, n_bytes - 2, table)
        return crc == reply[n_bytes - 2] | (reply[n_bytes - 1] << 8)
    stride = ints[I_RSTRIDE]
    for k in range(ints[I_N]):
        total = 0
        for b in range(k * stride + 2, (k + 1) * stride - 1):
            total += reply[b]
        if ~total & 0xFF != reply[(k + 1) * stride - 1]:
            return False
    return True


@njit(cache=True)
def _unpack(ints: np.ndarray, reply: np.ndarray, present: np.ndarray) -> None:
    """The read values, decoded as ``Register.decode`` decodes them."""
    size, enc, sign = ints[I_RSIZE], ints[I_RENC], ints[I_RSIGN]
    for k in range(ints[I_N]):
        at = ints[I_ROFF] + k * ints[I_RSTRIDE]
        raw = np.int64(0)
        for b in range(size):
            raw |= np.int64(reply[at + b]) << (8 * b)
        if enc == 1 and raw >= 1 << (8 * size - 1):
            raw -= 1 << (8 * size)
        elif enc == 2 and raw & (1 << sign):
            raw = -(raw & ((1 << sign) - 1))
        present[k] = raw


@njit(cache=True)
def _readable(fd: int, ints: np.ndarray, deadline: float) -> bool:
    """Wait until ``fd`` is readable (or hung up) or ``deadline`` [monotonic s] passes.

    The deadline is the timer descriptor ``ints[I_TIMER]`` (``timerfd``, armed on the
    absolute deadline, disarmed after), ``ppoll`` waiting on both with a timeout 0.1 s
    later as a safety net; without a timer (-1) or if arming it fails, ``ppoll``'s own
    timeout at the deadline. Measured on the development VM (Firecracker guest, 2
    cores): a ``ppoll`` whose own timeout is 1.5-2 ms away cost the client 70-130 us
    of CPU a wait, the same wait on a timer descriptor 30-60 us, a timeout of 5 ms or
    more (too late a deadline for a dropped reply) 20-50 us.
    """
    timer, at = ints[I_TIMER], I_SCRATCH + 2  # scratch: itimerspec (4), then 2 pollfds
    left = max(0.0, deadline - _now(ints))
    armed = False
    if timer >= 0 and left > 0:
        ints[at], ints[at + 1] = 0, 0  # it_interval: once
        ints[at + 2] = np.int64(deadline)
        ints[at + 3] = np.int64((deadline - ints[at + 2]) * 1e9)
        armed = _timerfd_settime(timer, TFD_TIMER_ABSTIME, ints.ctypes.data + 8 * at, 0) == 0
        left += 0.1 if armed else 0.0
    ints[at], ints[at + 1] = np.int64(left), np.int64((left - np.int64(left)) * 1e9)
    ints[I_SCRATCH] = fd | (POLLIN << 32)  # struct pollfd {int fd; short events, revents}
    ints[I_SCRATCH + 1] = timer | (POLLIN << 32)
    ready = _ppoll(
        ints.ctypes.data + 8 * I_SCRATCH, 2 if armed else 1, ints.ctypes.data + 8 * at, 0
    )
    revents = (ints[I_SCRATCH] >> 48) & 0xFFFF
    if armed:
        ints[at : at + 4] = 0
        _timerfd_settime(timer, 0, ints.ctypes.data + 8 * at, 0)  # disarmed: it never fires late
    return ready > 0 and revents & (POLLIN | POLLERR | POLLHUP) != 0


@njit(cache=True)
def _await(fd: int, ints: np.ndarray, times: np.ndarray, reply: np.ndarray) -> int:
    """Wait until the replies are in or the deadline passes, then read them once."""
    if not _readable(fd, ints, times[T_DUE] + times[T_MARGIN]):
        return S_WAIT_ENDED
    got = _read(fd, reply.ctypes.data, reply.size)
    if got <= 0:
        return S_WAIT_ENDED
    ints[I_NREAD] = got
    now = times[T_REPLY_AT] = _now(ints)
    if got < ints[I_REPLY]:
        return S_SHORT
    early = now < times[T_DUE] - times[T_REPLY] / 2
    ints[I_EXTRA] = early or got != ints[I_REPLY]
    return S_OK if got == ints[I_REPLY] else S_UNCLEAN


@njit(cache=True)
def control_tick(
    fd: int,
    ints: np.ndarray,
    times: np.ndarray,
    packet: np.ndarray,
    reply: np.ndarray,
    expect: np.ndarray,
    table: np.ndarray,
    ticks: np.ndarray,
    present: np.ndarray,
    scale: np.ndarray,
    q: np.ndarray,
    q_out: np.ndarray,
) -> int:
    """One tick: see the module docstring. ``ticks``: the goals [ticks] (written here
    from ``q`` [rad] when ``ints[I_RADIANS]``); ``present``: the positions read [ticks];
    ``q_out``: the same [rad] when ``ints[I_RADIANS]``. ``fd < 0``: build only."""
    ints[I_SENT] = ints[I_NREAD] = ints[I_EXTRA] = 0
    if ints[I_RADIANS] and not _ticks_of_rad(q, scale, ticks):
        return S_REFUSED
    status = _pack(ints, packet, ticks, table)
    if status != S_OK:
        return status
    if fd < 0:
        return S_DRY
    start = times[T_START] = _now(ints)
    total = ints[I_TOTAL]
    sent = _write(fd, packet.ctypes.data, total)
    times[T_WIRE_FREE] = max(start, times[T_WIRE_FREE]) + total * times[T_BYTE]
    times[T_DUE] = times[T_WIRE_FREE] + times[T_REPLY]
    if sent < 0:
        return S_WRITE_FAILED
    ints[I_SENT] = sent
    if sent != total:
        return S_WRITE_SHORT
    status = _await(fd, ints, times, reply)
    if status != S_OK:
        return status
    if not _clean(ints, reply, expect, table):
        return S_UNCLEAN
    _unpack(ints, reply, present)
    if ints[I_RADIANS]:
        for k in range(q_out.size):
            q_out[k] = (present[k] - scale[0, k]) * scale[1, k] * scale[2, k]
    taken = ints[I_SAMPLES]
    if taken < N_SAMPLES:  # else the caller has not taken the full batch: no sample
        times[T_SAMPLES + taken] = times[T_REPLY_AT] - times[T_DUE]
        ints[I_SAMPLES] = taken = taken + 1
    return S_NOTE if ints[I_EXTRA] or taken >= N_SAMPLES else S_OK


@njit(cache=True, nogil=True)
def run(fd: int, words: np.ndarray, reals: np.ndarray, octets: np.ndarray) -> int:
    """:func:`control_tick` on a plan's three arrays (``TickPlan.args``): the int64
    words (``ints``, the CRC table, goal and present ticks), the float64 reals
    (``times``, the tick scale's rows, goal and present radians) and the bytes (the
    packets, the reply buffer, the expected reply), cut into the views it takes at the
    offsets the ``I_AT_*`` slots of ``ints`` give."""
    ints = words[:N_INTS]
    n = ints[I_N]
    table = words[ints[I_AT_TABLE] : ints[I_AT_TICKS]]
    ticks, present = words[ints[I_AT_TICKS] : ints[I_AT_PRESENT]], words[ints[I_AT_PRESENT] :]
    scale = reals[ints[I_AT_SCALE] : ints[I_AT_Q]].reshape((5, n))
    q, q_out = reals[ints[I_AT_Q] : ints[I_AT_Q_OUT]], reals[ints[I_AT_Q_OUT] :]
    packet, reply = octets[: ints[I_AT_REPLY]], octets[ints[I_AT_REPLY] : ints[I_AT_EXPECT]]
    expect = octets[ints[I_AT_EXPECT] : ints[I_AT_END]].reshape((2, ints[I_REPLY]))
    times = reals[:N_TIMES]
    return control_tick(
        fd, ints, times, packet, reply, expect, table, ticks, present, scale, q, q_out
    )


@njit(cache=True)
def open_timer() -> int:
    """A ``timerfd`` on the monotonic clock for :func:`control_tick`'s deadline (-1 if
    the system has none: the wait then uses ``ppoll``'s own timeout)."""
    return _timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK_CLOEXEC)


@njit(cache=True)
def close_timer(timer: int) -> None:
    """Close a descriptor of :func:`open_timer`."""
    if timer >= 0:
        _close(timer)
