"""The fixed-rate teleoperation loop: newest frame → retarget → safety → bus.

Each tick (default 200 Hz, deadlines on the monotonic clock, no drift; a stream
frame that arrives between deadlines is acted on at once):

1. :class:`Schedule`: wait for the tick,
2. :class:`FrameIntake`: take the newest frame of the source (older ones are
   dropped and counted as stale by the source) and turn it into a wanted
   configuration (the *targeter*: a retargeter, or a leader arm mapping),
   warm-started from the last command; frames the targeter refuses are counted,
3. :class:`StateMachine`: what to want this tick,
4. pass it through the :class:`~robot_ik.teleop.safety.SafetyFilter`,
5. :class:`BusLink`: write the goals with one sync write, read present positions
   back every ``read_every`` ticks, and apply the :class:`BusFaults` policy,
6. record the tick (and hand it to an observer).

States: ``start`` (move from the present pose to the first target at
``start_velocity``, never a jump), ``track``, ``hold`` (no usable frame for
``hold_after`` [s]: keep the last command), ``safe`` (none for ``safe_after``
[s]: move slowly to the safe pose, or disable torque and stop, by
``on_timeout``), ``stopped``. The loop stops safely (holding the last safe
command) on :meth:`TeleopController.stop` (Ctrl-C / SIGTERM handlers call it),
on a servo hardware error, on a bus fault that persists for ``max_bus_faults``
consecutive ticks after the bus's own retries, or when ``duration`` /
``max_ticks`` is reached; :class:`TeleopReport` says why.

The loop knows nothing of protocols or ticks: the bus it drives is a
:class:`JointIO` (radians in, radians out), which the drivers' ``JointBus``
provides on top of a servo bus and its calibration.
"""

from __future__ import annotations

import enum
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from robot_ik.errors import InputError, RobotIKError
from robot_ik.robot import Robot, joint_vector
from robot_ik.teleop.safety import Intervention, SafetyFilter
from robot_ik.teleop.telemetry import STATE_NAMES, Recorder, TeleopStats, percentile

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


class JointIO(Protocol):
    """What the loop needs of a bus, in joint space ([rad] or [m])."""

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    def read_positions(self) -> FloatArray:
        """Present joint values, in ``joint_names`` order."""
        ...

    def write_goals(self, q: FloatArray) -> None:
        """Goal joint values, in ``joint_names`` order (one sync write)."""
        ...

    def set_torque(self, enabled: bool) -> None:
        """Enable or disable the torque of every servo."""
        ...


class SourceFrame(Protocol):
    """What the loop needs of a source frame."""

    @property
    def seq(self) -> int: ...

    @property
    def received_at(self) -> float | None: ...


class FrameSource(Protocol):
    """A source of frames: a stream receiver, a leader arm ..."""

    def latest(self) -> SourceFrame | None:
        """The newest frame, or None before the first one."""
        ...


class Targeter(Protocol):
    """Maps a frame (of whatever type its source makes) to a wanted configuration
    (nq,) and its residual [m]."""

    def __call__(self, frame: Any, q_prev: FloatArray) -> tuple[FloatArray, float]: ...


class State(enum.IntEnum):
    """Loop state (index into ``STATE_NAMES``)."""

    START = 0
    TRACK = 1
    HOLD = 2
    SAFE = 3
    STOPPED = 4


class FaultPolicy(enum.Enum):
    """What the watchdog does after ``safe_after`` without frames."""

    SAFE_POSE = "safe_pose"
    TORQUE_OFF = "torque_off"


@dataclass(frozen=True)
class TeleopConfig:
    """Settings of the loop.

    Attributes:
        rate: control rate [Hz].
        hold_after: no new frame for this long [s] → hold.
        safe_after: no new frame for this long [s] → ``on_timeout``.
        on_timeout: ``"safe_pose"`` (move slowly to ``safe_pose``) or ``"torque_off"``.
        safe_pose: ``{joint: value}`` of the safe pose (default: the model's reference pose).
        start_velocity: speed limit [rad/s] while moving to the first target or the safe pose.
        read_every: read present positions every N ticks (0: never); with
            ``wake_on_frame``, on the scheduled ticks rather than right after a frame.
        max_bus_faults: consecutive ticks with a bus error (after retries) that stop the loop.
        duration: stop after this long [s] (None: run until stopped).
        max_ticks: stop after this many ticks (None: no limit).
        wake_on_frame: when the source has a ``new_frame`` event (a stream receiver),
            run a tick as soon as a frame arrives instead of waiting for the next
            deadline, then count the period from there: the latency from arrival to
            bus write is the processing time, not up to a period of waiting. Without
            frames the loop still ticks at ``rate``.
        extrapolate: on ticks between frames, continue the target's velocity (from
            the last two frames) for up to one frame interval, so the goals the
            servos get are smooth at the loop rate rather than a staircase at the
            mocap rate.
    """

    rate: float = 200.0
    hold_after: float = 0.1
    safe_after: float = 1.0
    on_timeout: str = "safe_pose"
    safe_pose: dict[str, float] | None = None
    start_velocity: float = 0.5
    read_every: int = 1
    max_bus_faults: int = 3
    duration: float | None = None
    max_ticks: int | None = None
    wake_on_frame: bool = True
    extrapolate: bool = True

    def __post_init__(self) -> None:
        for name in ("rate", "hold_after", "safe_after", "start_velocity"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number, got {v}")
        if self.safe_after < self.hold_after:
            raise InputError(
                f"safe_after ({self.safe_after} s) must not be shorter than hold_after "
                f"({self.hold_after} s)"
            )
        valid = [p.value for p in FaultPolicy]
        if self.on_timeout not in valid:
            raise InputError(f"unknown on_timeout {self.on_timeout!r}; valid: {', '.join(valid)}")
        if self.read_every < 0:
            raise InputError(f"read_every must be >= 0 (0: never read back), got {self.read_every}")
        if self.max_bus_faults < 1:
            raise InputError(f"max_bus_faults must be >= 1, got {self.max_bus_faults}")
        if self.duration is not None and not (np.isfinite(self.duration) and self.duration > 0):
            raise InputError(f"duration must be a positive number of seconds, got {self.duration}")


@dataclass(frozen=True)
class Tick:
    """What one tick did, for an observer (a live viewer).

    Attributes:
        t: time since the loop started [s].
        state: the loop state.
        q: ``(nq,)`` the full commanded configuration [rad] (a new array every tick).
        q_present: joint values read back from the bus [rad] (bus joint order), or None.
        latency: frame arrival to bus write done [s] (NaN: no new frame this tick).
        residual: IK residual of the newest frame [m].
        interventions: :class:`~robot_ik.teleop.safety.Intervention` bits.
        frame: the newest frame of the source (None before the first).
    """

    t: float
    state: State
    q: FloatArray
    q_present: FloatArray | None
    latency: float
    residual: float
    interventions: int
    frame: Any


@dataclass(frozen=True)
class TeleopReport:
    """How a run ended, and its statistics."""

    reason: str
    stats: TeleopStats
    error: RobotIKError | None = None


def _ms_field(seconds: float) -> str:
    """A latency [s] as a 5-wide field in ms, ``-`` when there is none (no frame yet)."""
    return f"{1e3 * seconds:5.2f}" if np.isfinite(seconds) else f"{'-':>5}"


class Schedule:
    """When ticks run: deadlines ``t0 + n·dt`` on the monotonic clock (no drift from
    summing ``dt``).

    With a ``wake`` event (a stream receiver's ``new_frame``), a frame that arrives
    before the deadline starts the tick at once and the period counts from there. A
    tick that overran whole periods skips the deadlines it missed (``overruns``).

    Args:
        dt: the period [s].
        clock: monotonic time [s].
        sleep: ``sleep(delay [s])`` used when there is no ``wake`` event.
        wake: an event set when a frame arrives, or None.
    """

    def __init__(
        self,
        dt: float,
        *,
        clock: Callable[[], float],
        sleep: Callable[[float], None],
        wake: threading.Event | None = None,
    ) -> None:
        self.dt = dt
        self._clock, self._sleep, self._wake = clock, sleep, wake
        self.t0 = clock()
        self._phase, self._n = self.t0, 0
        self.overruns = 0

    def next_tick(self) -> tuple[float, float, bool]:
        """Wait for the next tick; returns ``(now [s], jitter [s], woke)``, the jitter
        NaN when a frame woke the tick."""
        deadline = self._phase + self._n * self.dt
        now = self._clock()
        woke = False
        if now < deadline:
            if self._wake is not None:
                woke = bool(self._wake.wait(deadline - now))
            else:
                self._sleep(deadline - now)
            now = self._clock()
        if woke:  # a frame arrived: act on it now, and count the period from here
            jitter = float("nan")
            self._phase, self._n = now, 0
        else:
            jitter = now - deadline
            if jitter > self.dt:  # overran whole periods: skip the missed deadlines
                skipped = int(jitter // self.dt)
                self.overruns += skipped
                self._n += skipped
                jitter = now - (self._phase + self._n * self.dt)
        self._n += 1
        return now, jitter, woke


@dataclass(frozen=True)
class Target:
    """The newest wanted configuration and how it moves.

    Attributes:
        q: ``(nq,)`` the wanted configuration of the newest usable frame.
        velocity: the governed joints' velocity from the last two frames [rad/s], or
            None (one frame, or a gap longer than ``hold_after``).
        interval: the smoothed time between frames [s].
    """

    q: FloatArray
    velocity: FloatArray | None
    interval: float


class FrameIntake:
    """Ingesting frames: each new frame of the source is retargeted once, warm-started
    from the last command.

    A frame the targeter refuses (a :class:`RobotIKError`: points missing, no
    orientations where the mapping needs them ...) is counted in :attr:`refused` and
    leaves the target and the watchdog as they were, so a stream of unusable frames
    holds, then goes safe, as a lost stream does.

    Args:
        targeter: frame → wanted configuration.
        idx: the qpos indices of the governed joints.
        hold_after: the loop's hold time [s] (longer gaps give no velocity).
    """

    def __init__(self, targeter: Targeter, idx: NDArray[np.intp], *, hold_after: float) -> None:
        self._targeter = targeter
        self._idx = idx
        self._hold_after = hold_after
        self.target: Target | None = None
        self.residual = 0.0
        self.last_seq: int | None = None
        self.last_frame_time: float | None = None  # clock time of the last usable frame
        self.used = 0
        self.refused = 0

    def ingest(self, frame: SourceFrame | None, now: float, q_cmd: FloatArray) -> float | None:
        """Take the source's newest ``frame`` at clock time ``now`` [s]; returns its
        arrival time [s] when it is new (where its latency starts), else None."""
        if frame is None or frame.seq == self.last_seq:
            return None
        self.last_seq = frame.seq
        try:
            q_want, residual = self._targeter(frame, q_cmd)
        except RobotIKError as exc:
            self.refused += 1
            log.warning("targeter refused frame %s: %s", frame.seq, exc)
            return frame.received_at
        self.used += 1
        self.residual = float(residual)
        self._update(np.asarray(q_want, dtype=float), now)
        return frame.received_at

    def _update(self, q_new: FloatArray, now: float) -> None:
        prev, prev_t = self.target, self.last_frame_time
        interval = 1.0 / 120.0 if prev is None else prev.interval
        velocity = None
        if prev is not None and prev_t is not None:
            gap = now - prev_t
            interval = 0.9 * interval + 0.1 * min(gap, self._hold_after)
            if 0 < gap <= self._hold_after:
                velocity = (q_new - prev.q)[self._idx] / gap
        self.target = Target(q_new, velocity, interval)
        self.last_frame_time = now

    def age(self, now: float) -> float | None:
        """Time since the last usable frame [s], None before the first."""
        return None if self.last_frame_time is None else now - self.last_frame_time


@dataclass(frozen=True)
class Decision:
    """What the state machine wants this tick.

    Attributes:
        state: the loop state.
        wanted: ``(nq,)`` the configuration to pass to the safety filter.
        torque_off: the watchdog's policy ends the run with the torque off.
    """

    state: State
    wanted: FloatArray
    torque_off: bool = False


class StateMachine:
    """The START / TRACK / HOLD / SAFE states, from the newest target and its age.

    * nothing to follow yet: stay put;
    * no usable frame for ``safe_after``: ``on_timeout`` (move to the safe pose at
      ``start_velocity``, or end the run with the torque off); frames that come back
      are approached slowly again;
    * no usable frame for ``hold_after``: HOLD the last command;
    * START: close the gap between the command and the (moving) target at
      ``start_velocity``: the command follows the target's motion plus an offset that
      shrinks to zero, so it arrives while the operator keeps moving, never jumping;
    * TRACK: the target, extrapolated between frames with its last velocity for up to
      one frame interval (``extrapolate``).

    Args:
        config: the loop settings.
        idx: the qpos indices of the governed joints.
        q_safe: ``(nq,)`` the safe pose.
        dt: the period [s].
    """

    def __init__(
        self, config: TeleopConfig, *, idx: NDArray[np.intp], q_safe: FloatArray, dt: float
    ) -> None:
        self.config = config
        self._idx = idx
        self._q_safe = q_safe
        self._lim = config.start_velocity * dt  # [rad] per tick while approaching
        self.state = State.START
        self._approached = False
        self._offset: FloatArray | None = None  # START: command minus target [rad]

    def step(self, q_cmd: FloatArray, target: Target | None, age: float | None) -> Decision:
        """One tick from the last command ``q_cmd``, the newest target and its ``age`` [s]."""
        cfg = self.config
        if age is None or target is None:  # nothing to follow yet: stay put
            return Decision(self.state, q_cmd)
        if age > cfg.safe_after:
            return self._timed_out(q_cmd, age)
        if age > cfg.hold_after:
            self.state = State.HOLD
            return Decision(self.state, q_cmd)
        if not self._approached:
            return self._approach(q_cmd, target.q)
        self.state = State.TRACK
        wanted = target.q
        if cfg.extrapolate and target.velocity is not None and age > 0:
            wanted = target.q.copy()
            wanted[self._idx] += target.velocity * min(age, target.interval)
        return Decision(self.state, wanted)

    def _timed_out(self, q_cmd: FloatArray, age: float) -> Decision:
        if self.state != State.SAFE:
            log.warning("no mocap frame for %.3f s: %s", age, self.config.on_timeout)
            if self.config.on_timeout == FaultPolicy.TORQUE_OFF.value:
                return Decision(self.state, q_cmd, torque_off=True)
            self.state = State.SAFE
            self._approached, self._offset = False, None  # frames back: approach slowly
        d = self._q_safe[self._idx] - q_cmd[self._idx]
        wanted = self._q_safe.copy()
        wanted[self._idx] = q_cmd[self._idx] + np.clip(d, -self._lim, self._lim)
        return Decision(self.state, wanted)

    def _approach(self, q_cmd: FloatArray, q_target: FloatArray) -> Decision:
        self.state = State.START
        if self._offset is None:
            self._offset = (q_cmd - q_target)[self._idx]
        self._offset = self._offset - np.clip(self._offset, -self._lim, self._lim)
        wanted = q_target.copy()
        wanted[self._idx] += self._offset
        if float(np.max(np.abs(self._offset))) <= 0.0:
            self._approached, self._offset = True, None
        return Decision(self.state, wanted)


class BusFaults:
    """The fault policy of the bus: a servo hardware error stops the loop at once; a
    bus error (after the bus's own retries) is counted, and stops the loop when it
    persists for ``max_consecutive`` ticks; any other error is a bug and is raised.

    Attributes:
        consecutive: bus errors in a row.
        total: every bus error of the run.
    """

    def __init__(self, max_consecutive: int) -> None:
        self.max_consecutive = max_consecutive
        self.consecutive = 0
        self.total = 0

    def ok(self) -> None:
        """A tick whose bus I/O went through."""
        self.consecutive = 0

    def failed(self, exc: RobotIKError) -> str | None:
        """A tick whose bus I/O raised ``exc``: why the loop must stop, or None.

        Raises:
            RobotIKError: ``exc`` itself when it is not a bus error.
        """
        bus_error, hardware_error = _bus_error_types()
        if isinstance(exc, hardware_error):
            return f"servo hardware error: {exc}"
        if not isinstance(exc, bus_error):
            raise exc
        self.consecutive += 1
        self.total += 1
        log.warning("bus fault %d/%d: %s", self.consecutive, self.max_consecutive, exc)
        if self.consecutive >= self.max_consecutive:
            return f"bus fault persisted for {self.consecutive} ticks: {exc}"
        return None


@dataclass(frozen=True)
class Exchange:
    """One tick of bus I/O.

    Attributes:
        q_present: joint values read back [rad], or None (not read this tick).
        latency: frame arrival to bus write done [s] (NaN: no new frame).
        stop: why the loop must stop (the fault policy), or None.
        error: the bus error behind ``stop``.
    """

    q_present: FloatArray | None = None
    latency: float = float("nan")
    stop: str | None = None
    error: RobotIKError | None = None


class BusLink:
    """Bus I/O of the loop: one sync write of the goals per tick, present positions
    read back every ``read_every`` ticks, errors through :class:`BusFaults`.

    Reads go on the scheduled ticks: a read right after a frame's write would delay
    the next frame if it came during the read. A stream as fast as the loop still gets
    a read at least every other period. On a bus with ``write_read`` (``JointBus``) a
    tick that reads writes and reads in one transaction; its latency then ends with
    the replies.
    """

    def __init__(
        self,
        bus: JointIO,
        idx: NDArray[np.intp],
        *,
        config: TeleopConfig,
        dt: float,
        clock: Callable[[], float],
    ) -> None:
        self.bus = bus
        self._idx = idx
        self._read_every = config.read_every
        self._dt = dt
        self._clock = clock
        self.faults = BusFaults(config.max_bus_faults)
        self._last_read: float | None = None
        # a bus that writes and reads a tick in one transaction (write_read) gets it
        self._write_read: Callable[[FloatArray], FloatArray] | None = getattr(
            bus, "write_read", None
        )

    def exchange(
        self, q_cmd: FloatArray, *, tick: int, now: float, woke: bool, latency_from: float | None
    ) -> Exchange:
        """Write the goals of ``q_cmd`` (and read back when due) at tick ``tick``."""
        try:
            last = self._last_read
            due = self._read_every and tick % self._read_every == 0
            read = due and (not woke or last is None or now - last >= 2 * self._dt)
            q_present = None
            if read and self._write_read is not None:  # one transaction (JointBus)
                q_present = np.asarray(self._write_read(q_cmd[self._idx]), dtype=float)
            else:
                self.bus.write_goals(q_cmd[self._idx])
            latency = float("nan") if latency_from is None else self._clock() - latency_from
            if read and q_present is None:
                q_present = np.asarray(self.bus.read_positions(), dtype=float)
            if read:
                self._last_read = now
        except RobotIKError as exc:
            stop = self.faults.failed(exc)
            return Exchange(stop=stop, error=None if stop is None else exc)
        self.faults.ok()
        return Exchange(q_present=q_present, latency=latency)

    def make_safe(self, q_cmd: FloatArray, *, torque_off: bool, error: RobotIKError | None) -> None:
        """Stop safely: hold the last safe command, or disable torque when the policy
        says so (closing the bus disables torque in any case); no write after a bus
        error."""
        try:
            if torque_off:
                self.bus.set_torque(False)
            elif error is None or not isinstance(error, _bus_error_types()):
                self.bus.write_goals(q_cmd[self._idx])
        except RobotIKError as exc:
            log.warning("could not make the bus safe on stop: %s", exc)


class TeleopController:
    """Drive a bus from a frame source at a fixed rate.

    Each tick is: :class:`Schedule` (when), :class:`FrameIntake` (the newest frame,
    retargeted), :class:`StateMachine` (what to want), the safety filter, and
    :class:`BusLink` (write, read back, fault policy); then the tick is recorded.

    Args:
        robot: the follower's model.
        source: frames (``latest()``).
        targeter: frame → wanted configuration.
        bus: the follower's joint-space bus.
        safety: the safety filter (its ``dt`` must equal ``1 / config.rate``).
        config: loop settings.
        recorder: collects per-tick telemetry (default: a new one).
        status: called about twice a second with a one-line status.
        observer: called at the end of every tick with a :class:`Tick`; it must
            return at once (e.g. :meth:`robot_ik.view.server.LiveFeed.publish`, which
            only keeps the newest), since the loop waits for it.
        clock / sleep: injectable for tests (default monotonic time).
    """

    def __init__(
        self,
        robot: Robot,
        source: FrameSource,
        targeter: Targeter,
        bus: JointIO,
        *,
        safety: SafetyFilter,
        config: TeleopConfig | None = None,
        recorder: Recorder | None = None,
        status: Callable[[str], None] | None = None,
        observer: Callable[[Tick], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.robot = robot
        self.source = source
        self.targeter = targeter
        self.bus = bus
        self.safety = safety
        self.config = config or TeleopConfig()
        cfg = self.config
        self.dt = 1.0 / cfg.rate
        if abs(safety.dt - self.dt) > 1e-12:
            raise InputError(f"safety filter dt {safety.dt} s differs from 1/rate = {self.dt} s")
        self.joint_names = tuple(bus.joint_names)
        self._idx = joint_vector(robot, self.joint_names)
        self.recorder = recorder if recorder is not None else Recorder(self.joint_names)
        self._status = status
        self._observer = observer
        self._clock = clock
        self._sleep = sleep
        self._stop = threading.Event()
        self._stop_reason = ""
        self._next_status = 0.0
        q_safe = robot.q_neutral
        if cfg.safe_pose:
            q_safe = robot.names_to_q(cfg.safe_pose, q_safe)
        self._q_safe = robot.clip_to_limits(q_safe)

    # ------------------------------------------------------------------ control
    def stop(self, reason: str = "stop requested") -> None:
        """Ask the loop to stop safely at the next tick (thread- and signal-safe)."""
        if not self._stop.is_set():
            self._stop_reason = reason
            self._stop.set()

    def _end_reason(self, elapsed: float, ticks: int) -> str:
        """Why the loop ends before this tick (``""``: it goes on); ``elapsed`` [s]."""
        cfg = self.config
        if self._stop.is_set():
            return self._stop_reason
        if cfg.duration is not None and elapsed >= cfg.duration:
            return f"duration {cfg.duration} s reached"
        if cfg.max_ticks is not None and ticks >= cfg.max_ticks:
            return f"{cfg.max_ticks} ticks done"
        return ""

    def run(self) -> TeleopReport:
        """Run until stopped; returns why it stopped and the statistics."""
        cfg = self.config
        present = np.asarray(self.bus.read_positions(), dtype=float)
        q_cmd = self.robot.q_neutral.copy()
        q_cmd[self._idx] = present
        q_cmd = self.robot.clip_to_limits(q_cmd)
        self.safety.reset(q_cmd)
        intake = FrameIntake(self.targeter, self._idx, hold_after=cfg.hold_after)
        machine = StateMachine(cfg, idx=self._idx, q_safe=self._q_safe, dt=self.dt)
        link = BusLink(self.bus, self._idx, config=cfg, dt=self.dt, clock=self._clock)
        wake = getattr(self.source, "new_frame", None) if cfg.wake_on_frame else None
        schedule = Schedule(self.dt, clock=self._clock, sleep=self._sleep, wake=wake)
        self._next_status = schedule.t0
        last_tick: float | None = None
        torque_off, error, k = False, None, 0
        while True:
            now, jitter, woke = schedule.next_tick()
            reason = self._end_reason(now - schedule.t0, k)
            if reason:
                break
            frame = self.source.latest()
            latency_from = intake.ingest(frame, now, q_cmd)
            decision = machine.step(q_cmd, intake.target, intake.age(now))
            if decision.torque_off:
                reason, torque_off = f"no mocap frame for {cfg.safe_after} s: torque off", True
                break
            out = self.safety.filter(
                decision.wanted, dt=None if last_tick is None else now - last_tick
            )
            last_tick = now
            q_cmd = np.array(out.q)
            io = link.exchange(q_cmd, tick=k, now=now, woke=woke, latency_from=latency_from)
            if io.stop is not None:
                reason, error = io.stop, io.error
                break
            tick = Tick(
                t=now - schedule.t0,
                state=decision.state,
                q=q_cmd,
                q_present=io.q_present,
                latency=io.latency,
                residual=intake.residual,
                interventions=int(out.interventions),
                frame=frame,
            )
            self._publish(tick, now=now, jitter=jitter, seq=intake.last_seq)
            k += 1
        link.make_safe(q_cmd, torque_off=torque_off, error=error)
        stats = self._stats(
            self._clock() - schedule.t0,
            frames_used=intake.used,
            frames_refused=intake.refused,
            overruns=schedule.overruns,
            bus_errors=link.faults.total,
        )
        log.info("teleop stopped: %s", reason)
        return TeleopReport(reason=reason, stats=stats, error=error)

    # -------------------------------------------------------------- recording
    def _publish(self, tick: Tick, *, now: float, jitter: float, seq: int | None) -> None:
        """Record a tick, hand it to the observer, and show the status when due."""
        self.recorder.add(
            t=tick.t,
            q=tick.q[self._idx],
            q_present=tick.q_present,
            latency=tick.latency,
            jitter=jitter,
            residual=tick.residual,
            interventions=tick.interventions,
            seq=-1 if seq is None else int(seq),
            state=int(tick.state),
        )
        if self._observer is not None:
            self._observer(tick)
        if self._status is not None and now >= self._next_status:
            self._next_status = now + 0.5
            self._status(self._status_line(tick.t, tick.state))

    # -------------------------------------------------------------- telemetry
    def _status_line(self, t: float, state: State) -> str:
        rec = self.recorder
        n = len(rec)
        recent = slice(max(0, n - 200), n)
        lat = rec.latency[recent]
        p50, p99 = (_ms_field(percentile(lat, p)) for p in (50, 99))
        return (
            f"t={t:7.2f}s ticks={n:7d} {STATE_NAMES[state]:7s} "
            f"latency p50 {p50} ms p99 {p99} ms "
            f"residual {1e3 * float(np.mean(rec.residual[recent])) if n else 0:5.1f} mm "
            f"safety {int(np.count_nonzero(rec.interventions[recent]))}"
        )

    def _stats(
        self,
        duration: float,
        *,
        frames_used: int,
        frames_refused: int,
        overruns: int,
        bus_errors: int,
    ) -> TeleopStats:
        rec = self.recorder
        n = len(rec)
        lat, jit = rec.latency, rec.jitter
        qp, qc = rec.q_present, rec.q
        err = np.abs(qp - qc)
        track = np.max(err, axis=1) if n else np.zeros(0)
        track = track[np.isfinite(track)]
        stale = 0
        src_stats = getattr(self.source, "stats", None)
        if src_stats is not None:
            stale = int(getattr(src_stats, "stale", 0) or 0)
        return TeleopStats(
            ticks=n,
            duration=duration,
            rate=n / duration if duration > 0 else 0.0,
            latency_p50=percentile(lat, 50),
            latency_p99=percentile(lat, 99),
            latency_max=float(np.nanmax(lat)) if np.isfinite(lat).any() else float("nan"),
            jitter_p99=percentile(jit, 99),
            jitter_max=float(np.nanmax(jit)) if np.isfinite(jit).any() else 0.0,
            overruns=overruns,
            frames_used=frames_used,
            frames_refused=frames_refused,
            frames_stale=stale,
            residual_mean=float(np.mean(rec.residual)) if n else 0.0,
            residual_max=float(np.max(rec.residual)) if n else 0.0,
            safety_interventions=int(np.count_nonzero(rec.interventions)),
            interventions_by_kind={
                str(kind.name).lower(): int(np.count_nonzero(rec.interventions & int(kind)))
                for kind in Intervention
                if kind.value
            },
            bus_errors=bus_errors,
            tracking_error_mean=float(np.mean(track)) if track.size else float("nan"),
            tracking_error_max=float(np.max(track)) if track.size else float("nan"),
        )


def _bus_error_types() -> tuple[type[RobotIKError], type[RobotIKError]]:
    """(BusError, ServoHardwareError) of the drivers, imported where first needed."""
    from robot_ik.drivers.errors import BusError, ServoHardwareError

    return BusError, ServoHardwareError
