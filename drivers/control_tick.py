"""A control loop's tick as one compiled call: the plan and buffers of
:func:`robot_ik.drivers.tick_kernel.control_tick`.

A :class:`TickPlan` is made once per (write register, read register, ids, tick scale)
by :meth:`robot_ik.drivers.bus.ServoBus.tick_plan`; :meth:`ServoBus.try_tick
<robot_ik.drivers.bus.ServoBus.try_tick>` runs it. Everything that does not change
between ticks is in its arrays: the Sync Write template and the Sync Read request in
one buffer, the expected bytes of a healthy chain's replies (headers, IDs, lengths,
zero status bytes) with the mask of the bytes that are fixed, the CRC-16 table, the
registers' encodings and ranges, the calibration's rows (:meth:`TickScale.rows
<robot_ik.drivers.calibration.TickScale.rows>`).

Importing this module does not import numba: the kernel module is imported, and
compiled (or loaded from numba's on-disk cache), when the first plan is made, before
any transaction of it starts.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robot_ik.drivers.calibration import TickScale
from robot_ik.drivers.sim import dxl_codec, sts_codec
from robot_ik.drivers.sync_packets import SyncReadTemplate, SyncWriteTemplate
from robot_ik.drivers.tables import Register

# The kernel compiles these constants in, and numba's on-disk cache is keyed on the source
# of tick_kernel.py alone: a change here must come with a change of tick_kernel.py (its
# KERNEL_LAYOUT), or a process would load a kernel compiled with the old values.
LAYOUT = 1

# Status codes.
S_OK = 0  #: replies clean: ``present`` (and ``q_out``) hold the positions
S_DRY = 1  #: ``fd < 0``: the packet was built, nothing sent
S_REFUSED = 2  #: a value outside its range (or NaN): nothing sent
S_STUFFING = 3  #: the Sync Write needs byte stuffing (Dynamixel): nothing sent
S_WRITE_FAILED = 4  #: ``write`` returned -1: nothing written
S_WRITE_SHORT = 5  #: ``write`` took ``ints[I_SENT]`` bytes of fewer
S_WAIT_ENDED = 6  #: ``ppoll`` timed out or failed (-1), or ``read`` gave nothing
S_SHORT = 7  #: ``ints[I_NREAD]`` bytes in ``reply``, fewer than the reply
S_UNCLEAN = 8  #: ``ints[I_NREAD]`` bytes in ``reply``, not a healthy chain's reply
S_NOTE = 9  #: as S_OK, and bookkeeping due: the samples are full, or the reply early or long

# ints: the plan's integers (inputs), then the kernel's outputs.
I_PROTOCOL = 0  # 0 Feetech, 1 Dynamixel
I_N = 1  # servos
I_WSIZE = 2  # bytes per written value
I_WENC = 3  # written register's encoding: 0 unsigned, 1 two's complement, 2 sign-magnitude
I_WSIGN = 4  # its sign bit (sign-magnitude)
I_WLO = 5  # its value range
I_WHI = 6
I_WLEN = 7  # bytes of the Sync Write
I_WOFF = 8  # offset of the first value in the Sync Write (stride 1 + size)
I_TOTAL = 9  # bytes of the Sync Write and the Sync Read request
I_RSIZE = 10  # bytes per read value
I_RENC = 11  # read register's encoding
I_RSIGN = 12
I_REPLY = 13  # bytes of a healthy chain's replies
I_ROFF = 14  # offset of the first value in the replies
I_RSTRIDE = 15  # bytes from one value to the next
I_RADIANS = 16  # 1: goals are ``q`` [rad], positions go to ``q_out`` [rad] too
I_SENT = 17  # out: bytes written
I_NREAD = 18  # out: bytes read
I_EXTRA = 19  # out: 1 when the reply was early or longer than expected
I_TIMER = 20  # the deadline's timer descriptor (-1: none)
I_SAMPLES = 21  # out: reply-timer samples in ``times[T_SAMPLES:]`` not taken yet
I_SCRATCH = 22  # 8 slots the kernel's C calls use (timespecs, pollfds): no allocation
# Where the other buffers start in the plan's three arrays (see TickPlan.arrays).
I_AT_TABLE, I_AT_TICKS, I_AT_PRESENT = 30, 31, 32  # in the int64 array
I_AT_SCALE, I_AT_Q, I_AT_Q_OUT = 33, 34, 35  # in the float64 array
I_AT_REPLY, I_AT_EXPECT, I_AT_END = 36, 37, 38  # in the byte array
N_INTS = 39
REPLY_BUFFER = 4096  # bytes one read may take

# times [s]: inputs, then outputs (monotonic clock).
T_WIRE_FREE = 0  # in: when the bus's earlier packets have left the wire; out: these
T_BYTE = 1  # in: one byte's wire time
T_REPLY = 2  # in: the replies' wire time after the request, return delays included
T_MARGIN = 3  # in: the learned margin past the replies' due time
T_START = 4  # out: just before the write
T_DUE = 5  # out: when the replies' last byte is due
T_REPLY_AT = 6  # out: when the read returned
T_SAMPLES = 7  # out: the clean replies' lateness past their due time [s], in order
N_SAMPLES = 8  # how many the kernel keeps before S_NOTE hands them over
N_TIMES = T_SAMPLES + N_SAMPLES


_ENCODINGS = {"unsigned": 0, "twos": 1, "sign_magnitude": 2}


class TickPlan:
    """The buffers of one control tick for the compiled kernel, made once.

    Args:
        protocol: ``"feetech"`` or ``"dynamixel"``.
        write: the register written (``Goal_Position``).
        read: the register read back (``Present_Position``).
        ids: the servo IDs, in packet order.
        templates: the Sync Write of ``write`` and the (Fast) Sync Read of ``read`` on ``ids``.
        scale: goals and positions in radians through this calibration (None: ticks).
        epoch: the bus's plan epoch it was made in (a ping that learns a model starts
            a new one).

    Attributes:
        args: the kernel's arguments after the descriptor, in order.
        kernel: the compiled :func:`~robot_ik.drivers.tick_kernel.run`.
    """

    def __init__(
        self,
        protocol: str,
        write: Register,
        read: Register,
        ids: Sequence[int],
        *,
        templates: tuple[SyncWriteTemplate, SyncReadTemplate],
        scale: TickScale | None,
        epoch: int,
    ) -> None:
        from robot_ik.drivers import tick_kernel  # numba: only once a tick is planned

        if tick_kernel.KERNEL_LAYOUT != LAYOUT:
            raise RuntimeError(
                f"tick_kernel.py was written for layout {tick_kernel.KERNEL_LAYOUT}, "
                f"control_tick.py has {LAYOUT}: update both together"
            )

        writer, reader = templates
        n = len(ids)
        self.protocol, self.write, self.read, self.ids = protocol, write, read, tuple(ids)
        self.scale, self.epoch, self.reader = scale, epoch, reader
        packet = writer.packet([0] * n) + reader.request
        self.reply_size = reader.reply_size
        self.min_read = min(255, self.reply_size)  # the port's VMIN while it waits
        self.n = n
        ints = self._ints(protocol, write, read, n, len(packet) - len(reader.request))
        ints[I_RADIANS], ints[I_TOTAL] = scale is not None, len(packet)
        rows = scale.rows() if scale is not None else np.zeros((5, n))
        expect = _expected_reply(protocol, read.size, ids)
        table = [dxl_codec.crc16(bytes((b,))) for b in range(256)]
        # Three arrays hold every buffer (a call with 3 arrays costs the interpreter
        # less than one with 11); the names below are views into them.
        ints[[I_AT_TABLE, I_AT_TICKS, I_AT_PRESENT]] = N_INTS, N_INTS + 256, N_INTS + 256 + n
        ints[[I_AT_SCALE, I_AT_Q, I_AT_Q_OUT]] = N_TIMES, N_TIMES + 5 * n, N_TIMES + 6 * n
        reply_at = len(packet)
        ints[[I_AT_REPLY, I_AT_EXPECT]] = reply_at, reply_at + REPLY_BUFFER
        ints[I_AT_END] = reply_at + REPLY_BUFFER + expect.size
        words = np.concatenate([ints, table, np.zeros(2 * n, dtype=np.int64)])
        reals = np.concatenate([np.zeros(N_TIMES), rows.reshape(-1), np.zeros(2 * n)])
        octets = np.zeros(ints[I_AT_END], dtype=np.uint8)
        octets[: len(packet)] = np.frombuffer(packet, np.uint8)
        octets[ints[I_AT_EXPECT] :] = expect.reshape(-1)
        #: The kernel's arguments after the descriptor: int64, float64 and byte buffers.
        self.args: tuple[Any, ...] = (words, reals, octets)
        self.ints, self.times = words[:N_INTS], reals[:N_TIMES]
        self.ticks, self.present = words[N_INTS + 256 : N_INTS + 256 + n], words[N_INTS + 256 + n :]
        self.q, self.q_out = reals[N_TIMES + 5 * n : N_TIMES + 6 * n], reals[N_TIMES + 6 * n :]
        self.packet = octets[: len(packet)]
        self.reply = octets[reply_at : reply_at + REPLY_BUFFER]
        self.expect = octets[ints[I_AT_EXPECT] :].reshape(expect.shape)
        self.table = words[N_INTS : N_INTS + 256]
        #: The kernel's goals and positions: [rad] with a scale, else [ticks].
        self.goals: NDArray[Any] = self.ticks if scale is None else self.q
        self.out: NDArray[Any] = self.present if scale is None else self.q_out
        #: The port the plan is bound to for a bus's steady case, and its descriptor.
        self.port: Any = None
        self.fd = -1
        self.kernel = tick_kernel.run
        self.kernel(-1, *self.args)  # compiled (or loaded) now, not inside a transaction
        self.ints[I_TIMER] = tick_kernel.open_timer()
        self._closer = weakref.finalize(self, tick_kernel.close_timer, int(self.ints[I_TIMER]))

    def close(self) -> None:
        """Close the plan's timer descriptor (also done when the plan is collected)."""
        self._closer()
        self.ints[I_TIMER] = -1

    @staticmethod
    def _ints(protocol: str, write: Register, read: Register, n: int, wlen: int) -> NDArray[Any]:
        """The kernel's integer parameters (see the ``I_*`` indices)."""
        ints = np.zeros(N_INTS, dtype=np.int64)
        feetech = protocol == "feetech"
        lo, hi = write.value_range
        ints[[I_PROTOCOL, I_N, I_WSIZE, I_WENC, I_WSIGN, I_WLO, I_WHI]] = (
            0 if feetech else 1,
            n,
            write.size,
            _ENCODINGS[write.encoding],
            write.sign_bit,
            lo,
            hi,
        )
        stride = 6 + read.size if feetech else 4 + read.size
        ints[[I_WLEN, I_WOFF, I_RSIZE, I_RENC, I_RSIGN, I_ROFF, I_RSTRIDE]] = (
            wlen, 8 if feetech else 13, read.size, _ENCODINGS[read.encoding], read.sign_bit,
            5 if feetech else 10, stride,
        )  # fmt: skip
        ints[I_REPLY] = n * stride + (0 if feetech else 8)
        return ints

    def request(self) -> bytes:
        """The Sync Write and the Sync Read request as the last kernel call built them."""
        return self.packet.tobytes()


def _expected_reply(protocol: str, size: int, ids: Sequence[int]) -> NDArray[np.uint8]:
    """(2, reply bytes): a healthy chain's replies with zero values, and 1 where a byte
    is fixed (headers, IDs, lengths, status bytes; not values and checksums)."""
    if protocol == "feetech":
        reply = b"".join(sts_codec.encode_status(sid, 0, bytes(size)) for sid in ids)
        fixed = ([1] * 5 + [0] * (size + 1)) * len(ids)
    else:
        reply = dxl_codec.encode_fast_sync_status([(0, sid, bytes(size)) for sid in ids])
        fixed = [1] * 8 + ([1, 1] + [0] * (size + 2)) * len(ids)  # the last CRC: the packet's
    return np.array([list(reply), fixed], dtype=np.uint8)
