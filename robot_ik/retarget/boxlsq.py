"""Box-constrained damped least squares, for IK steps that must respect joint speed bounds.

Solves ``min_x ‖J x + e‖² + λ‖x‖²`` subject to ``lo ≤ x ≤ hi`` with the primal
active-set method for bound-constrained convex quadratic programs (Nocedal & Wright,
*Numerical Optimization*, 2nd ed., §16.5; Stark & Parker 1995, "Bounded-variable least
squares"): starting from a feasible point (the unconstrained minimizer projected into
the box, the variables it pushed out held at their bounds), each iteration minimizes
over the free variables with the fixed ones held at their bounds, moves as far as the
box allows, fixes the variable that blocks, and frees a fixed variable whose multiplier
has the wrong sign once no free move is left. For the sizes of a robot (tens of
variables) it ends in a few iterations.

An IK step with per-joint speed bounds ``|Δθ_i| ≤ v_i dt`` is exactly this problem; unlike
clamping joints and re-solving (a greedy heuristic) it gives the best step inside the box,
so the joints that may still move take up what the bounded ones cannot. The method runs
compiled (:func:`robot_ik.ik.kernel.box_lsq`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv

from robot_ik.ik import kernel

FloatArray = NDArray[np.float64]

__all__ = ["box_lsq", "spd_solve"]


def box_lsq(
    J: FloatArray,
    e: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    *,
    damping: float = 1e-6,
    max_iter: int | None = None,
) -> FloatArray:
    """``argmin ‖J x + e‖² + λ‖x‖²`` over ``lo ≤ x ≤ hi``.

    Args:
        J: ``(m, n)`` matrix.
        e: ``(m,)`` vector.
        lo: ``(n,)`` lower bounds (``-inf`` allowed), with ``lo ≤ 0``.
        hi: ``(n,)`` upper bounds (``+inf`` allowed), with ``hi ≥ 0``.
        damping: λ > 0 (keeps the problem strictly convex).
        max_iter: cap on active-set changes (default ``3 n``).

    Returns:
        ``(n,)`` the minimizer (the best iterate if the cap is hit), inside the box.
    """
    n = J.shape[1]
    x = np.zeros(n)
    cap = 3 * n if max_iter is None else int(max_iter)
    kernel.box_lsq(
        np.ascontiguousarray(J, dtype=np.float64),
        np.ascontiguousarray(e, dtype=np.float64),
        np.ascontiguousarray(lo, dtype=np.float64),
        np.ascontiguousarray(hi, dtype=np.float64),
        float(damping),
        cap,
        x,
    )
    return x


def spd_solve(A: FloatArray, b: FloatArray) -> FloatArray:
    """``A⁻¹ b`` for a symmetric positive definite ``A`` (Cholesky, LAPACK ``dposv``;
    LU where rounding leaves ``A`` not quite positive definite)."""
    _, x, info = dposv(A, b, lower=1)
    if info != 0:
        return np.asarray(np.linalg.solve(A, b), dtype=np.float64)
    return np.asarray(x, dtype=np.float64)
