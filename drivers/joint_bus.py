"""Radians on a servo bus: :class:`JointBus`, the calibration's guard on every command."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from robot_ik.drivers.bus import ServoBus
from robot_ik.drivers.calibration import ServoCalibration
from robot_ik.drivers.control_tick import TickPlan
from robot_ik.errors import InputError


class JointBus:
    """Radians on top of a :class:`ServoBus`: the calibration layer's guard on commands.

    Also satisfies the joint-space bus protocol of the teleoperation loop
    (``joint_names``, ``read_positions``, ``write_goals``, ``set_torque``, and
    ``write_read``, the tick's write and read in one transaction).

    Args:
        bus: an open bus.
        calibration: the robot's calibration.
    """

    def __init__(self, bus: ServoBus, calibration: ServoCalibration) -> None:
        self.bus = bus
        self.calibration = calibration
        self._scale = calibration.tick_scale()
        self._ids = calibration.ids
        self._tick: TickPlan | None = None  # made on the first write_read
        self._tick_epoch = -1  # the bus's plan epoch it was made in

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Calibrated joints, in calibration order."""
        return self.calibration.joint_names

    def read(self) -> dict[str, float]:
        """Present joint angles [rad]."""
        return self.calibration.to_rad(self.bus.sync_read_positions(self.calibration.ids))

    def command(self, q: Mapping[str, float]) -> None:
        """Send joint goals [rad]; refused whole if any is outside its calibrated range.

        Raises:
            CommandOutOfRange: nothing is sent.
        """
        self.bus.sync_write_positions(self.calibration.to_ticks(q))

    def read_positions(self) -> np.ndarray:
        """Present joint angles [rad] in :attr:`joint_names` order."""
        ticks = self.bus.sync_read_positions(self._ids)
        return self._scale.to_rad([ticks[sid] for sid in self._ids])

    def write_goals(self, q: np.ndarray) -> None:
        """Goal angles [rad] in :attr:`joint_names` order (one sync write).

        Raises:
            InputError: wrong length.
            CommandOutOfRange: a value outside its range; nothing is sent.
        """
        self.bus.sync_write_positions(self._goal_ticks(q, "write_goals"))

    def write_read(self, q: np.ndarray) -> np.ndarray:
        """Goal angles [rad] written and present angles [rad] read back, both in
        :attr:`joint_names` order, in one bus transaction
        (:meth:`ServoBus.sync_write_read_positions`).

        On a bus with a compiled tick (:meth:`ServoBus.try_tick`) the whole tick is one
        compiled call; anything it does not take (a goal out of range, an unusual
        reply) goes the Python path below, with the same errors.

        Raises:
            InputError: wrong length.
            CommandOutOfRange: a value outside its range; nothing is sent.
        """
        tick = self._tick
        if tick is not None:
            out = self.bus.try_tick(tick, q)
            if out is not None:
                return out
        if self._tick_epoch != self.bus.plan_epoch:  # the first tick, or plans started over
            tick = self._plan_tick()
            out = None if tick is None else self.bus.try_tick(tick, q)
            if out is not None:
                return out
        ticks = self.bus.sync_write_read_positions(self._goal_ticks(q, "write_read"), self._ids)
        return self._scale.to_rad([ticks[sid] for sid in self._ids])

    def _plan_tick(self) -> TickPlan | None:
        """The tick plan of :meth:`write_read` in this bus epoch (None: the bus has none)."""
        self._tick_epoch = self.bus.plan_epoch
        self._tick = self.bus.tick_plan(
            "Goal_Position", "Present_Position", self._ids, scale=self._scale
        )
        return self._tick

    def _goal_ticks(self, q: np.ndarray, what: str) -> dict[int, int]:
        """``{id: ticks}`` of goal angles ``q`` [rad], every joint checked."""
        values = np.asarray(q, dtype=float).reshape(-1)
        if values.size != len(self.joint_names):
            raise InputError(
                f"{what} needs {len(self.joint_names)} values "
                f"({', '.join(self.joint_names)}), got {values.size}"
            )
        ticks = self._scale.to_ticks(values)  # every joint checked before anything is sent
        return dict(zip(self._ids, ticks, strict=True))

    def set_torque(self, enabled: bool) -> None:
        """Enable or disable the torque of every calibrated servo."""
        self.bus.set_torque(self.calibration.ids, enabled)
