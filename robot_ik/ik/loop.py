"""The one local loop of the Jacobian methods (pinv, dls, nullspace, qp).

Each method supplies a *step*: ``dq = step(J, e, q)`` over the active dofs, from the
stacked Jacobian ``J`` (m, na) and error ``e`` (m,) at ``q``. The loop evaluates the
tasks' errors (one ``mj_kinematics``), keeps the best iterate, stops early on
convergence or a stall, and only then evaluates the Jacobians (``mj_comPos`` and the
tasks' Jacobian rows), bounds the step (``‖dq‖₂ ≤ max_step``) so that no step blows up,
and projects every iterate into the joint limits. Every task type goes through the same
loop: it sees a task only through :meth:`~robot_ik.ik.tasks.Task.write_error` and
:meth:`~robot_ik.ik.tasks.Task.write_jacobian`.

The step of ``dls`` and ``pinv`` is :class:`ClampedStep`: a linear rule (:class:`LinearRule`)
on the normal equations with joint clamping. Its :meth:`ClampedStep.advance` takes the
whole iteration after the tasks' rows (the step, its bound and the integration) in one
compiled call (:func:`robot_ik.ik.kernel.advance`); a step of another method is a plain
function, and the loop bounds and integrates its ``dq`` itself (:func:`advancer`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from robot_ik.ik import kernel
from robot_ik.ik.problem import IKProblem

FloatArray = NDArray[np.float64]
Step = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]
#: ``advance(q, max_step)``: the next iterate after a step from ``q`` (the tasks' rows
#: written at ``q``), or ``None`` when the step is not finite.
Advance = Callable[[FloatArray, float], FloatArray | None]

#: Default bound on ``‖dq‖₂`` per iteration [rad or m] of the Jacobian methods.
MAX_STEP = 0.5
#: Default number of iterations without a 0.1 % cost decrease before a solve stops.
PATIENCE = 8

__all__ = [
    "MAX_STEP",
    "PATIENCE",
    "Advance",
    "ClampedStep",
    "LinearRule",
    "LocalOutcome",
    "Loop",
    "Step",
    "advancer",
    "clamp_normal",
    "clamp_step",
    "iterate",
]


class LinearRule(Protocol):
    """A step rule of a Jacobian method: ``solve(J, v)`` gives ``dq`` with ``J dq ≈ v``;
    ``normal(A, b)`` gives the same ``dq`` from the normal equations ``A = JᵀJ``,
    ``b = Jᵀv`` of a tall ``J`` (``None``: a zero step); ``deficient=True`` tells it
    that ``A`` is singular by construction (the tasks' rank bound is below ``n``), so a
    rule that tests for singularity may skip the test."""

    def solve(self, J: FloatArray, v: FloatArray) -> FloatArray:
        """``dq`` (n,) for ``J`` (m, n) and ``v`` (m,)."""
        ...

    def normal(self, A: FloatArray, b: FloatArray, *, deficient: bool = False) -> FloatArray | None:
        """``dq`` (n,) from ``A`` (n, n) and ``b`` (n,), or ``None``."""
        ...

    def kernel_params(self) -> tuple[int, float, bool, float, float]:
        """The rule for the compiled step: ``(code, damping, adaptive, ε², λ_max)``
        with ``code`` one of :data:`robot_ik.ik.kernel.RULE_DLS` / ``RULE_PINV``."""
        ...


class LocalOutcome(NamedTuple):
    """Result of one local solve (the solvers turn it into an :class:`IKResult`)."""

    q: FloatArray
    converged: bool
    position_error: float
    orientation_error: float
    iterations: int
    cost: float


def iterate(
    problem: IKProblem,
    q0: FloatArray,
    step: Step,
    *,
    max_iter: int,
    pos_tol: float,
    rot_tol: float,
    max_step: float = MAX_STEP,
    settled: Callable[[], bool] | None = None,
    patience: int = PATIENCE,
    settle_tol: float | None = None,
) -> LocalOutcome:
    """Run ``q ← clip(q ⊕ step(J, e, q))`` until the tolerances are met.

    Args:
        problem: the built problem.
        q0: start (nq,), validated and inside the limits.
        step: the method's step function.
        max_iter: iteration cap.
        pos_tol: position tolerance [m].
        rot_tol: orientation tolerance [rad].
        max_step: bound on ``‖dq‖₂`` per iteration [rad or m].
        settled: extra condition for convergence (e.g. the null-space motion has died out).
        patience: iterations without a 0.1 % cost decrease before giving up (stall).
        settle_tol: with ``max_iter >= 2``, the last iteration is a *settle step*: it is
            taken from the best iterate so far, once the others end unconverged (cap or
            stall), and the solve also counts as converged when that step lowered the
            best cost by at most this fraction of it (the relative function-reduction
            stopping test, Dennis & Schnabel 1983, sec. 7.2: targets that cannot all be
            met leave a residual however long the solve runs). The same as a solve of
            ``max_iter - 1`` iterations, then one more from its result, without
            evaluating that result twice.
    """
    loop = Loop(
        problem, step, max_step=max_step, settled=settled, patience=patience, settle_tol=settle_tol
    )
    return loop.run(q0, max_iter, pos_tol, rot_tol)


class Loop:
    """:func:`iterate` with the problem, the step and the settings bound once, for a
    caller that solves again and again (an :class:`~robot_ik.ik.solve.IKSolver`):
    ``run(q0, max_iter, pos_tol, rot_tol)`` is ``iterate(problem, q0, step, ...)``."""

    def __init__(
        self,
        problem: IKProblem,
        step: Step,
        *,
        max_step: float = MAX_STEP,
        settled: Callable[[], bool] | None = None,
        patience: int = PATIENCE,
        settle_tol: float | None = None,
    ) -> None:
        self.problem = problem
        self.advance = advancer(problem, step)
        # What every run reads, fetched once: (settings, the problem's operations).
        self._bound = (
            (max_step, settled, patience, settle_tol),
            (problem.primary.e, problem.errors_at, problem.jacobian_here),
        )

    def run(self, q0: FloatArray, max_iter: int, pos_tol: float, rot_tol: float) -> LocalOutcome:
        """The local solve from ``q0`` (see :func:`iterate` for the arguments)."""
        (max_step, settled, patience, settle_tol), (e, ev, jac) = self._bound
        advance, frame_tasks = self.advance, self.problem.frame_tasks
        keep = self.problem.start_rows  # the start's rows, for a caller that asked
        settling = settle_tol is not None and max_iter >= 2
        limit = max_iter - 1 if settling else max_iter
        before = -1.0  # the best cost before the settle step (-1: not taken yet)
        # Every iterate is a new array (advance), so the best one is kept by reference.
        q = best_q = q0.copy()
        best = best_pe = best_re = math.inf
        since = it = 0
        converged = False
        while True:
            pe, re = ev(q)
            c = float(e.dot(e))  # the method: no array-function dispatch
            if c < best:
                since = 0 if c < 0.999 * best else since + 1
                best_q, best, best_pe, best_re = q, c, pe, re
            else:
                since += 1
            # A problem of joint-space tasks only (posture) is met when its cost is.
            met = (pe <= pos_tol and re <= rot_tol) if frame_tasks else c <= pos_tol * pos_tol
            converged = met and (settled is None or settled())
            stop = it >= limit or since > patience
            if not converged and stop:
                converged = met
            if converged:
                best_q, best, best_pe, best_re = q, c, pe, re
                break
            if stop:
                if not settling or before >= 0.0:
                    break
                before = best
                limit, since = it + 1, 0
                if c != best:  # the settle step starts from the best iterate
                    q = best_q
                    ev(q)
            jac()
            if keep is not None:
                keep[0][:], keep[1][:], keep[2][:] = q, e, self.problem.primary.J
                keep = None
            nxt = advance(q, max_step)
            if nxt is None:  # NaN or inf: never take the step
                break
            q = nxt
            it += 1
        if not converged and before >= 0.0 and settle_tol is not None:
            converged = before - best <= settle_tol * before
        return LocalOutcome(best_q, converged, best_pe, best_re, it, best)


def advancer(problem: IKProblem, step: Step) -> Advance:
    """The loop's ``advance(q, max_step)`` for ``step``: its own (:meth:`ClampedStep.make_advance`,
    the compiled step) when it has one, else ``q ⊕ dq`` with ``dq = step(J, e, q)``
    scaled to ``‖dq‖₂ ≤ max_step`` and the result clipped into the limits."""
    make: Callable[[], Advance] | None = getattr(step, "make_advance", None)
    if make is not None:
        return make()
    e, J, integ = problem.primary.e, problem.primary.Ja, problem.integrate
    sqrt = math.sqrt

    def advance(q: FloatArray, max_step: float) -> FloatArray | None:
        dq = step(J, e, q)
        m = sqrt(float(dq.dot(dq)))
        if not m < 1e300:  # NaN or inf
            return None
        if m > max_step:
            dq *= max_step / m
        return integ(q, dq)

    return advance


def clamp_step(
    J: FloatArray,
    v: FloatArray,
    dq: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    solve_v: Callable[[FloatArray, FloatArray], FloatArray],
    passes: int = 2,
) -> FloatArray:
    """Re-solve a step ``dq`` of ``J dq ≈ v`` whose joints cross ``lo ≤ dq ≤ hi``.

    A joint whose step would cross its limit is clamped onto the limit, its motion is
    removed from the task velocity (``v ← v - J_i Δθ_i``) and the step is solved again
    over the remaining joints (joint clamping, as in Baerlocher & Boulic 2004, "An
    inverse kinematics architecture enforcing an arbitrary number of strict priority
    levels"). Without it a clipped joint leaves the others chasing a step it cannot make.
    At most ``passes`` re-solves; what still crosses after them is clipped.
    """
    # Plain Python on a handful of floats: cheaper than numpy's per-call overhead.
    n = dq.shape[0]
    d = dq.tolist()
    lo_l, hi_l = lo.tolist(), hi.tolist()
    fixed = [False] * n
    for _ in range(passes):
        newly = False
        for i in range(n):
            if not fixed[i] and (d[i] < lo_l[i] or d[i] > hi_l[i]):
                fixed[i] = True
                newly = True
                d[i] = lo_l[i] if d[i] < lo_l[i] else hi_l[i]
        if not newly:
            break
        fix = [i for i in range(n) if fixed[i]]
        free = [i for i in range(n) if not fixed[i]]
        if not free:
            break
        v2 = v.copy()
        for i in fix:
            v2 -= J[:, i] * d[i]
        x = solve_v(J[:, free], v2).tolist()
        for k, i in enumerate(free):
            d[i] = x[k]
    return np.array([min(max(d[i], lo_l[i]), hi_l[i]) for i in range(n)])


def clamp_normal(
    A: FloatArray,
    b: FloatArray,
    dq: FloatArray,
    lo: FloatArray | list[float],
    hi: FloatArray | list[float],
    normal: Callable[[FloatArray, FloatArray], FloatArray | None],
    passes: int = 2,
) -> FloatArray:
    """:func:`clamp_step` on the normal equations ``A dq = b`` (``A = JᵀJ``, ``b = Jᵀv``
    of a tall ``J``): the re-solve over the free joints takes the blocks of the same
    ``A`` (``J_freeᵀ J_free = A[free, free]``, ``J_freeᵀ (v - J_fix d_fix) = b[free] -
    A[free, fix] d_fix``) instead of slicing and multiplying ``J`` again. ``normal`` is
    the step rule on a formed normal matrix (``None``: a zero step). The bounds ``lo``,
    ``hi`` may be arrays or lists of floats.

    Plain Python on the handful of floats, as :func:`clamp_step`."""
    d: list[float] = dq.tolist()
    lo_l: list[float] = lo if isinstance(lo, list) else lo.tolist()
    hi_l: list[float] = hi if isinstance(hi, list) else hi.tolist()
    free = list(range(len(d)))
    fix: list[int] = []
    Al: list[list[float]] = []
    bl: list[float] = []
    for _ in range(passes):
        keep = []
        for i in free:
            if d[i] < lo_l[i]:
                d[i] = lo_l[i]
                fix.append(i)
            elif d[i] > hi_l[i]:
                d[i] = hi_l[i]
                fix.append(i)
            else:
                keep.append(i)
        if len(keep) == len(free) or not keep:
            break
        free = keep
        if not Al:
            Al, bl = A.tolist(), b.tolist()
        rhs = []
        for i in free:  # b_R - A_RF d_F (a plain loop: cheaper than sum() of a generator)
            row, acc = Al[i], 0.0
            for j in fix:
                acc += row[j] * d[j]
            rhs.append(bl[i] - acc)
        x = normal(A.take(free, axis=0).take(free, axis=1), np.array(rhs))
        for i, y in zip(free, [0.0] * len(free) if x is None else x.tolist(), strict=True):
            d[i] = y
    return np.array(
        [a if x < a else (b if x > b else x) for x, a, b in zip(d, lo_l, hi_l, strict=True)]
    )


class ClampedStep:
    """The step ``dq = rule(J, -e)`` with joint clamping, for :func:`iterate`.

    The arithmetic is :func:`robot_ik.ik.kernel.advance`, one compiled call: on a tall
    ``J`` the rule on ``JᵀJ`` formed once and :func:`clamp_normal`'s re-solves on its
    blocks, else the rule on ``J`` and :func:`clamp_step`'s (those two functions are the
    same rules in Python). :meth:`advance` also bounds the step and integrates it; called,
    the object returns the step ``dq`` alone. Owns its buffers (one problem, one solve at
    a time).
    """

    def __init__(self, problem: IKProblem, rule: LinearRule) -> None:
        self.problem = problem
        self.rule = rule
        self.scalar = problem.scalar
        stack = problem.primary
        self.J, self.e = stack.J, stack.e
        dofs = problem.active_dofs
        n = problem.na
        # Row 0: where each active dof's coordinate sits in what the kernel integrates
        # (q itself on scalar robots, else the active values); row 1: its column in J.
        self.index = np.ascontiguousarray(
            np.stack([dofs if problem.scalar else np.arange(n), dofs]), dtype=np.int64
        )
        code, damping, adaptive, eps2, lambda_max = rule.kernel_params()
        # The kernel's state: the settings, the limits, then the step it writes.
        state = np.zeros(kernel.PARAMS + 3 * n)
        state[kernel.P_RULE] = code
        state[kernel.P_DAMPING] = damping
        state[kernel.P_ADAPTIVE] = float(adaptive)
        state[kernel.P_EPS2] = eps2
        state[kernel.P_LAMBDA_MAX] = lambda_max
        state[kernel.P_RANK] = stack.rank
        state[kernel.P_LIMITED] = float(problem.limited.any())
        state[kernel.P_ALL_ACTIVE] = float(problem.all_active)
        state[kernel.PARAMS : kernel.PARAMS + n] = problem.lower
        state[kernel.PARAMS + n : kernel.PARAMS + 2 * n] = problem.upper
        self.state = state
        self.dq = state[kernel.PARAMS + 2 * n :]  # a view: the step the kernel wrote

    def advance(self, q: FloatArray, max_step: float) -> FloatArray | None:
        """The next iterate ``clip(q ⊕ dq)`` (a new array) with ``‖dq‖₂ ≤ max_step``, or
        ``None`` when the step is not finite."""
        if self.scalar:
            out = q.copy()
            ok = kernel.advance(self.J, self.e, q, self.index, self.state, max_step, out)
            return out if ok else None
        theta = self.problem.active_values(q)
        ok = kernel.advance(self.J, self.e, theta, self.index, self.state, max_step, theta.copy())
        return self.problem.integrate(q, self.dq.copy()) if ok else None

    def make_advance(self) -> Advance:
        """:meth:`advance` as a closure over the buffers (what :func:`advancer` gives
        the loop)."""
        if not self.scalar:
            return self.advance
        J, e, index, state, run = self.J, self.e, self.index, self.state, kernel.advance

        def advance(q: FloatArray, max_step: float) -> FloatArray | None:
            out = q.copy()
            return out if run(J, e, q, index, state, max_step, out) else None

        return advance

    def __call__(self, J: FloatArray, e: FloatArray, q: FloatArray) -> FloatArray:
        """The clamped step ``dq`` (na,) at ``q`` for the active columns ``J`` (m, na)
        and the error ``e`` (m,), unbounded (a plain :data:`Step`)."""
        x = q if self.scalar else self.problem.active_values(q)
        state = self.state.copy()
        state[kernel.P_ALL_ACTIVE] = 1.0  # J holds the active columns already
        Jc, ec = np.ascontiguousarray(J, dtype=float), np.ascontiguousarray(e, dtype=float)
        kernel.advance(Jc, ec, x, self.index, state, math.inf, x.copy())
        return state[kernel.PARAMS + 2 * self.problem.na :].copy()
