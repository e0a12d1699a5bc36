"""The servo-bus interface and its protocol logic.

:class:`ServoBus` is the one protocol-independent interface; it speaks
register names and ticks, never radians. :class:`DynamixelBus` and
:class:`FeetechBus` implement five small primitives on the vendor SDKs (ping,
read, write, sync read, sync write; see :mod:`~robot_ik.drivers.sdk_bus`);
everything else (register tables, value encoding, retries, timeouts,
status-error checks, torque off on close) lives here once. The errors are in
:mod:`~robot_ik.drivers.errors`, the retry policy and the reply timer in
:mod:`~robot_ik.drivers.retry`. A subclass may give the control loop's sync read
and sync write a fast path (``_fast_templates``, ``_fast_sync_read``,
``_fast_sync_write``, and ``_fast_write_read`` for both in one exchange): its
first try is made there, and a failed one is counted, classified and retried
here as any other.

Timeouts. Both SDKs wait for a reply ``bytes x byte time + 34 ms`` (twice a
16 ms USB latency timer plus 2 ms), whatever the baud rate, so one lost reply
costs a 1 Mbaud loop 35..50 ms. The bus instead gives the SDK's own port
handler a slack of the request's wire time, the servos' return delays and a
margin. By default (``timeout_margin="auto"``) the margin is learned from the
replies as TCP learns its retransmission timeout (RFC 6298, with Karn's rule):
the smoothed lateness of replies past their wire time plus four times its mean
deviation, at least 1 ms, doubled (to at least 2 ms) after each timeout. A
good adapter then loses only about a millisecond to a dropped reply. An FTDI
chip holds short replies up to its latency timer (16 ms by default): on Linux
the bus reads it when it opens the port (``/sys/bus/usb-serial/devices/
ttyUSB0/latency_timer``), warns with the command that sets it to 1 ms, and
keeps the margin above it; an adapter it cannot see into costs a few timeouts
before the margin has grown. A number fixes the margin [s]; ``None`` keeps the
SDK's own timeout.
"""

from __future__ import annotations

import contextlib
import logging
import termios
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from robot_ik.drivers.errors import (
    BusCorruptPacket,
    BusDisconnected,
    BusError,
    BusTimeout,
    EepromLocked,
    PortNotFound,
    ServoHardwareError,
)
from robot_ik.drivers.retry import ReplyTimer, RetryPolicy
from robot_ik.drivers.sync_packets import Replies
from robot_ik.drivers.tables import (
    Area,
    Register,
    ServoModel,
    model_by_name,
    model_by_number,
)
from robot_ik.drivers.usb_latency import latency_timer_path, usb_latency_timer
from robot_ik.errors import InputError, UnknownNameError

if TYPE_CHECKING:
    from robot_ik.drivers.calibration import TickScale
    from robot_ik.drivers.control_tick import TickPlan

log = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass(frozen=True)
class BusStats:
    """Counters of one bus since it was opened."""

    transactions: int
    retries: int
    timeouts: int
    corrupt: int
    reconnects: int


@dataclass(frozen=True)
class Plan:
    """A checked (register, ids) pair of :meth:`ServoBus.plan`, made once per pair.

    Attributes:
        register: the register, the same in every servo's table.
        ids: the servo IDs, checked, in the caller's order.
        label: for messages, ``"'Goal_Position' on ids=[1, 2]"``.
        fast: what the bus made for a fast path of this pair (its packet
            templates), or None.
    """

    register: Register
    ids: list[int]
    label: str
    fast: Any = None

    @property
    def read_what(self) -> str:
        """The sync read of this pair, for messages."""
        return f"sync read {self.label}"


class _Failure(Exception):
    """Internal: one failed try, classified."""

    def __init__(self, error: BusError, *, retry: bool, reconnect: bool = False) -> None:
        self.error = error
        self.retry = retry
        self.reconnect = reconnect


class ServoBus(ABC):
    """A serial bus of servos, in ticks and register names.

    Subclasses implement the ``_sdk_*`` primitives on a vendor SDK. The public
    methods validate input, pick the register from each servo's table, encode
    and decode values, check every status byte, and retry.

    Args:
        port: serial device path (``/dev/ttyUSB0``, a pty or a link to one).
        baudrate: [bit/s].
        retries: retries per transaction (at least 2 recommended).
        retry_policy: full policy; overrides ``retries``.
        models: servo ID -> model name, for servos not pinged yet.
        timeout_margin: margin over the expected reply time [s] before a
            transaction counts as timed out: ``"auto"`` learns it from the
            replies (:class:`ReplyTimer`), a number fixes it, None keeps the
            SDK's own fixed timeout (about 34 ms of slack).
        return_delay: the servos' return delay [s] assumed in the timeout
            until it has been read from a servo.
    """

    protocol: str = ""
    default_model: str = ""
    #: Timeout margin [s] while scanning (ping of absent IDs is expected to time out).
    scan_margin: float = 0.01

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 1_000_000,
        retries: int = 2,
        retry_policy: RetryPolicy | None = None,
        models: Mapping[int, str] | None = None,
        timeout_margin: float | str | None = "auto",
        return_delay: float = 0.0005,
    ) -> None:
        self.port = port
        self.baudrate = int(baudrate)
        self.retry_policy = retry_policy or RetryPolicy(retries=retries)
        if isinstance(timeout_margin, str) and timeout_margin != "auto":
            raise InputError(
                f"timeout_margin must be 'auto', a number of seconds or None; got "
                f"{timeout_margin!r}"
            )
        self.timeout_margin = timeout_margin
        self.reply_timer = ReplyTimer()
        self.return_delay = float(return_delay)
        self._models: dict[int, ServoModel] = {}
        # (register, ids) -> checked ids and register, for the control-loop calls.
        self._plans: dict[tuple[str, tuple[int, ...]], Plan] = {}
        self._plan_epoch = 0  # counts the starts over of the plans (tick plans compare it)
        self._position_ticks: dict[tuple[int, ...], TickPlan | None] = {}
        for sid, name in (models or {}).items():
            self._learn_model(self._check_id(sid), model_by_name(name))
        self._open = False
        self._needs_reopen = False
        self._torque_ids: set[int] = set()
        self._stats = {"transactions": 0, "retries": 0, "timeouts": 0, "corrupt": 0}
        self._stats["reconnects"] = 0

    # -- primitives (vendor SDK) ------------------------------------------
    @abstractmethod
    def _sdk_open(self) -> None:
        """Open the port through the SDK (raise serial/OS errors as they come)."""

    @abstractmethod
    def _sdk_close(self) -> None:
        """Close the port."""

    @abstractmethod
    def _sdk_set_slack(self, slack_ms: float | None, margin_ms: float = 0.0) -> None:
        """Slack [ms] the SDK port handler adds to a reply's wire time (None: SDK
        default), of which ``margin_ms`` is margin rather than wire time."""

    def _sdk_reply_lateness(self) -> float | None:
        """Lateness [s] of the reply awaited since the last ``_sdk_set_slack``, past
        its wire time, or None (no reply awaited, or not known); each exchange
        answers once."""
        return None

    def _sdk_forget_reply(self) -> None:
        """Forget the reply awaited last: the next lateness is of a new exchange."""
        self._sdk_reply_lateness()

    @abstractmethod
    def _sdk_ping(self, sid: int) -> tuple[int, int, int]:
        """(model number, result, status error byte)."""

    @abstractmethod
    def _sdk_read(self, sid: int, address: int, size: int) -> tuple[bytes, int, int]:
        """(data, result, status error byte)."""

    @abstractmethod
    def _sdk_write(self, sid: int, address: int, data: bytes) -> tuple[int, int]:
        """(result, status error byte)."""

    @abstractmethod
    def _sdk_sync_read(
        self, address: int, size: int, ids: list[int]
    ) -> tuple[dict[int, tuple[bytes, int]], int]:
        """({id: (data, status error byte)}, result of the first failure or success)."""

    @abstractmethod
    def _sdk_sync_write(self, address: int, size: int, data: dict[int, bytes]) -> int:
        """Result of a sync write (no replies)."""

    @abstractmethod
    def _result_kind(self, result: int) -> str:
        """``"ok"``, ``"timeout"``, ``"corrupt"`` or ``"other"`` for an SDK result code."""

    @abstractmethod
    def _result_text(self, result: int) -> str:
        """The SDK's description of a result code."""

    @abstractmethod
    def _status_problem(self, sid: int, error: int, what: str) -> BusError | None:
        """The error a status byte stands for (None when clean)."""

    # Wire sizes [bytes] of frames, for timeouts and benchmarks.
    @staticmethod
    @abstractmethod
    def request_size(n_params: int) -> int:
        """Bytes on the wire of an instruction packet with ``n_params`` parameters."""

    @staticmethod
    @abstractmethod
    def status_size(n_data: int) -> int:
        """Bytes on the wire of a status packet carrying ``n_data`` data bytes."""

    # -- lifecycle ----------------------------------------------------------
    def open(self) -> ServoBus:
        """Open the serial port.

        Raises:
            PortNotFound: the port does not exist or cannot be opened.
        """
        try:
            self._sdk_open()
        except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
            raise PortNotFound(self.port, str(getattr(exc, "strerror", None) or exc)) from None
        self._open = True
        self._needs_reopen = False
        latency = usb_latency_timer(self.port)
        if latency is not None and latency > 1:
            log.warning(
                "%s: the USB adapter's latency timer is %d ms, so replies can come %d ms "
                "late and a control loop runs slowly; for a fast bus: "
                "echo 1 | sudo tee %s",
                self.port,
                latency,
                latency,
                latency_timer_path(self.port),
            )
            self.reply_timer.expect_latency(latency / 1000)
        return self

    def close(self) -> None:
        """Disable torque on every servo this bus enabled or knows, then close the port."""
        if not self._open:
            return
        ids = sorted(self._torque_ids | set(self._models))
        for sid in ids if not self._needs_reopen else []:
            try:
                self.set_torque([sid], False)
            except BusError as exc:  # still try the others, still close the port
                log.warning("could not disable torque on id %s: %s", sid, exc)
        with contextlib.suppress(Exception):
            self._sdk_close()
        self._open = False

    def __enter__(self) -> ServoBus:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stats(self) -> BusStats:
        """Transaction, retry, timeout, corrupt and reconnect counters."""
        return BusStats(**self._stats)

    # -- helpers ------------------------------------------------------------
    @staticmethod
    def _check_id(sid: int) -> int:
        if isinstance(sid, bool) or not isinstance(sid, int) or not 0 <= sid <= 252:
            raise InputError(f"servo id {sid!r} outside 0..252")
        return sid

    def _learn_model(self, sid: int, model: ServoModel) -> None:
        """Record servo ``sid``'s register table (from a ping or the caller)."""
        self._models[sid] = model
        self._plans.clear()
        self._plan_epoch += 1

    def _learn_model_number(self, sid: int, number: int) -> None:
        """Record the table of the model servo ``sid`` answered a ping with (unknown
        models keep the bus default)."""
        with contextlib.suppress(UnknownNameError):
            self._learn_model(sid, model_by_number(self.protocol, number))

    def plan(self, register: str, ids: Iterable[int]) -> Plan:
        """Checked ids and the register for ``register`` on ``ids``, cached (a control
        loop asks for the same ones at every tick; a ping that learns a servo's
        model starts over)."""
        key = (register, ids if isinstance(ids, tuple) else tuple(ids))
        plan = self._plans.get(key)
        if plan is None:
            id_list = self._ids(key[1])
            reg = self._register(register, id_list)
            label = f"{register!r} on ids={id_list}"
            plan = Plan(reg, id_list, label, self._fast_templates(reg, id_list))
            if len(self._plans) >= 256:
                self._plans.clear()
            self._plans[key] = plan
        return plan

    def _fast_templates(self, register: Register, ids: list[int]) -> Any:
        """A subclass's precomputed packets for a fast path of ``register`` on ``ids``
        (:attr:`Plan.fast`); None: none."""
        return None

    def model_of(self, sid: int) -> ServoModel:
        """The register table of servo ``sid`` (pinged, given, or the bus default)."""
        return self._models.get(sid) or model_by_name(self.default_model)

    def _register(self, name: str, ids: Iterable[int]) -> Register:
        """The register ``name``, the same in the tables of all ``ids``."""
        regs = {sid: self.model_of(sid).register(name) for sid in ids}
        first = next(iter(regs.values()))
        for sid, reg in regs.items():
            if (reg.address, reg.size) != (first.address, first.size):
                raise InputError(
                    f"register {name} differs between the servos {sorted(regs)} "
                    f"(servo {sid}: address {reg.address}, size {reg.size}); read them apart"
                )
        return first

    def _ids(self, ids: Iterable[int]) -> list[int]:
        out = [self._check_id(i) for i in ids]
        if not out:
            raise InputError("no servo ids given")
        if len(set(out)) != len(out):
            raise InputError(f"duplicate servo ids in {out}")
        return out

    @property
    def margin(self) -> float | None:
        """The reply-timeout margin in use now [s] (None: the SDK's own timeout)."""
        if self.timeout_margin == "auto":
            return self.reply_timer.margin
        return None if self.timeout_margin is None else float(self.timeout_margin)

    def _arm_timeout(self, request_params: int, replies: int) -> None:
        margin = self.margin
        if margin is None:
            self._sdk_set_slack(None)
            return
        byte_ms = 10_000.0 / self.baudrate
        wire = self.request_size(request_params) * byte_ms + replies * self.return_delay * 1000
        self._sdk_set_slack(wire + margin * 1000, margin * 1000)

    def _transact(self, what: str, fn: Callable[[], T], *, first: BaseException | None = None) -> T:
        """Run one transaction ``fn`` with the retry policy.

        ``fn`` raises :class:`_Failure` for a failed try. Disconnects trigger a
        reopen of the port before the next try. ``first``: the first try was made
        already (on a fast path) and failed with this; ``fn`` makes the retries.
        """
        if not self._open:
            raise BusError(f"bus on {self.port} is not open; use 'with bus:' or bus.open()")
        policy = self.retry_policy
        last = None if first is None else self._failed(what, first, 0)
        for attempt in range(0 if first is None else 1, policy.retries + 1):
            if attempt:
                self._stats["retries"] += 1
                if not isinstance(last, BusTimeout):  # a timeout has waited its margin
                    time.sleep(policy.delays()[attempt - 1])
            self._stats["transactions"] += 1
            try:
                if self._needs_reopen:
                    self._reopen()
                self._sdk_forget_reply()  # of earlier transactions
                out = fn()
                late = self._sdk_reply_lateness()
                if attempt == 0 and late is not None:  # Karn: no sample from a retry
                    self.reply_timer.observe(late)
                return out
            except (_Failure, OSError, termios.error, PortNotFound) as exc:
                last = self._failed(what, exc, attempt)
        tries = policy.retries + 1
        assert last is not None
        raise type(last)(f"{last} (after {tries} {'try' if tries == 1 else 'tries'})") from None

    def _failed(self, what: str, exc: BaseException, attempt: int) -> BusError:
        """Count and classify the failure of one try; raise it if it is not retried."""
        if isinstance(exc, _Failure):
            if isinstance(exc.error, BusTimeout):
                self._stats["timeouts"] += 1
                self.reply_timer.timed_out()
            elif isinstance(exc.error, BusCorruptPacket):
                self._stats["corrupt"] += 1
            if not exc.retry:
                raise exc.error from None
            log.debug("%s failed (try %d): %s", what, attempt + 1, exc.error)
            return exc.error
        if isinstance(exc, PortNotFound):
            return BusDisconnected(f"{what}: serial port {self.port} is gone ({exc})")
        if isinstance(exc, OSError | termios.error):  # serial.SerialException: port gone
            self._needs_reopen = True
            log.debug("%s: port lost: %s", what, exc)
            return BusDisconnected(f"{what}: serial port {self.port} lost ({exc})")
        raise exc

    def _reopen(self) -> None:
        with contextlib.suppress(Exception):
            self._sdk_close()
        try:
            self._sdk_open()
        except (OSError, ValueError) as exc:
            raise PortNotFound(self.port, str(getattr(exc, "strerror", None) or exc)) from None
        self._needs_reopen = False
        self._stats["reconnects"] += 1
        log.info("reopened %s", self.port)

    def _fail(self, result: int, what: str) -> _Failure:
        kind = self._result_kind(result)
        text = f"{what}: {self._result_text(result)}"
        if kind == "timeout":
            return _Failure(BusTimeout(text), retry=True)
        if kind == "corrupt":
            return _Failure(BusCorruptPacket(text), retry=True)
        return _Failure(BusError(text), retry=True)

    def _check_status(self, sid: int, error: int, what: str, *, allow_hw: bool = False) -> None:
        problem = self._status_problem(sid, error, what)
        if problem is None:
            return
        if allow_hw and isinstance(problem, ServoHardwareError):
            log.warning("%s: %s", what, problem)
            return
        raise _Failure(problem, retry=False)

    # -- public API ---------------------------------------------------------
    def ping(self, sid: int) -> int:
        """Model number of servo ``sid``; learns its register table.

        Raises:
            BusTimeout: no answer after the retries.
        """
        self._check_id(sid)
        what = f"ping id {sid}"

        def go() -> int:
            self._arm_timeout(0, 1)
            number, result, error = self._sdk_ping(sid)
            if self._result_kind(result) != "ok":
                raise self._fail(result, what)
            self._check_status(sid, error, what)
            return number

        number = self._transact(what, go)
        self._learn_model_number(sid, number)
        return number

    def scan(self, ids: Iterable[int] | None = None) -> dict[int, int]:
        """Ping ``ids`` (default 0..252) once each; ``{id: model number}`` of the answers.

        Scanning does not retry: a silent ID is simply absent.
        """
        saved_policy, saved_margin = self.retry_policy, self.timeout_margin
        saved_timer = self.reply_timer.margin
        self.retry_policy = RetryPolicy(retries=0)
        margin = self.margin
        if margin is not None:  # not time-critical: allow for a slow OS
            self.timeout_margin = max(margin, self.scan_margin)
        found: dict[int, int] = {}
        try:
            for sid in range(253) if ids is None else ids:
                try:
                    found[sid] = self.ping(sid)
                except (BusTimeout, BusCorruptPacket):
                    continue
        finally:
            # absent IDs time out by design: they do not back the reply timer off
            self.retry_policy, self.timeout_margin = saved_policy, saved_margin
            self.reply_timer.settle(saved_timer)
        return found

    def read(self, register: str, ids: Iterable[int]) -> dict[int, int]:
        """Read ``register`` of each servo with one sync read; ``{id: value}``.

        Raises:
            UnknownNameError: no such register in a servo's table.
            BusTimeout, BusCorruptPacket: after the retries.
            ServoHardwareError: a servo flags a hardware error.
        """
        plan = self.plan(register, ids)
        first: BaseException | None = None
        if plan.fast is not None and self._open and not self._needs_reopen:
            try:
                out = self._fast_sync_read(plan)
            except (_Failure, OSError, termios.error) as exc:
                first = exc  # the first try: _transact counts it and retries
            else:
                if out is not None:
                    return out
        return self._transact(plan.read_what, lambda: self._read_retry(plan), first=first)

    def _read_retry(self, plan: Plan) -> dict[int, int]:
        """One try of the sync read of ``plan`` after the first (fast path, else the SDK)."""
        out = None if plan.fast is None else self._fast_sync_read(plan, retry=True)
        if out is not None:
            return out
        reg, id_list = plan.register, plan.ids
        self._arm_timeout(4 + len(id_list), len(id_list))
        data, result = self._sdk_sync_read(reg.address, reg.size, id_list)
        return self._sync_read_values(plan, data, result, plan.read_what)

    def write_read(
        self,
        write_register: str,
        values: Mapping[int, int],
        read_register: str,
        ids: Iterable[int],
    ) -> dict[int, int]:
        """Sync write ``values`` (``{id: value}``) to ``write_register`` and sync read
        ``read_register`` of ``ids``: a control loop's tick as one transaction.

        On the fast path both packets go out in one ``write`` (the Sync Write has
        no reply; the servos take the Sync Read right behind it) and the replies
        come in one wait. A failed try is retried whole (a goal written twice is
        the same goal). Without a fast path: :meth:`write`, then :meth:`read`.

        Returns:
            ``{id: value}`` of ``read_register``.

        Raises:
            InputError: a value outside the register's range, a read-only or
                EEPROM register (nothing is sent).
            BusTimeout, BusCorruptPacket: after the retries.
            ServoHardwareError: a servo flags a hardware error.
        """
        wplan, ints, wire = self._sync_write_args(write_register, values)
        return self._write_read_plans(wplan, ints, wire, self.plan(read_register, ids))

    def _write_read_plans(
        self,
        wplan: Plan,
        ints: list[int],
        wire: list[int],
        rplan: Plan,
        *,
        first_try: Callable[[], dict[int, int] | None] | None = None,
    ) -> dict[int, int]:
        """:meth:`write_read` of checked plans and values (``wire``: as
        :meth:`Register.to_wire` gave them); ``first_try``: the first try, in place of
        :meth:`_fast_write_read` (a compiled tick handing over what it started)."""
        first: BaseException | None = None
        if first_try is not None or (wplan.fast is not None and rplan.fast is not None):
            try:
                if first_try is not None:
                    out = first_try()
                elif self._open and not self._needs_reopen:
                    out = self._fast_write_read(wplan, wire, rplan)
                else:
                    out = None
            except (_Failure, OSError, termios.error) as exc:
                first = exc  # the first try: _transact counts it and retries
            else:
                if out is not None:
                    return out
        if first is None:  # no fast path now: the two transactions
            self._sync_write(wplan, ints, wire)
            return self.read(rplan.register.name, rplan.ids)

        def go() -> dict[int, int]:
            out = self._fast_write_read(wplan, wire, rplan, retry=True)
            if out is not None:
                return out
            self._sync_write(wplan, ints, wire)
            return self._read_retry(rplan)

        return self._transact(f"sync write {wplan.label}, {rplan.read_what}", go, first=first)

    # -- the control loop's tick as one compiled call ---------------------------
    @property
    def plan_epoch(self) -> int:
        """How often the bus has started its plans over (a ping learned a model): a
        :class:`~robot_ik.drivers.control_tick.TickPlan` of an older epoch is stale."""
        return self._plan_epoch

    def tick_plan(
        self,
        write_register: str,
        read_register: str,
        ids: Iterable[int],
        *,
        scale: TickScale | None = None,
    ) -> TickPlan | None:
        """The plan of a control tick (:meth:`tick`, :meth:`try_tick`): ``write_register``
        sync written, ``read_register`` of ``ids`` sync read, in radians through
        ``scale`` or in ticks. Made once (it compiles the kernel, or loads it from
        numba's cache, the first time in a process); None where this bus has no
        compiled path (the tick then runs :meth:`write_read`).

        Raises:
            UnknownNameError: no such register in a servo's table.
            InputError: bad ids; ``write_register`` not a writable RAM register.
        """
        return None

    def try_tick(self, tick: TickPlan, goals: Sequence[float] | np.ndarray) -> np.ndarray | None:
        """One control tick of ``tick`` on the compiled path: ``goals`` (one per id;
        [rad] with a tick scale, else [ticks]) written, the positions read back (same
        units), as :meth:`write_read` would, failures retried as there. None when the
        compiled path did not run (nothing was sent: no descriptor, a stale plan, a
        goal outside its range, a packet that needs byte stuffing...): the caller
        takes the Python path, which refuses bad goals with its typed error."""
        return None

    def tick(self, tick: TickPlan, goals: Sequence[float] | np.ndarray) -> np.ndarray:
        """One control tick (:meth:`try_tick`; else :meth:`write_read` of the same goals).

        Returns:
            The positions read, one per id of ``tick`` ([rad] with a tick scale, else
            [ticks], int64).

        Raises:
            InputError: not one goal per id; a goal outside its register's range.
            CommandOutOfRange: with a tick scale, a goal outside its calibrated range.
            BusTimeout, BusCorruptPacket: after the retries.
        """
        out = self.try_tick(tick, goals)
        if out is not None:
            return out
        values = np.asarray(goals, dtype=float).reshape(-1)
        if values.size != len(tick.ids):
            raise InputError(
                f"a tick of ids {list(tick.ids)} needs {len(tick.ids)} goals, got {values.size}"
            )
        ticks = tick.scale.to_ticks(values) if tick.scale is not None else [int(v) for v in values]
        got = self.write_read(
            tick.write.name, dict(zip(tick.ids, ticks, strict=True)), tick.read.name, tick.ids
        )
        present = [got[sid] for sid in tick.ids]
        return (
            tick.scale.to_rad(present)
            if tick.scale is not None
            else np.array(present, dtype=np.int64)
        )

    def _sync_write_args(
        self, register: str, values: Mapping[int, int]
    ) -> tuple[Plan, list[int], list[int]]:
        """The plan, values and wire values of a sync write of ``values`` to a RAM
        register, every value checked (nothing is sent)."""
        plan = self._loop_write_plan(register, values)
        ints = [int(values[sid]) for sid in plan.ids]
        return plan, ints, plan.register.to_wire(ints)

    def _loop_write_plan(self, register: str, ids: Iterable[int]) -> Plan:
        """The plan of a control loop's sync write of ``register`` on ``ids``.

        Raises:
            InputError: ``register`` is not a writable RAM register.
        """
        plan = self.plan(register, ids)
        reg = plan.register
        if reg.access != "RW" or reg.area is not Area.RAM:
            raise InputError(
                f"register {register} cannot be sync written in a control loop: "
                f"{'read-only' if reg.access != 'RW' else 'EEPROM'}; a writable RAM "
                "register (Goal_Position, ...) can"
            )
        return plan

    def _fast_write_read(
        self, wplan: Plan, wire: list[int], rplan: Plan, *, retry: bool = False
    ) -> dict[int, int] | None:
        """One try of :meth:`write_read` on a subclass's fast path (the sync write of
        ``wire`` and the sync read of ``rplan`` in one exchange); None: no fast path
        now (no try made). As :meth:`_fast_sync_read` otherwise."""
        return None

    def _sync_read_values(
        self, plan: Plan, data: Replies, result: int, what: str
    ) -> dict[int, int]:
        """``{id: value}`` of one try's replies ``data`` and SDK ``result``; raises the
        failure (a status error first: it is never dropped, even when another reply
        failed)."""
        for sid, (_, error) in data.items():
            if error:
                self._check_status(sid, error, what)
        if self._result_kind(result) != "ok":
            raise self._fail(result, what)
        if len(data) != len(plan.ids):
            missing = [i for i in plan.ids if i not in data]
            raise _Failure(BusTimeout(f"{what}: no reply from ids {missing}"), retry=True)
        decode = plan.register.decode
        return {sid: decode(data[sid][0]) for sid in plan.ids}

    def _fast_sync_read(self, plan: Plan, *, retry: bool = False) -> dict[int, int] | None:
        """One try of the sync read of ``plan`` on a subclass's fast path; None: no fast
        path now (no try made). Failures raise as a primitive's do. The first try
        counts itself as a transaction and gives the reply timer its sample; a
        ``retry`` (inside :meth:`_transact`) does neither."""
        return None

    def _fast_sync_write(self, plan: Plan, wire: list[int]) -> bool:
        """One try of a sync write of ``wire`` (:meth:`Register.to_wire` values, in
        ``plan.ids`` order) on a subclass's fast path, counted as a transaction;
        False: no fast path now (no try made)."""
        return False

    def read_one(self, register: str, sid: int, *, allow_hw: bool = False) -> int:
        """Read ``register`` of one servo with a plain READ instruction.

        ``allow_hw``: log a hardware-error status instead of raising it.
        """
        self._check_id(sid)
        reg = self.model_of(sid).register(register)
        what = f"read {register!r} on id {sid}"

        def go() -> int:
            self._arm_timeout(4, 1)
            data, result, error = self._sdk_read(sid, reg.address, reg.size)
            if self._result_kind(result) != "ok":
                raise self._fail(result, what)
            self._check_status(sid, error, what, allow_hw=allow_hw)
            return reg.decode(data)

        return self._transact(what, go)

    def write(
        self,
        register: str,
        values: Mapping[int, int],
        *,
        sync: bool | None = None,
        allow_hw: bool = False,
    ) -> None:
        """Write ``register`` of each servo: ``{id: value}``.

        RAM registers of several servos go in one sync write (no replies);
        EEPROM registers are written one servo at a time with a reply, and only
        while that servo's torque is off.

        Raises:
            InputError: value outside the register's range, read-only register.
            EepromLocked: EEPROM register while torque is on.
            ServoRejected: the servo refused the write.
        """
        plan = self.plan(register, values)
        reg, id_list = plan.register, plan.ids
        if reg.access != "RW":
            raise InputError(f"register {register} is read-only")
        ints = [int(values[sid]) for sid in id_list]
        wire = reg.to_wire(ints)  # checks every value
        use_sync = (len(id_list) > 1 and reg.area is Area.RAM) if sync is None else sync
        if use_sync and reg.area is Area.RAM:
            self._sync_write(plan, ints, wire)
            return
        encoded = {sid: reg.encode(v) for sid, v in zip(id_list, ints, strict=True)}
        if reg.area is Area.EEPROM:
            torque = self.read("Torque_Enable", id_list)
            on = [sid for sid, t in torque.items() if t]
            if on:
                raise EepromLocked(
                    f"cannot write EEPROM register {register} on ids {on}: torque is on; "
                    "disable torque first (set_torque(ids, False))"
                )
        if use_sync:
            self._sync_write(plan, ints, wire)
            return
        for sid in id_list:
            what = f"write {register!r}={reg.decode(encoded[sid])} on id {sid}"

            def go_one(sid: int = sid, what: str = what) -> None:
                self._arm_timeout(2 + reg.size, 1)
                result, error = self._sdk_write(sid, reg.address, encoded[sid])
                if self._result_kind(result) != "ok":
                    raise self._fail(result, what)
                self._check_status(sid, error, what, allow_hw=allow_hw)

            self._transact(what, go_one)

    def _sync_write(self, plan: Plan, values: list[int], wire: list[int]) -> None:
        """One sync write of ``values`` in ``plan.ids`` order (``wire``: as
        :meth:`Register.to_wire` gave them, checked), retried."""
        first: BaseException | None = None
        if plan.fast is not None and self._open and not self._needs_reopen:
            try:
                if self._fast_sync_write(plan, wire):
                    return
            except (_Failure, OSError, termios.error) as exc:
                first = exc  # the first try: _transact counts it and retries
        reg, what = plan.register, f"sync write {plan.label}"
        encoded = {sid: reg.encode(v) for sid, v in zip(plan.ids, values, strict=True)}

        def go_sync() -> None:
            result = self._sdk_sync_write(reg.address, reg.size, encoded)
            if self._result_kind(result) != "ok":
                raise self._fail(result, what)

        self._transact(what, go_sync, first=first)

    def sync_read_positions(self, ids: Iterable[int]) -> dict[int, int]:
        """``Present_Position`` of each servo [ticks]."""
        return self.read("Present_Position", ids)

    def sync_write_positions(self, goals: Mapping[int, int]) -> None:
        """Sync write ``Goal_Position`` [ticks]: ``{id: ticks}``."""
        self.write("Goal_Position", goals, sync=True)

    def sync_write_read_positions(
        self, goals: Mapping[int, int], ids: Iterable[int]
    ) -> dict[int, int]:
        """Sync write ``Goal_Position`` [ticks] (``{id: ticks}``) and read
        ``Present_Position`` of ``ids`` [ticks] in one transaction (:meth:`write_read`).

        When the goals are for ``ids``, in that order, the tick is the compiled one
        (:meth:`try_tick`, a plan kept per ids); anything it does not take goes the
        Python path, with the same errors."""
        key = ids if isinstance(ids, tuple) else tuple(ids)
        tick = self._position_ticks.get(key)
        if tick is None or tick.epoch != self._plan_epoch:
            tick = self._position_tick(key)
        if tick is not None and tuple(goals) == key:
            try:
                out = self.try_tick(tick, [goals[sid] for sid in key])
            except (OverflowError, TypeError, ValueError):  # not an int64: Python refuses it
                out = None
            if out is not None:
                return dict(zip(key, out.tolist(), strict=True))
        return self.write_read("Goal_Position", goals, "Present_Position", ids)

    def _position_tick(self, ids: tuple[int, ...]) -> TickPlan | None:
        """The tick plan of :meth:`sync_write_read_positions` on ``ids`` (None: none)."""
        if len(self._position_ticks) >= 16:
            self._position_ticks.clear()
        try:
            tick = self.tick_plan("Goal_Position", "Present_Position", ids)
        except (InputError, UnknownNameError):  # the Python path names the problem
            return None
        self._position_ticks[ids] = tick
        return tick

    def set_torque(self, ids: Iterable[int], enabled: bool) -> None:
        """Enable or disable torque on ``ids`` (one write with reply per servo)."""
        id_list = self._ids(ids)
        # Turning torque off is the safe action: it goes through a hardware error.
        self.write(
            "Torque_Enable",
            {sid: int(bool(enabled)) for sid in id_list},
            sync=False,
            allow_hw=not enabled,
        )
        if enabled:
            self._torque_ids.update(id_list)
        else:
            self._torque_ids.difference_update(id_list)

    def read_hardware_errors(self, ids: Iterable[int]) -> dict[int, int]:
        """Hardware-error bits of each servo (0 = none), without raising on them."""
        return {
            sid: self.read_one(self.model_of(sid).hardware_error_register, sid, allow_hw=True)
            for sid in self._ids(ids)
        }

    def info(self) -> dict[str, Any]:
        """Port, baud rate and known servos (for logs and the CLI)."""
        return {
            "port": self.port,
            "baudrate": self.baudrate,
            "protocol": self.protocol,
            "servos": {sid: m.name for sid, m in sorted(self._models.items())},
        }
