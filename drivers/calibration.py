"""The tick <-> radian model of a calibrated robot: :class:`ServoCalibration`.

The bus speaks ticks; everything above it speaks radians. A
:class:`ServoCalibration` holds, per joint, what was measured on the user's robot:

* ``homing_offset`` [ticks]: the value stored in the servo's ``Homing_Offset``
  register (EEPROM), so that ``Present_Position`` reads ``zero_ticks`` at the
  robot's reference pose.
* ``zero_ticks``: ``Present_Position`` at ``q = 0`` [ticks].
* ``direction``: +1 if ticks grow with ``q``, -1 if they shrink.
* ``range_min`` / ``range_max``: the ``Present_Position`` range [ticks] the joint
  may be commanded to.

``ticks = zero_ticks + direction * q * ticks_per_rev / (2 pi)``. A command
outside ``[range_min, range_max]`` is refused with
:class:`CommandOutOfRange` before anything is sent: a command outside the
joint limits never reaches a servo.

Files: :mod:`~robot_ik.drivers.calibration_toml` (this package's format) and
:mod:`~robot_ik.drivers.lerobot_calibration` (LeRobot's JSON); procedures on the
bus (homing, range recording): :mod:`~robot_ik.drivers.calibration_procedures`;
radians on a bus: :class:`~robot_ik.drivers.joint_bus.JointBus`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from robot_ik.drivers.servo_map import ServoMap
from robot_ik.errors import ConfigError, InputError, UnknownNameError


class CommandOutOfRange(InputError):
    """A joint command lies outside the calibrated range.

    Attributes:
        joint: joint name.
        value: the commanded angle [rad].
        valid: the valid range ``(lo, hi)`` [rad].
    """

    def __init__(self, joint: str, value: float, valid: tuple[float, float]) -> None:
        self.joint = joint
        self.value = value
        self.valid = valid
        super().__init__(
            f"joint {joint!r}: command {value:.6g} rad outside the calibrated range "
            f"[{valid[0]:.6g}, {valid[1]:.6g}] rad"
        )


@dataclass(frozen=True)
class JointCalibration:
    """Calibration of one joint's servo (see the module docstring for the fields)."""

    joint: str
    id: int
    direction: int
    zero_ticks: int
    range_min: int
    range_max: int
    homing_offset: int = 0
    ticks_per_rev: int = 4096

    def __post_init__(self) -> None:
        if self.direction not in (1, -1):
            raise ConfigError(f"joint {self.joint!r}: direction {self.direction} must be 1 or -1")
        if not self.range_min <= self.range_max:
            raise ConfigError(
                f"joint {self.joint!r}: range_min {self.range_min} > range_max {self.range_max}"
            )
        if self.ticks_per_rev <= 0:
            raise ConfigError(f"joint {self.joint!r}: ticks_per_rev must be positive")

    @property
    def rad_per_tick(self) -> float:
        return 2 * math.pi / self.ticks_per_rev

    def rad_from_ticks(self, ticks: float) -> float:
        """Joint angle [rad] of ``ticks``."""
        return (ticks - self.zero_ticks) * self.direction * self.rad_per_tick

    @property
    def rad_range(self) -> tuple[float, float]:
        """The calibrated range [rad], low to high."""
        a, b = self.rad_from_ticks(self.range_min), self.rad_from_ticks(self.range_max)
        return (min(a, b), max(a, b))

    def ticks_from_rad(self, q: float) -> int:
        """Ticks for angle ``q`` [rad], rounded.

        Raises:
            CommandOutOfRange: ``q`` (or NaN) outside the calibrated range.
        """
        if not isinstance(q, int | float) or not math.isfinite(q):
            raise CommandOutOfRange(self.joint, float("nan"), self.rad_range)
        ticks = round(self.zero_ticks + self.direction * q / self.rad_per_tick)
        if not self.range_min <= ticks <= self.range_max:
            raise CommandOutOfRange(self.joint, float(q), self.rad_range)
        return ticks


@dataclass(frozen=True)
class ServoCalibration:
    """Per-joint calibration of one robot."""

    robot: str
    joints: tuple[JointCalibration, ...]

    def __post_init__(self) -> None:
        ids = [j.id for j in self.joints]
        names = [j.joint for j in self.joints]
        if len(set(ids)) != len(ids) or len(set(names)) != len(names):
            raise ConfigError(f"duplicate joints or ids in calibration: {names}, {ids}")

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.joint for j in self.joints)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(j.id for j in self.joints)

    def by_joint(self, joint: str) -> JointCalibration:
        """The calibration of ``joint``.

        Raises:
            UnknownNameError: listing the calibrated joints.
        """
        for j in self.joints:
            if j.joint == joint:
                return j
        raise UnknownNameError("calibrated joint", joint, self.joint_names)

    def to_ticks(self, q: Mapping[str, float]) -> dict[int, int]:
        """``{servo id: ticks}`` for joint angles ``q`` [rad].

        All joints are checked before anything is returned.

        Raises:
            UnknownNameError: a joint that is not calibrated.
            CommandOutOfRange: a value outside its calibrated range.
        """
        return {
            self.by_joint(name).id: self.by_joint(name).ticks_from_rad(v) for name, v in q.items()
        }

    def to_rad(self, ticks: Mapping[int, int]) -> dict[str, float]:
        """``{joint: angle [rad]}`` for ``{servo id: ticks}``."""
        by_id = {j.id: j for j in self.joints}
        out = {}
        for sid, t in ticks.items():
            if sid not in by_id:
                raise UnknownNameError("calibrated servo id", str(sid), map(str, by_id))
            out[by_id[sid].joint] = by_id[sid].rad_from_ticks(t)
        return out

    def tick_scale(self) -> TickScale:
        """The conversions of every joint at once, in calibration order."""
        return TickScale(self)

    def restricted_to(self, limits: Mapping[str, tuple[float, float]]) -> ServoCalibration:
        """The calibration with each range narrowed to joint ``limits`` [rad] (e.g. the MJCF's).

        Ticks are rounded inward, so no command inside the result is outside
        ``limits``.
        """
        joints = []
        for j in self.joints:
            if j.joint not in limits:
                joints.append(j)
                continue
            lo, hi = limits[j.joint]
            t1 = j.zero_ticks + j.direction * lo / j.rad_per_tick
            t2 = j.zero_ticks + j.direction * hi / j.rad_per_tick
            tmin, tmax = math.ceil(min(t1, t2) - 1e-9), math.floor(max(t1, t2) + 1e-9)
            new_min, new_max = max(j.range_min, tmin), min(j.range_max, tmax)
            if new_min > new_max:
                raise ConfigError(
                    f"joint {j.joint!r}: calibrated range {j.range_min}..{j.range_max} ticks "
                    f"does not overlap the joint limits [{lo:.4g}, {hi:.4g}] rad"
                )
            joints.append(replace(j, range_min=new_min, range_max=new_max))
        return ServoCalibration(self.robot, tuple(joints))

    @classmethod
    def from_servo_map(cls, servo_map: ServoMap) -> ServoCalibration:
        """The nominal calibration of a servo map (no homing offset)."""
        return cls(
            servo_map.robot,
            tuple(
                JointCalibration(
                    s.joint,
                    s.id,
                    s.direction,
                    s.zero_ticks,
                    s.min_ticks,
                    s.max_ticks,
                    0,
                    s.ticks_per_rev,
                )
                for s in servo_map.servos
            ),
        )


@dataclass(frozen=True)
class TickScale:
    """:meth:`JointCalibration.ticks_from_rad` and :meth:`~JointCalibration.rad_from_ticks`
    of all joints of a calibration at once (arrays in calibration order, made once):
    the same floating-point operations in the same order, so the same ticks and
    radians, and the same refusal.

    Args:
        calibration: the robot's calibration.
    """

    calibration: ServoCalibration
    _zero: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _direction: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _rad_per_tick: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _lo: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _hi: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        joints = self.calibration.joints
        for name, values in (
            ("_zero", [j.zero_ticks for j in joints]),
            ("_direction", [j.direction for j in joints]),
            ("_rad_per_tick", [j.rad_per_tick for j in joints]),
            ("_lo", [j.range_min for j in joints]),
            ("_hi", [j.range_max for j in joints]),
        ):
            object.__setattr__(self, name, np.array(values, dtype=float))

    def to_ticks(self, q: NDArray[np.float64]) -> list[int]:
        """Ticks of joint angles ``q`` [rad] (one per joint, calibration order), rounded
        half to even as ``round``.

        Raises:
            CommandOutOfRange: for the first joint whose angle (or NaN) is outside its
                calibrated range; then no tick is returned.
        """
        with np.errstate(invalid="ignore"):
            ticks = np.rint(self._zero + self._direction * q / self._rad_per_tick)
            ok = (ticks >= self._lo) & (ticks <= self._hi)  # False for NaN
        if not ok.all():
            bad = int(np.argmin(ok))
            self.calibration.joints[bad].ticks_from_rad(float(q[bad]))  # raises
        return [int(t) for t in ticks]

    def to_rad(self, ticks: list[int]) -> NDArray[np.float64]:
        """Joint angles [rad] of ``ticks`` (one per joint, calibration order)."""
        return (np.array(ticks, dtype=float) - self._zero) * self._direction * self._rad_per_tick

    def rows(self) -> NDArray[np.float64]:
        """(5, joints): zero ticks, direction, radians per tick, lowest and highest tick,
        for compiled code that repeats :meth:`to_ticks` and :meth:`to_rad` (a copy)."""
        return np.array([self._zero, self._direction, self._rad_per_tick, self._lo, self._hi])
