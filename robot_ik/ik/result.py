"""The value a solve returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["IKResult"]


@dataclass(frozen=True)
class IKResult:
    """Outcome of an IK solve: the best iterate found, never NaN.

    Attributes:
        q: configuration (nq,), inside the joint limits, finite (read-only array).
        converged: whether every task met its tolerance.
        position_error: largest position error over the tasks [m].
        orientation_error: largest orientation error over the tasks [rad].
        iterations: iterations used, summed over restarts.
        method: the method that produced ``q``.
        restarts: restarts used by the global strategy (0 for a plain local solve).
        cost: final ``‖e‖²`` of the stacked primary tasks.
    """

    q: NDArray[np.float64]
    converged: bool
    position_error: float
    orientation_error: float
    iterations: int
    method: str
    restarts: int = 0
    cost: float = 0.0

    @classmethod
    def handed_over(
        cls,
        q: NDArray[np.float64],
        converged: bool,
        position_error: float,
        orientation_error: float,
        iterations: int,
        method: str,
        cost: float,
    ) -> IKResult:
        """The result of a local solve (no restarts) whose ``q`` nobody else holds: it is
        made read-only and kept without a copy (a solver's own iterate)."""
        if not (type(q) is np.ndarray and q.base is None and q.dtype == np.float64):
            return cls(q, bool(converged), float(position_error), float(orientation_error),
                       int(iterations), method, 0, float(cost))  # fmt: skip
        q.setflags(write=False)
        self = object.__new__(cls)
        # The fields at once (the frozen class's __init__ sets them one by one).
        self.__dict__.update(q=q, converged=bool(converged), position_error=float(position_error),
                             orientation_error=float(orientation_error), iterations=int(iterations),
                             method=method, restarts=0, cost=float(cost))  # fmt: skip
        return self

    def __post_init__(self) -> None:
        q = self.q
        # An array that owns its data and is read-only is kept; anything else is copied
        # (nobody else can change the result's q).
        owned = type(q) is np.ndarray and q.base is None and not q.flags.writeable
        if not (owned and q.dtype == np.float64):
            q = np.array(q, dtype=float)
            q.setflags(write=False)
            object.__setattr__(self, "q", q)
