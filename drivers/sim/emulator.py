"""The servo-bus emulator: a chain of simulated servos behind a pseudo-terminal.

The emulator owns the master side of a pty (``os.openpty``, raw mode) and
answers the bytes written to the slave side exactly as a chain of servos on a
half-duplex bus would, in Dynamixel Protocol 2.0 or Feetech SCS/STS. Any
program that opens the slave path with pyserial (the vendor SDKs, LeRobot, the
vendors' tools through a symlink) sees a USB-serial adapter with servos on it.

It runs in its own process (:class:`SimBus` starts and stops it) so that its
timing does not depend on the client's Python. Optional wire timing paces each
reply as a real bus would: the request's transfer time, the servo's return
delay, then the reply's transfer time, at 10 bits a byte (8N1).

Unplug and replug: the emulator closes its pty (clients get an I/O error, the
device node disappears) and later opens a new one. The slave's path changes
(``/dev/pts/N``), so a stable *link path* is kept: a symlink the emulator
re-points atomically on every replug, and removes while unplugged. Open the
link path, not the ``/dev/pts`` path. One emulator owns a link path at a time
(:mod:`robot_ik.drivers.sim.link`).

A servo hears a request only when the client's speed (read from the pty, see
:func:`pty_baudrate`) matches its ``Baud_Rate``; servos that share an ID answer
together and garble each other's reply (:func:`collide`).
"""

from __future__ import annotations

import contextlib
import fcntl
import gc
import logging
import multiprocessing
import multiprocessing.connection
import os
import select
import signal
import struct
import sys
import tempfile
import termios
import time
import tty
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robot_ik.drivers.servo_map import ServoMap
from robot_ik.drivers.sim import dxl_codec, sts_codec
from robot_ik.drivers.sim.faults import FaultRule, parse_faults
from robot_ik.drivers.sim.link import LinkInUse, OwnedLink
from robot_ik.drivers.sim.servo import SimServo, WriteResult
from robot_ik.drivers.tables import (
    DXL_ERR_ACCESS,
    DXL_ERR_DATA_LENGTH,
    DXL_ERR_INSTRUCTION,
    baud_register_value,
    model_by_name,
)
from robot_ik.errors import InputError, RobotIKError

log = logging.getLogger(__name__)


class EmulatorError(RobotIKError):
    """The emulator process failed to start or to answer its control channel."""


@dataclass(frozen=True)
class EmulatorConfig:
    """Everything the emulator process needs (picklable).

    Attributes:
        protocol: ``"dynamixel"`` or ``"feetech"``.
        servos: ``(id, model name, initial position [ticks])`` per servo.
        baudrate: the chain's speed [bit/s]: every servo's ``Baud_Rate`` at power-on
            (a servo answers only a client at its speed), and the wire timing's where
            the client's speed cannot be read.
        wire_timed: pace replies at the baud rate.
        faults: fault plan (see :mod:`robot_ik.drivers.sim.faults`).
        link: stable symlink path to the pty slave (None: no link).
        return_delay: raw ``Return_Delay_Time`` to start with (None: model default).
        twin_xml: MJCF text or file path of a MuJoCo twin (None: motion model).
        twin_servo_map: servo map binding the twin's joints to servo IDs.
    """

    protocol: str
    servos: tuple[tuple[int, str, float], ...]
    baudrate: int = 1_000_000
    wire_timed: bool = False
    faults: str = ""
    link: str | None = None
    return_delay: int | None = None
    twin_xml: str | None = None
    twin_servo_map: ServoMap | None = None


def config_from_servo_map(servo_map: ServoMap, **kwargs: Any) -> EmulatorConfig:
    """An emulator config with the servos of ``servo_map``, each at its zero ticks."""
    servos = tuple((s.id, s.model, float(s.zero_ticks)) for s in servo_map.servos)
    kwargs.setdefault("baudrate", servo_map.baudrate)
    return EmulatorConfig(servo_map.protocol, servos, **kwargs)


def _fine_timer_slack() -> None:
    """Ask Linux for 1 ns of timer slack in this process (default 50 us), so the
    coarse sleeps of wire timing end when asked; a no-op elsewhere."""
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        pr_set_timerslack = 29  # <linux/prctl.h>
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_timerslack, 1, 0, 0, 0)


# struct termios2 (<asm-generic/termbits.h>): 4 flag words, c_line, 19 control chars,
# then c_ispeed and c_ospeed; TCGETS2 = _IOR('T', 0x2A, struct termios2).
_TCGETS2 = 0x802C542A
_TERMIOS2_SIZE, _OSPEED_OFFSET = 44, 40
_SPEEDS = {
    getattr(termios, f"B{rate}"): rate
    for rate in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000,
                 921600, 1000000, 1152000, 1500000, 2000000, 2500000, 3000000, 3500000, 4000000)
    if hasattr(termios, f"B{rate}")
}  # fmt: skip


def pty_baudrate(fd: int) -> int | None:
    """The speed [bit/s] a client set on the pty ``fd`` belongs to (either side).

    ``TCGETS2`` gives the real rate both for ``tcsetattr`` clients (the vendor SDKs
    through pyserial) and for ``termios2``/``BOTHER`` clients (an arbitrary rate, as
    rustypot sets it), where ``tcgetattr`` shows only ``BOTHER``. None where neither
    tells (not Linux, or an unknown speed code).
    """
    if sys.platform.startswith("linux"):
        buf = bytearray(_TERMIOS2_SIZE)
        with contextlib.suppress(OSError):
            fcntl.ioctl(fd, _TCGETS2, buf)
            return int(struct.unpack_from("I", buf, _OSPEED_OFFSET)[0])
    try:
        return _SPEEDS.get(termios.tcgetattr(fd)[5])
    except termios.error:
        return None


def _sleep_until(t: float) -> None:
    """Sleep until ``time.perf_counter() >= t``: coarse sleep, then a short spin."""
    while True:
        d = t - time.perf_counter()
        if d <= 0:
            return
        if d > 4e-4:
            time.sleep(d - 3e-4)


class Emulator:
    """The emulator's state and main loop (runs inside the emulator process)."""

    def __init__(self, config: EmulatorConfig) -> None:
        self.config = config
        self.protocol = config.protocol
        self.chain: list[SimServo] = []  # in bus order; IDs may change and collide
        self.servos: dict[int, SimServo] = {}  # by ID (the first one where IDs collide)
        self._groups: dict[int, list[SimServo]] = {}  # by ID, every servo
        self._readdressed = False
        self.link = OwnedLink(config.link) if config.link else None
        self.reset()
        self.rules: list[FaultRule] = parse_faults(config.faults, protocol=config.protocol)
        self.master: int | None = None
        self.slave: int | None = None
        self.path = ""
        self.reopen_at: float | None = None
        self.bus_free = 0.0
        self.write_cost = 2e-5  # running average of a pty write [s], see _write_at
        self.decoder: dxl_codec.Decoder | sts_codec.Decoder = (
            dxl_codec.Decoder() if self.protocol == "dynamixel" else sts_codec.Decoder()
        )
        self.twin = None
        if config.twin_xml is not None:
            from robot_ik.drivers.sim.twin import MujocoTwin

            assert config.twin_servo_map is not None, "twin_xml needs twin_servo_map"
            self.twin = MujocoTwin(config.twin_xml, config.twin_servo_map)
        self.requests = 0

    def reset(self) -> None:
        """Every servo back to its power-on state at its initial position."""
        config = self.config
        try:
            baud_value = baud_register_value(config.protocol, config.baudrate)
        except InputError as exc:
            raise EmulatorError(str(exc)) from None
        self.chain = []
        for sid, model_name, pos in config.servos:
            model = model_by_name(model_name)
            if model.protocol != config.protocol:
                raise EmulatorError(
                    f"servo {sid}: model {model_name} speaks {model.protocol}, "
                    f"bus is {config.protocol}"
                )
            servo = SimServo(model, sid, position=pos)
            if config.return_delay is not None:
                servo.poke("Return_Delay_Time", config.return_delay)
            servo.poke("Baud_Rate", baud_value)  # the chain runs at the configured speed
            self.chain.append(servo)
        self._reindex()

    def _reindex(self) -> None:
        """Index the chain by ID again (after a write of ``ID``)."""
        groups: dict[int, list[SimServo]] = {}
        for servo in self.chain:
            groups.setdefault(servo.id, []).append(servo)
        self._groups = groups
        self.servos = {sid: group[0] for sid, group in groups.items()}
        self._readdressed = False

    # -- pty ----------------------------------------------------------------
    def open_pty(self) -> str:
        """Open a new pty in raw mode; point the link at it; return the slave path."""
        master, slave = os.openpty()
        tty.setraw(slave)
        tty.setraw(master)
        self.master, self.slave = master, slave
        self.path = os.ttyname(slave)
        self.decoder = type(self.decoder)()
        if self.link is not None:
            try:
                self.link.point_at(self.path)
            except LinkInUse:
                self.close_pty()
                raise
        log.info("emulator on %s", self.path)
        return self.path

    def close_pty(self) -> None:
        """Unplug: close both sides of the pty and remove the link (still owned)."""
        if self.link is not None:
            self.link.remove()
        for fd in (self.master, self.slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = None

    def close(self) -> None:
        """Unplug for good and give up the link path."""
        self.close_pty()
        if self.link is not None:
            self.link.release()

    # -- main loop ----------------------------------------------------------
    def serve(self, conn: multiprocessing.connection.Connection | None) -> None:
        """Answer the bus and the control channel until told to stop.

        Everything allocated so far (imports, tables, a forked parent's heap) is
        moved out of the garbage collector's reach first (``gc.freeze``): a full
        collection of a fresh process's heap took 10-20 ms, which stalled the
        first replies. Call it before telling clients the port is ready.
        """
        gc.freeze()
        while True:
            fds: list[Any] = []
            if self.master is not None:
                fds.append(self.master)
            if conn is not None:
                fds.append(conn)
            timeout = 0.05
            if self.reopen_at is not None:
                timeout = max(0.0, min(timeout, self.reopen_at - time.perf_counter()))
            ready, _, _ = select.select(fds, [], [], timeout)
            if self.reopen_at is not None and time.perf_counter() >= self.reopen_at:
                self.reopen_at = None
                self.open_pty()
            if conn is not None and conn in ready:
                try:
                    msg = conn.recv()
                except EOFError:
                    return
                try:
                    keep = self._control(conn, msg)
                except (KeyError, RobotIKError) as exc:  # e.g. no servo of that ID now
                    conn.send(("error", f"{msg[0]!r}: {type(exc).__name__}: {exc}"))
                    keep = True
                if not keep:
                    return
            if self.master is not None and self.master in ready:
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    continue
                t_arrival = time.perf_counter()
                try:
                    packets = self.decoder.feed(data)
                except (dxl_codec.CorruptPacket, sts_codec.CorruptPacket) as exc:
                    log.debug("bad request: %s", exc)
                    continue
                for pkt in packets:
                    self._request(pkt, t_arrival)

    def _control(self, conn: multiprocessing.connection.Connection, msg: tuple) -> bool:
        """One control command; False to stop."""
        cmd, *args = msg
        reply: Any = None
        if cmd == "stop":
            conn.send(("ok", None))
            return False
        if cmd == "unplug":
            self.close_pty()
        elif cmd == "replug":
            if self.master is None:
                self.open_pty()
            reply = self.path
        elif cmd == "faults":
            self.rules = parse_faults(args[0], protocol=self.protocol)
        elif cmd == "hwerror":
            self.servos[args[0]].raise_hardware_error(args[1])
        elif cmd == "state":
            self._advance(time.perf_counter())
            reply = {
                sid: {
                    "present": s.present(),
                    "shaft": s.actual,  # physical position [ticks], before drive mode
                    "goal": s.peek("Goal_Position"),
                    "torque": s.torque,
                    "hardware_error": s.hardware_error,
                    "registers": {n: s.peek(n) for n in s.model.registers},
                }
                for sid, s in self.servos.items()
            }
            reply = {
                "servos": reply,
                "fired": [(r.kind, r.fired) for r in self.rules],
                "requests": self.requests,
            }
        elif cmd == "goals":
            reply = {sid: list(s.goal_log) for sid, s in self.servos.items()}
        elif cmd == "reset":
            self.reset()
            if self.twin is not None:
                self.twin.reset()
        elif cmd == "move":
            self.servos[args[0]].set_actual(args[1])
        elif cmd == "reboot":
            self.servos[args[0]].reboot()
        elif cmd == "set":
            self.servos[args[0]].poke(args[1], args[2])
            self._reindex()
        else:
            conn.send(("error", f"unknown command {cmd!r}"))
            return True
        conn.send(("ok", reply))
        return True

    def _advance(self, now: float) -> None:
        if self.twin is not None:
            self.twin.advance(now, self.servos)
        else:
            for s in self.chain:
                s.advance(now)

    # -- requests -----------------------------------------------------------
    def _request(self, pkt: Any, t_arrival: float) -> None:
        self.requests += 1
        self._advance(t_arrival)
        baud = self.client_baudrate()
        groups = self._listening(baud)
        if self.protocol == "dynamixel":
            size = len(dxl_codec.encode(pkt.id, pkt.instruction, pkt.params))
            replies = self._dxl(pkt, groups)
        else:
            size = len(sts_codec.encode(pkt.id, pkt.instruction, pkt.params))
            replies = self._sts(pkt, groups)
        if self._readdressed:
            self._reindex()
        self._send(replies, t_arrival, size, baud or self.config.baudrate)

    def client_baudrate(self) -> int | None:
        """The speed [bit/s] the client set on its side of the pty (None: unknown)."""
        return None if self.master is None else pty_baudrate(self.master)

    def _listening(self, baud: int | None) -> dict[int, list[SimServo]]:
        """The servos that hear a request sent at ``baud`` [bit/s], by ID: a UART takes
        bytes within a few percent of its own speed; the others see noise."""
        if baud is None:
            return self._groups
        groups: dict[int, list[SimServo]] = {}
        for servo in self.chain:
            rate = servo.baudrate
            if rate is not None and abs(rate - baud) <= 0.03 * rate:
                groups.setdefault(servo.id, []).append(servo)
        return groups

    def _write(self, servo: SimServo, address: int, data: bytes | bytearray) -> WriteResult:
        res = servo.write(address, bytes(data))
        self._readdressed |= res.readdressed
        return res

    def _send(
        self,
        replies: list[tuple[tuple[int, ...], bytes]],
        t_arrival: float,
        request_size: int,
        baudrate: int,
    ) -> None:
        """Apply faults and wire timing, then write ``replies`` = [(servo ids, bytes)].

        Wire-timed: the request occupies the bus for its transfer time at the
        client's ``baudrate`` from its arrival (or from the end of the previous
        reply, whichever is later); each servo then waits its return delay and
        sends its reply, which is written to the pty when its last byte would have
        left the wire. A client therefore reads the first replies while later ones
        are still "on the wire", as on a real bus. Untimed: every reply is written
        at once (fault delays aside).
        """
        timed = self.config.wire_timed
        byte_time = 10.0 / baudrate if timed else 0.0
        t = (max(t_arrival, self.bus_free) if timed else t_arrival) + request_size * byte_time
        pending = bytearray()  # untimed: replies collected for one write
        for sids, data in replies:
            delay = 0.0
            drop = False
            for rule in self.rules:
                if rule.kind == "hwerror" or not rule.fires(sids):
                    continue
                if rule.kind == "drop":
                    drop = True
                elif rule.kind == "corrupt":
                    data = data[:-1] + bytes([data[-1] ^ 0xFF])
                elif rule.kind == "delay":
                    delay += rule.ms / 1000
                elif rule.kind == "disconnect":
                    log.info("fault: unplugged for %.0f ms", rule.ms)
                    self.close_pty()
                    self.reopen_at = time.perf_counter() + rule.ms / 1000
                    return
            if timed:
                servo = self.servos.get(sids[0])
                t += servo.return_delay if servo is not None else 0.0
            if drop:
                continue  # the servo stayed silent; the bus is idle meanwhile
            if delay:
                self._write_at(pending, t)
                pending = bytearray()
                t = max(t, time.perf_counter()) + delay
            t += len(data) * byte_time
            if timed:
                self._write_at(data, t)
            else:
                pending += data
        self._write_at(pending, t)
        self.bus_free = t

    def _write_at(self, data: bytes | bytearray, t: float) -> None:
        """Write ``data`` to the pty so that the write ends at time ``t`` (at once
        if ``t`` has passed).

        A pty write costs the emulator 15..40 us of system time; it starts that much
        early (a running average of its own writes), so the pacing is the wire's,
        not the emulator's. The reader still sees the bytes a few tens of
        microseconds after ``t``: the pty's own delivery latency, which a real
        USB adapter has too (and more of).
        """
        if not data or self.master is None:
            return
        _sleep_until(t - self.write_cost)
        start = time.perf_counter()
        try:
            os.write(self.master, bytes(data))
        except OSError:
            return
        cost = min(time.perf_counter() - start, 2e-4)  # a preempted write says nothing
        self.write_cost += 0.1 * (cost - self.write_cost)

    def _hw_faults(self, groups: dict[int, list[SimServo]], ids: Iterable[int]) -> None:
        for rule in self.rules:
            if rule.kind == "hwerror":
                for sid in ids:
                    if sid in groups and rule.fires((sid,)):
                        for servo in groups[sid]:
                            servo.raise_hardware_error(rule.bits)

    def _sync_write(
        self, groups: dict[int, list[SimServo]], address: int, size: int, body: bytes | bytearray
    ) -> None:
        """Sync write (both protocols): ``body`` is ``(id, size data bytes)`` per servo;
        servos that are not on the bus are skipped, as on a real bus."""
        for k in range(0, len(body) - size, size + 1):
            for servo in groups.get(body[k], ()):
                self._write(servo, address, body[k + 1 : k + 1 + size])

    @staticmethod
    def _reply(sid: int, frames: list[bytes]) -> list[tuple[tuple[int, ...], bytes]]:
        """The reply of ID ``sid``: none, one frame, or the collision of several."""
        if not frames:
            return []
        return [((sid,), frames[0] if len(frames) == 1 else collide(frames))]

    def _dxl(
        self, pkt: dxl_codec.Packet, groups: dict[int, list[SimServo]]
    ) -> list[tuple[tuple[int, ...], bytes]]:
        """Answer one Protocol 2.0 instruction packet (``groups``: the servos that hear it)."""
        inst, p = pkt.instruction, pkt.params
        st = dxl_codec.encode_status
        if pkt.id != dxl_codec.BROADCAST_ID:
            if pkt.id not in groups:
                return []
            self._hw_faults(groups, [pkt.id])
            answers = [self._dxl_one(s, pkt) for s in groups[pkt.id]]
            return self._reply(pkt.id, [a for a in answers if a is not None])
        if inst == dxl_codec.INST_PING:
            self._hw_faults(groups, sorted(groups))
            out = []
            for sid, group in sorted(groups.items()):
                frames = [st(sid, s.status_error(), self._dxl_ping_params(s)) for s in group]
                out += self._reply(sid, frames)
            return out
        if inst in (dxl_codec.INST_SYNC_READ, dxl_codec.INST_FAST_SYNC_READ) and len(p) >= 4:
            addr, n = p[0] | p[1] << 8, p[2] | p[3] << 8
            ids = [i for i in p[4:] if i in groups]
            self._hw_faults(groups, ids)
            if inst == dxl_codec.INST_SYNC_READ:
                out = []
                for sid in ids:
                    frames = []
                    for s in groups[sid]:
                        d = s.read(addr, n)
                        err = s.status_error() | (0 if d is not None else DXL_ERR_ACCESS)
                        frames.append(st(sid, err, d or b""))
                    out += self._reply(sid, frames)
                return out
            servos = [s for sid in ids for s in groups[sid]]
            if not servos or not all(s.answers_fast_sync_read() for s in servos):
                return []
            blocks = [(s.status_error(), s.id, s.read(addr, n) or bytes(n)) for s in servos]
            frame = dxl_codec.encode_fast_sync_status(blocks)
            if len(servos) > len(ids):  # two servos on one ID: both drive their slot
                frame = collide([frame, frame])
            return [(tuple(ids), frame)]
        if inst == dxl_codec.INST_SYNC_WRITE and len(p) >= 4:
            self._sync_write(groups, p[0] | p[1] << 8, p[2] | p[3] << 8, p[4:])
        return []

    def _dxl_one(self, servo: SimServo, pkt: dxl_codec.Packet) -> bytes | None:
        """One servo's status packet for an instruction addressed to its ID (None: silent)."""
        inst, p, sid = pkt.instruction, pkt.params, pkt.id
        st = dxl_codec.encode_status
        err = servo.status_error()
        level = servo.peek("Status_Return_Level")
        if inst == dxl_codec.INST_PING:
            return st(sid, err, self._dxl_ping_params(servo))
        if inst == dxl_codec.INST_READ:
            if len(p) != 4:
                return st(sid, err | DXL_ERR_DATA_LENGTH)
            data = servo.read(p[0] | p[1] << 8, p[2] | p[3] << 8)
            if level < 1:
                return None
            return st(sid, err | 7) if data is None else st(sid, err, data)
        if inst == dxl_codec.INST_WRITE:
            res = self._write(servo, p[0] | p[1] << 8, p[2:]) if len(p) > 2 else None
            code = DXL_ERR_DATA_LENGTH if res is None else res.error
            return st(sid, err | code) if level >= 2 else None
        if inst == dxl_codec.INST_REBOOT:
            reply = st(sid, err)
            servo.reboot()
            return reply
        return st(sid, err | DXL_ERR_INSTRUCTION)

    @staticmethod
    def _dxl_ping_params(servo: SimServo) -> bytes:
        mn = servo.model.model_number
        return bytes([mn & 0xFF, mn >> 8, servo.model.firmware_version])

    def _sts(
        self, pkt: sts_codec.Packet, groups: dict[int, list[SimServo]]
    ) -> list[tuple[tuple[int, ...], bytes]]:
        """Answer one Feetech SCS/STS instruction packet (``groups``: the servos that hear it)."""
        inst, p = pkt.instruction, pkt.params
        st = sts_codec.encode_status
        if pkt.id != sts_codec.BROADCAST_ID:
            if pkt.id not in groups:
                return []
            self._hw_faults(groups, [pkt.id])
            answers = [self._sts_one(s, pkt) for s in groups[pkt.id]]
            return self._reply(pkt.id, [a for a in answers if a is not None])
        if inst == sts_codec.INST_PING:  # every servo answers, in ID order
            self._hw_faults(groups, sorted(groups))
            out = []
            for sid, group in sorted(groups.items()):
                out += self._reply(sid, [st(sid, s.status_error()) for s in group])
            return out
        if inst == sts_codec.INST_SYNC_READ and len(p) >= 2:
            ids = [i for i in p[2:] if i in groups]
            self._hw_faults(groups, ids)
            out = []
            for sid in ids:
                frames = []
                for s in groups[sid]:
                    data = s.read(p[0], p[1])
                    if data is not None:
                        frames.append(st(sid, s.status_error(), data))
                out += self._reply(sid, frames)
            return out
        if inst == sts_codec.INST_SYNC_WRITE and len(p) >= 2:
            self._sync_write(groups, p[0], p[1], p[2:])
        return []

    def _sts_one(self, servo: SimServo, pkt: sts_codec.Packet) -> bytes | None:
        """One servo's status packet for an instruction addressed to its ID (None: silent)."""
        inst, p, sid = pkt.instruction, pkt.params, pkt.id
        st = sts_codec.encode_status
        err = servo.status_error()
        if inst == sts_codec.INST_PING:
            return st(sid, err)
        if inst == sts_codec.INST_READ and len(p) == 2:
            data = servo.read(p[0], p[1])
            return None if data is None else st(sid, err, data)
        if inst == sts_codec.INST_WRITE and len(p) >= 2:
            res = self._write(servo, p[0], p[1:])
            return st(sid, err | res.error) if servo.peek("Response_Status_Level") >= 1 else None
        return None


def collide(frames: list[bytes]) -> bytes:
    """What the wire carries when several servos answer at once: each drives the line
    (a UART line idles high, so a 0 bit wins), each a byte time after the one before
    (their return delays never match to the bit). The client sees a garbled packet."""
    out = bytearray(b"\xff" * (max(map(len, frames)) + len(frames) - 1))
    for k, frame in enumerate(frames):
        for i, b in enumerate(frame):
            out[i + k] &= b
    return bytes(out)


def stop_on_sigterm() -> None:
    """Turn SIGTERM into :class:`Terminated` in this process, so that the ``finally``
    blocks run (the link is removed) instead of the process dying on the spot."""

    def handler(signum: int, frame: object) -> None:
        raise Terminated(f"signal {signum}")

    signal.signal(signal.SIGTERM, handler)


class Terminated(Exception):
    """SIGTERM arrived (see :func:`stop_on_sigterm`)."""


def run_emulator(
    config: EmulatorConfig, conn: multiprocessing.connection.Connection | None = None
) -> None:
    """Process entry point: open the pty, report its path on ``conn``, serve."""
    emu = None
    stop_on_sigterm()
    try:
        # The terminal's Ctrl-C is the parent's: it stops this process (SimBus.stop)
        # after its own safe stop has used the bus.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if config.wire_timed:
            _fine_timer_slack()
        emu = Emulator(config)
        path = emu.open_pty()
        gc.freeze()  # before "ready": see Emulator.serve
        if conn is not None:
            conn.send(("ready", config.link or path))
        emu.serve(conn)
    except Terminated:
        pass
    except Exception as exc:  # report start-up failures to the parent
        if conn is not None:
            with contextlib.suppress(Exception):
                conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        raise
    finally:
        if emu is not None:
            emu.close()


class SimBus:
    """Handle on an emulator process: start, control, stop.

    Use as a context manager; :attr:`path` is the stable link path to open::

        with SimBus(config) as sim:
            bus = FeetechBus(sim.path)

    Args:
        config: what to emulate. A link path in a temporary folder is chosen
            when ``config.link`` is None.
        start_timeout: seconds to wait for the readiness message.
    """

    def __init__(self, config: EmulatorConfig, *, start_timeout: float = 20.0) -> None:
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if config.link is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="robot_ik_sim_")
            config = EmulatorConfig(
                **{**config.__dict__, "link": str(Path(self._tmp.name) / "ttySIM0")}
            )
        self.config = config
        self.start_timeout = start_timeout
        self.path = ""
        self._proc: multiprocessing.process.BaseProcess | None = None
        self._conn: multiprocessing.connection.Connection | None = None

    @property
    def pid(self) -> int | None:
        """The emulator's process ID (None: not started)."""
        return None if self._proc is None else self._proc.pid

    def start(self) -> SimBus:
        """Start the emulator process and wait until its pty is open.

        Raises:
            EmulatorError: the process failed or did not report in time.
        """
        method = "fork" if sys.platform.startswith("linux") else "spawn"
        ctx: Any = multiprocessing.get_context(method)
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=run_emulator, args=(self.config, child), daemon=True, name="robot-ik-sim-bus"
        )
        self._proc.start()
        child.close()
        self._conn = parent
        try:
            if not parent.poll(self.start_timeout):
                raise EmulatorError(f"emulator did not start within {self.start_timeout} s")
            status, value = parent.recv()
        except EOFError:
            self.stop()
            raise EmulatorError("emulator process exited during start-up") from None
        except EmulatorError:
            self.stop()
            raise
        if status != "ready":
            self.stop()
            raise EmulatorError(f"emulator failed to start: {value}")
        self.path = value
        return self

    def _call(self, *msg: Any, timeout: float = 10.0) -> Any:
        if self._conn is None:
            raise EmulatorError("emulator is not running")
        self._conn.send(msg)
        if not self._conn.poll(timeout):
            raise EmulatorError(f"emulator did not answer {msg[0]!r} within {timeout} s")
        status, value = self._conn.recv()
        if status != "ok":
            raise EmulatorError(str(value))
        return value

    def unplug(self) -> None:
        """Close the pty (as pulling the USB cable); the link path disappears."""
        self._call("unplug")

    def replug(self) -> str:
        """Open a new pty behind the same link path; returns the new slave path."""
        return str(self._call("replug"))

    def set_faults(self, spec: str) -> None:
        """Replace the fault plan (see :mod:`robot_ik.drivers.sim.faults`)."""
        self._call("faults", spec)

    def raise_hardware_error(self, servo_id: int, bits: int) -> None:
        """Latch hardware-error ``bits`` on servo ``servo_id`` now."""
        self._call("hwerror", servo_id, bits)

    def reset(self) -> None:
        """All servos back to power-on state and initial positions; faults cleared."""
        self._call("faults", "")
        self._call("reset")

    def move(self, servo_id: int, ticks: float) -> None:
        """Move the shaft of ``servo_id`` by hand to ``ticks`` (before homing offset)."""
        self._call("move", servo_id, ticks)

    def reboot(self, servo_id: int) -> None:
        """Power-cycle servo ``servo_id`` (RAM to defaults, hardware error cleared)."""
        self._call("reboot", servo_id)

    def set_register(self, servo_id: int, name: str, value: int) -> None:
        """Set a register directly (the servo's own state, no access rules)."""
        self._call("set", servo_id, name, value)

    def state(self) -> dict[str, Any]:
        """Servo states (present, goal, torque, registers) and fault counters."""
        return dict(self._call("state"))

    def goals(self) -> dict[int, list[int]]:
        """Every ``Goal_Position`` value each servo was asked for, in order [ticks]."""
        return dict(self._call("goals"))

    def stop(self) -> None:
        """Stop the process (politely, then by force) and remove the temp folder."""
        if self._proc is not None:
            with contextlib.suppress(Exception):
                if self._conn is not None and self._proc.is_alive():
                    self._conn.send(("stop",))
            self._proc.join(5)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(5)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(5)
            self._proc = None
            if self.config.link:  # killed before it could clean up
                OwnedLink(self.config.link).clear_stale()
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> SimBus:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@contextlib.contextmanager
def sim_bus(config: EmulatorConfig, **kwargs: Any) -> Iterator[SimBus]:
    """Context manager form of :class:`SimBus` that always stops the process."""
    sim = SimBus(config, **kwargs)
    try:
        yield sim.start()
    finally:
        sim.stop()
