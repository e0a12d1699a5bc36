"""Damped least squares: ``θ̇ = Jᵀ(JJᵀ + λI)⁻¹V`` (Wampler 1986; Nakamura & Hanafusa 1986).

Equivalently ``θ̇ = (JᵀJ + λI)⁻¹JᵀV``; the smaller of the two systems is factored
(Cholesky, the matrix is symmetric positive definite for λ > 0). ``V = -e``.

λ is either fixed (``damping``) or adaptive (``adaptive=True``, the default): λ grows only
near a singularity, from an estimate of the smallest squared singular value
``σ²_min``, as in Maciejewski & Klein (1988) and Chiaverini (1997):

    λ = damping + λ_max (1 - σ²_min / ε²)   if σ²_min < ε²,   else λ = damping.

``σ²_min`` is estimated by the smallest pivot ``L_ii²`` of the Cholesky factor of
``JJᵀ`` (or ``JᵀJ``): every pivot is at least the smallest eigenvalue, so a small pivot
proves that the Jacobian is near singular, and far from singularities the factor is reused
and the step is the pseudo-inverse step. Near one, ``‖θ̇‖ ≤ ‖V‖ / (2√λ)`` stays bounded
(Buss 2004).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv

from robot_ik.errors import InputError
from robot_ik.ik import kernel
from robot_ik.ik.loop import MAX_STEP, ClampedStep, LocalOutcome, Step, iterate
from robot_ik.ik.problem import IKProblem

FloatArray = NDArray[np.float64]
dot = np.dot

OPTIONS = frozenset({"damping", "adaptive", "epsilon", "lambda_max", "max_step", "settle_tol"})

__all__ = ["OPTIONS", "DLSRule", "dls_normal", "dls_step", "make_step", "run"]


def dls_step(
    J: FloatArray,
    v: FloatArray,
    *,
    damping: float = 0.0,
    adaptive: bool = True,
    epsilon: float = 0.01,
    lambda_max: float = 1e-4,
) -> FloatArray:
    """One damped least-squares step ``Jᵀ(JJᵀ + λI)⁻¹ v``.

    Args:
        J: Jacobian (m, n).
        v: task-space velocity (m,).
        damping: the fixed part of λ [units of J²].
        adaptive: add the singularity-dependent part of λ.
        epsilon: singular-region width ε on σ_min [units of J].
        lambda_max: largest added λ (at σ_min = 0).

    Returns:
        joint velocity (n,).
    """
    return _dls(J, v, damping, adaptive, epsilon * epsilon, lambda_max)


def _dls(
    J: FloatArray, v: FloatArray, damping: float, adaptive: bool, eps2: float, lambda_max: float
) -> FloatArray:
    m, n = J.shape
    wide = m <= n
    if wide:
        x = dls_normal(dot(J, J.T), v, damping, adaptive, eps2, lambda_max)
        return np.zeros(n) if x is None else dot(J.T, x)
    x = dls_normal(dot(J.T, J), dot(J.T, v), damping, adaptive, eps2, lambda_max)
    return np.zeros(n) if x is None else x


def _add_diagonal(A: FloatArray, value: float) -> FloatArray:
    """A C-contiguous copy of the square ``A`` with ``value`` added to its diagonal."""
    B = A.copy()
    B.reshape(-1)[:: B.shape[0] + 1] += value
    return B


def dls_normal(
    A: FloatArray,
    rhs: FloatArray,
    damping: float,
    adaptive: bool,
    eps2: float,
    lambda_max: float,
    *,
    deficient: bool = False,
) -> FloatArray | None:
    """Solve ``(A + λI) x = rhs`` for a normal matrix ``A`` (``JJᵀ`` or ``JᵀJ``), or ``None``.

    Cholesky (LAPACK ``dposv``) with λ = ``damping`` plus, when ``adaptive`` and the
    smallest pivot ``L_ii²`` of the factor is below ``eps2``, ``lambda_max (1 - L_ii²/eps2)``;
    if the matrix is still not positive definite, ``1e-9 · trace`` more. ``A`` is never
    changed (any view will do).
    ``deficient``: ``A`` is singular by construction (a rank bound below its size), so its
    smallest pivot is rounding noise (or the factorization fails) and the adaptive λ is
    ``lambda_max`` up to a relative 1e-12; the factorization that would find that out is
    skipped.
    ``None`` when even that fails (the caller takes a zero step).
    """
    if adaptive and deficient:
        A = _add_diagonal(A, damping + lambda_max)
        c, x, info = dposv(A, rhs, lower=1)
        adaptive = False  # the adaptive part is in
    else:
        if damping > 0.0:
            A = _add_diagonal(A, damping)
        c, x, info = dposv(A, rhs, lower=1)
    if adaptive:
        p = min(c.diagonal().tolist()) if info == 0 else 0.0
        s = p * p
        if s < eps2:
            A = _add_diagonal(A, lambda_max * (1.0 - s / eps2))
            c, x, info = dposv(A, rhs, lower=1)
    if info != 0:
        A = _add_diagonal(A, 1e-9 * max(float(A.trace()), 1e-12))
        c, x, info = dposv(A, rhs, lower=1)
        if info != 0:
            return None
    return x


@dataclass(frozen=True)
class DLSRule:
    """The DLS step with fixed settings, as a rule of the shared loop
    (:class:`~robot_ik.ik.loop.LinearRule`).

    Raises:
        InputError: ``damping < 0``, ``epsilon <= 0`` or ``lambda_max < 0``.
    """

    damping: float = 0.0
    adaptive: bool = True
    epsilon: float = 0.01
    lambda_max: float = 1e-4
    eps2: float = field(init=False, repr=False, compare=False)  # ε² [units of J²]
    # Per system size: the deficient case's shift and work matrix (see ``normal``).
    _kept: dict[int, tuple[FloatArray, FloatArray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        if self.damping < 0 or self.epsilon <= 0 or self.lambda_max < 0:
            raise InputError(
                f"dls needs damping >= 0, epsilon > 0, lambda_max >= 0; got damping="
                f"{self.damping}, epsilon={self.epsilon}, lambda_max={self.lambda_max}"
            )
        object.__setattr__(self, "eps2", self.epsilon * self.epsilon)

    def solve(self, J: FloatArray, v: FloatArray) -> FloatArray:
        """``Jᵀ(JJᵀ + λI)⁻¹ v`` (:func:`dls_step`)."""
        return _dls(J, v, self.damping, self.adaptive, self.eps2, self.lambda_max)

    def normal(self, A: FloatArray, b: FloatArray, *, deficient: bool = False) -> FloatArray | None:
        """``(A + λI)⁻¹ b`` for ``A = JᵀJ`` (:func:`dls_normal`).

        The common cases are done here with buffers kept per size, and give the same
        ``x`` as :func:`dls_normal`: a well-conditioned undamped ``A`` (one Cholesky,
        every pivot² ≥ ε²), and a ``deficient`` one (``A + (damping + λ_max) I`` in a
        kept buffer); anything else calls :func:`dls_normal`, which repeats the same
        sequence of operations.
        """
        if self.adaptive:
            if deficient:
                shift, B = self._buffers(A.shape[0])
                np.add(A, shift, out=B)
                _, x, info = dposv(B, b, lower=1)
                if info == 0:
                    return x
            elif self.damping == 0.0:
                c, x, info = dposv(A, b, lower=1)
                if info == 0:
                    p = min(c.diagonal().tolist())
                    if p * p >= self.eps2:
                        return x
        return dls_normal(
            A, b, self.damping, self.adaptive, self.eps2, self.lambda_max, deficient=deficient
        )

    def kernel_params(self) -> tuple[int, float, bool, float, float]:
        """The rule for the compiled step (:func:`robot_ik.ik.kernel.normal_solve`)."""
        return kernel.RULE_DLS, self.damping, self.adaptive, self.eps2, self.lambda_max

    def _buffers(self, n: int) -> tuple[FloatArray, FloatArray]:
        """``(damping + λ_max) I`` and a work matrix, both ``n × n``, made once per size."""
        kept = self._kept.get(n)
        if kept is None:
            kept = ((self.damping + self.lambda_max) * np.eye(n), np.zeros((n, n)))
            self._kept[n] = kept
        return kept


def make_step(problem: IKProblem, **settings: Any) -> Step:
    """The clamped DLS step function for :func:`robot_ik.ik.loop.iterate`."""
    return ClampedStep(problem, DLSRule(**settings))


def run(
    problem: IKProblem,
    q0: FloatArray,
    *,
    max_iter: int,
    pos_tol: float,
    rot_tol: float,
    damping: float = 0.0,
    adaptive: bool = True,
    epsilon: float = 0.01,
    lambda_max: float = 1e-4,
    max_step: float = MAX_STEP,
    settle_tol: float | None = None,
) -> LocalOutcome:
    """Iterate DLS steps from ``q0`` (see the module docstring); ``settle_tol``: the
    settle step of :func:`robot_ik.ik.loop.iterate`."""
    rule = DLSRule(damping=damping, adaptive=adaptive, epsilon=epsilon, lambda_max=lambda_max)
    return iterate(
        problem,
        q0,
        ClampedStep(problem, rule),
        max_iter=max_iter,
        pos_tol=pos_tol,
        rot_tol=rot_tol,
        max_step=max_step,
        settle_tol=settle_tol,
    )
