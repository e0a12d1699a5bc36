"""Pseudo-inverse differential IK: ``θ̇ = J⁺V``.

For a wide or square ``J`` (m ≤ n), ``J⁺ = Jᵀ(JJᵀ)⁻¹``: solve ``(JJᵀ)β = V`` by LU
factorization, then ``θ̇ = Jᵀβ``. For a tall ``J`` (m > n, e.g. a full pose on a 5-dof
arm), ``J⁺ = (JᵀJ)⁻¹Jᵀ``: solve ``(JᵀJ)θ̇ = JᵀV`` by LU. The inverse is never formed.
``V = -e`` is the task-space velocity that removes the error in one step (Whitney 1969;
Buss 2004, "Introduction to inverse kinematics with Jacobian transpose, pseudoinverse and
damped least squares methods").

At an exact singularity LU fails; the step then falls back to a minimally damped solve
(λ = 1e-9·trace), and the loop bounds ``‖θ̇‖_∞`` so it never blows up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgesv

from robot_ik.ik import kernel
from robot_ik.ik.loop import MAX_STEP, ClampedStep, LocalOutcome, Step, iterate
from robot_ik.ik.problem import IKProblem

FloatArray = NDArray[np.float64]

OPTIONS = frozenset({"max_step", "settle_tol"})

__all__ = ["OPTIONS", "PinvRule", "make_step", "pinv_normal", "pinv_step", "run"]


def pinv_step(J: FloatArray, v: FloatArray) -> FloatArray:
    """``J⁺ v`` by LU on ``JJᵀ`` (wide/square ``J``) or ``JᵀJ`` (tall ``J``).

    Args:
        J: Jacobian (m, n).
        v: task-space velocity (m,).

    Returns:
        joint velocity (n,).
    """
    m, n = J.shape
    if m <= n:
        return J.T @ pinv_normal(J @ J.T, v)
    return pinv_normal(J.T @ J, J.T @ v)


def pinv_normal(A: FloatArray, rhs: FloatArray) -> FloatArray:
    """Solve ``A x = rhs`` for a normal matrix ``A`` (``JJᵀ`` or ``JᵀJ``) by LU.

    If LU finds ``A`` singular, ``1e-9 · trace`` is added to the diagonal of a copy and
    the solve repeated. ``A`` is never changed (any view will do).
    """
    # LAPACK's LU (the routine np.linalg.solve wraps) called directly: a fraction of
    # np.linalg.solve's overhead on the 5-9 row systems of IK.
    _, _, x, info = dgesv(A, rhs)
    if info != 0:
        B = A.copy()
        B.reshape(-1)[:: B.shape[0] + 1] += 1e-9 * max(float(B.trace()), 1e-12)
        _, _, x, _ = dgesv(B, rhs)
    return x


@dataclass(frozen=True)
class PinvRule:
    """The pseudo-inverse step as a rule of the shared loop
    (:class:`~robot_ik.ik.loop.LinearRule`)."""

    def solve(self, J: FloatArray, v: FloatArray) -> FloatArray:
        """``J⁺ v`` (:func:`pinv_step`)."""
        return pinv_step(J, v)

    def normal(self, A: FloatArray, b: FloatArray, *, deficient: bool = False) -> FloatArray | None:
        """``A⁻¹ b`` for ``A = JᵀJ`` (:func:`pinv_normal`; ``deficient`` changes nothing:
        LU finds out itself)."""
        return pinv_normal(A, b)

    def kernel_params(self) -> tuple[int, float, bool, float, float]:
        """The rule for the compiled step (:func:`robot_ik.ik.kernel.normal_solve`)."""
        return kernel.RULE_PINV, 0.0, False, 0.0, 0.0


def make_step(problem: IKProblem) -> Step:
    """The clamped pinv step function for :func:`robot_ik.ik.loop.iterate`."""
    return ClampedStep(problem, PinvRule())


def run(
    problem: IKProblem,
    q0: FloatArray,
    *,
    max_iter: int,
    pos_tol: float,
    rot_tol: float,
    max_step: float = MAX_STEP,
    settle_tol: float | None = None,
) -> LocalOutcome:
    """Iterate pseudo-inverse steps from ``q0`` (see the module docstring);
    ``settle_tol``: the settle step of :func:`robot_ik.ik.loop.iterate`."""
    return iterate(
        problem,
        q0,
        make_step(problem),
        max_iter=max_iter,
        pos_tol=pos_tol,
        rot_tol=rot_tol,
        max_step=max_step,
        settle_tol=settle_tol,
    )
