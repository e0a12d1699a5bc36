"""How a bus retries a failed transaction and how long it waits for a reply.

:class:`RetryPolicy` says how often and after which waits a transaction is
tried again; :class:`ReplyTimer` learns the reply-timeout margin from how late
replies come, as TCP learns its retransmission timeout (RFC 6298, with Karn's
rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robot_ik.errors import InputError


@dataclass(frozen=True)
class RetryPolicy:
    """How often to retry a failed transaction, and how long to wait between tries.

    Attributes:
        retries: extra tries after the first one (0: no retry).
        backoff: wait before the first retry [s]; doubles each retry (``factor``).
            Not after a timeout: the bus has been quiet for the whole timeout
            margin then, and the retry goes at once. After a corrupt reply or a
            lost port the wait lets the line settle.
        factor: growth of the wait per retry.
    """

    retries: int = 2
    backoff: float = 0.0002
    factor: float = 2.0

    def __post_init__(self) -> None:
        if self.retries < 0 or self.backoff < 0 or self.factor < 1:
            raise InputError(
                f"retry policy needs retries >= 0, backoff >= 0, factor >= 1; got "
                f"{self.retries}, {self.backoff}, {self.factor}"
            )

    def delays(self) -> list[float]:
        """The waits before each retry [s]."""
        return [self.backoff * self.factor**k for k in range(self.retries)]


class ReplyTimer:
    """The reply-timeout margin, learned from how late replies come (RFC 6298).

    Each reply that came on the first try gives a sample: its lateness past the
    expected wire time (request, return delays, reply). Then
    ``deviation += (|smoothed - sample| - deviation) / 4``,
    ``smoothed += (sample - smoothed) / 8`` and the margin is
    ``smoothed + 4 deviation`` within ``[floor, ceiling]``. A timeout multiplies
    the margin by ``backoff`` (to at least ``backoff_floor``) until the next sample:
    RFC 6298 doubles it; 4 here, since on a loaded 2-core host a healthy emulator's
    replies came more than the doubled margins late twice in a row (2 BusTimeouts in
    2,000 loops at load 2), and a retry that succeeds does not wait its margin. Retried
    transactions give no sample (Karn's rule: the reply may be the previous
    try's). Until ``warmup`` samples have come the margin stays at least
    ``initial``, as RFC 6298 starts with a long timeout: the first transactions
    on a healthy bus must not fail because a host paused (a process that has just
    started collects garbage, imports, fills caches).

    Args:
        initial: margin before ``warmup`` samples [s] (LeRobot's fixed timeout is 50 ms).
        floor: smallest margin [s].
        ceiling: largest margin [s].
        backoff_floor: smallest margin after a timeout [s].
        warmup: samples before the learned estimate alone sets the margin.
        backoff: factor of the margin after each timeout.
    """

    def __init__(
        self,
        initial: float = 0.05,
        *,
        floor: float = 0.001,
        ceiling: float = 0.05,
        backoff_floor: float = 0.002,
        warmup: int = 4,
        backoff: float = 4.0,
    ) -> None:
        if not 0 < floor <= initial <= ceiling or not floor <= backoff_floor <= ceiling:
            raise InputError(
                f"reply timer needs 0 < floor <= initial <= ceiling and floor <= "
                f"backoff_floor <= ceiling; got floor {floor}, initial {initial}, "
                f"ceiling {ceiling}, backoff_floor {backoff_floor}"
            )
        self.floor, self.ceiling, self.backoff_floor = floor, ceiling, backoff_floor
        self.backoff = max(1.0, float(backoff))
        self.initial, self.warmup = initial, max(0, int(warmup))
        self.margin = initial
        self.smoothed: float | None = None
        self.deviation = 0.0
        self.samples = 0

    def observe(self, lateness: float) -> None:
        """One reply came ``lateness`` [s] after its expected wire time."""
        if not math.isfinite(lateness):
            return  # a broken clock reading says nothing
        r = max(0.0, float(lateness))
        if self.smoothed is None:
            self.smoothed, self.deviation = r, r / 2
        else:
            self.deviation += (abs(self.smoothed - r) - self.deviation) / 4
            self.smoothed += (r - self.smoothed) / 8
        self.samples += 1
        self.margin = self._estimate(self.smoothed)

    def _estimate(self, smoothed: float) -> float:
        """``smoothed + 4 deviation`` within ``[floor, ceiling]`` (at least ``initial``
        during the warm-up)."""
        margin = min(self.ceiling, max(self.floor, smoothed + 4 * self.deviation))
        return max(margin, self.initial) if self.samples < self.warmup else margin

    def expect_latency(self, latency: float) -> None:
        """The adapter holds replies up to ``latency`` [s] (a USB latency timer): no
        margin below that plus 1 ms, and start at twice it plus 2 ms (the SDKs' rule)."""
        self.floor = min(self.ceiling, max(self.floor, latency + 0.001))
        self.backoff_floor = max(self.backoff_floor, self.floor)
        self.margin = min(self.ceiling, max(self.margin, 2 * latency + 0.002))

    def timed_out(self) -> None:
        """A reply did not come within the margin: back off."""
        self.margin = min(self.ceiling, max(self.backoff * self.margin, self.backoff_floor))

    def settle(self, margin: float) -> None:
        """Margin back to the estimate (or to ``margin`` without samples), ending any
        back-off: for timeouts that were expected (absent IDs in a scan)."""
        self.margin = margin if self.smoothed is None else self._estimate(self.smoothed)
