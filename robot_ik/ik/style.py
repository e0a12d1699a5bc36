"""Style-based IK: a probability model of poses learned from example motion (Grochow,
Martin, Hertzmann & Popović 2004, "Style-based inverse kinematics").

IK with a :class:`StyleTask` returns the most likely pose that meets the other tasks, so
a few constraints (a headset and two hand controllers) give a natural whole pose.

**Features.** A pose ``q`` is compared to the examples through a feature vector
``y(q) = q ⊖ q_ref`` over the prior's joints: the angle difference of a hinge or slide,
and for a ball joint the rotation vector ``log(q_ref⁻¹ q)`` [rad] in the tangent space at
the examples' mean rotation (never raw quaternion components). Free joints (a robot's
base, a figure's root) are left out: where the body stands is not style. The Jacobian
``∂y/∂dq`` is the identity for scalar joints and ``J_r⁻¹(y)`` for a ball joint.

**Models** (``StylePrior.fit(..., method=...)``):

* ``"pca"``: probabilistic PCA (Tipping & Bishop 1999): ``y = μ + U_k x + ε`` with a
  Gaussian latent ``x ~ N(0, Λ_k - σ²I)`` and isotropic noise ``σ²``, so
  ``y ~ N(μ, Σ)``, ``Σ = U diag(λ̃) Uᵀ``. The negative log-likelihood is closed-form,
  ``NLL(y) = ½ (y - μ)ᵀ Σ⁻¹ (y - μ) + ½ ln|2πΣ|``, and so is its gradient; the task's
  residual is ``r = diag(λ̃)^(-1/2) Uᵀ (y - μ)`` (``½‖r‖²`` is the NLL up to a constant).
* ``"sgplvm"``: the scaled Gaussian process latent variable model of the paper. Latent
  positions ``X`` (d-dimensional) of an active set of M examples, kernel
  ``k(x, x') = α exp(-γ/2 ‖x - x'‖²) + δ β⁻¹`` and per-feature scales ``w`` maximize
  the likelihood (``L_GP = D/2 ln|K| + ½ Σ_k w_k² Y_kᵀ K⁻¹ Y_k + ½ Σ‖x_i‖² + ln αβγ
  - M ln|W|``, by SciPy's L-BFGS with the analytic gradient). A pose's cost is the
  paper's ``L_IK(x, y) = ‖W(y - f(x))‖² / 2σ²(x) + D/2 ln σ²(x) + ½‖x‖²`` with the GP
  mean ``f(x) = μ + Yᵀ K⁻¹ k(x)`` and variance ``σ²(x) = k(x, x) - k(x)ᵀ K⁻¹ k(x)``,
  minimized over the latent ``x``. The task's residual is
  ``r = [W(y - f(x*))/σ(x*); x*; √(D ln(β σ²(x*)))]`` with ``½‖r‖² = L_IK + const``, and
  its Jacobian the ``y`` part only: at the inner minimum ``x*`` the terms through ``x``
  vanish (envelope theorem), so ``rᵀ ∂r/∂q`` is the exact gradient of the profile
  ``min_x L_IK``. Each evaluation moves ``x*`` by a damped Gauss-Newton step from the
  previous one, whose kernel vector it reuses (or from the nearest active example when
  that example changed and is better by a nat), so a tracking loop pays about one kernel
  vector per IK iteration.

**Temporal parts** (optional, for tracking a sequence from a few points; each conditions
a frame on past frames only):

* point matching (``match_frames=...``): the mean features ``ŷ`` of the ``k`` examples
  whose tracked points, now and some frames back, are nearest the tracked ones, and the
  Gaussian ``y ~ N(ŷ, S)`` with the examples' residual covariance ``S`` (the
  nearest-neighbour control of Chai & Hodgins 2005, "Performance animation from
  low-dimensional control signals"); the task's rows ``L⁻¹ (y - ŷ)``, ``S = L Lᵀ``;
* latent linear dynamics (``dynamics_order=p``): ``z_t ~ N(A h_t + b, Q)`` on the
  examples' principal coordinates ``z``, ``h_t`` the last ``p`` frames' ``z``, ``A``,
  ``b`` by least squares within each example clip; the rows ``L⁻¹ (z - A h_t - b)``.

:class:`StyleTask` puts a prior into any IK problem (``optimize``, ``dls``, the second
level of ``nullspace`` via ``solve(..., secondary=[...])``) with a weight; a tracking loop
gives its temporal parts the points (:meth:`StyleTask.observe`) and poses
(:meth:`StyleTask.advance`) of the frames.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError, ModelError
from robot_ik.ik.tasks import Task, Writer, WriterTask, check_weight, so3_jacobian_inverse
from robot_ik.robot import Joint, Robot

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
PriorMethod = Literal["pca", "sgplvm"]
PRIOR_METHODS = ("pca", "sgplvm")
_FORMAT = 1
_LATENT_TOL = 1e-10
"""Smallest predicted decrease of ``L_IK`` [nat] for which the latent solve takes a step."""

__all__ = [
    "PRIOR_METHODS",
    "StylePrior",
    "StyleTask",
    "advance_tasks",
    "bundled_prior",
    "bundled_priors",
    "load_prior",
    "observe_tasks",
]


# ------------------------------------------------------------------- features
@dataclass(frozen=True)
class _Features:
    """The feature map of a prior bound to one robot.

    With a free base the first three features are the base's height [m] and the x, y
    components of the world's up axis seen from the base (its tilt), which do not depend
    on where the robot stands or which way it faces.
    """

    q_ref: FloatArray  # (nq,) the robot's q with the prior's reference joint values
    dofs: NDArray[np.int_]  # (D - nb,) robot dofs of the joint features
    balls: tuple[int, ...]  # offsets of ball joints among the joint features
    base: tuple[int, int] | None  # (qpos_adr, dof_adr) of the free base, if modelled

    @property
    def nb(self) -> int:
        return 0 if self.base is None else 3

    def y(self, model: mujoco.MjModel, q: FloatArray, buf: FloatArray) -> FloatArray:
        """Features (D,) of ``q`` (nq,); ``buf`` is an (nv,) scratch vector."""
        mujoco.mj_differentiatePos(model, buf, 1.0, self.q_ref, q)
        joints = buf[self.dofs]
        if self.base is None:
            return joints
        a = self.base[0]
        u = _up_in_base(q[a + 3 : a + 7])
        return np.concatenate([[q[a + 2], u[0], u[1]], joints])

    def jac(self, y: FloatArray, q: FloatArray, nv: int) -> FloatArray:
        """``∂y/∂dq`` (D, nv) at ``q`` with features ``y``."""
        nb = self.nb
        J = np.zeros((nb + len(self.dofs), nv))
        J[nb + np.arange(len(self.dofs)), self.dofs] = 1.0
        for b in self.balls:
            d = self.dofs[b : b + 3]
            J[nb + b : nb + b + 3, d] = so3_jacobian_inverse(y[nb + b : nb + b + 3], 1.0)
        if self.base is not None:
            a, v = self.base
            u = _up_in_base(q[a + 3 : a + 7])
            J[0, v + 2] = 1.0  # the free joint's linear dofs are world-aligned
            # u = Rᵀ e_z; with R ← R exp(δ), u ← u + u × δ = u + [u]× δ
            J[1:3, v + 3 : v + 6] = np.array(
                [[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]]
            )[:2]
        return J


def _up_in_base(quat: FloatArray) -> FloatArray:
    """The world's z axis in the frame of a body with orientation ``quat`` (w, x, y, z)."""
    w, x, y, z = quat.tolist()
    n2 = w * w + x * x + y * y + z * z
    # third row of R(quat), i.e. Rᵀ e_z
    return np.array([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]) / n2


def _mean_quaternion(quats: FloatArray) -> FloatArray:
    """The normalized mean of sign-aligned unit quaternions (F, 4) (w, x, y, z)."""
    q = np.array(quats, dtype=float)
    q *= np.where(q @ q[0] < 0.0, -1.0, 1.0)[:, None]
    m = q.mean(axis=0)
    n = float(np.linalg.norm(m))
    return m / n if n > 1e-9 else q[0]


# --------------------------------------------------------------------- models
@dataclass(frozen=True)
class _PCA:
    """Probabilistic PCA over features: ``y ~ N(mean, U diag(var) Uᵀ)``."""

    mean: FloatArray  # (D,)
    basis: FloatArray  # (D, D) eigenvectors as columns, principal first
    var: FloatArray  # (D,) λ̃: the k principal variances, then σ²
    k: int

    @property
    def dim(self) -> int:
        return len(self.mean)

    def residual(self, y: FloatArray, _state: _LatentState) -> tuple[FloatArray, FloatArray]:
        A = self.basis.T / np.sqrt(self.var)[:, None]
        return A @ (y - self.mean), A

    def nll(self, y: FloatArray) -> tuple[float, FloatArray]:
        """NLL and its gradient in ``y``."""
        z = self.basis.T @ (y - self.mean) / self.var
        quad = float((y - self.mean) @ (self.basis @ z))
        const = float(np.log(2.0 * math.pi * self.var).sum())
        return 0.5 * (quad + const), self.basis @ z


@dataclass
class _LatentState:
    """What a tracking loop's latent solve carries from one call to the next."""

    point: _LatentPoint | None = None  # the last latent minimizer
    near: int = -1  # the active example nearest the last features

    @property
    def x(self) -> FloatArray | None:
        return None if self.point is None else self.point.x


def _solve_spd(H: FloatArray, g: FloatArray) -> FloatArray:
    """``H⁻¹ g`` for a small symmetric positive definite ``H`` (LAPACK ``posv``)."""
    from scipy.linalg.lapack import dposv

    _, x, info = dposv(H, g)
    if info != 0:  # not positive definite: the least-squares solution
        x = np.linalg.lstsq(H, g, rcond=None)[0]
    return np.asarray(x, dtype=float)


@dataclass(frozen=True)
class _LatentPoint:
    """The SGPLVM's quantities at one latent point ``x`` for features ``y``."""

    x: FloatArray  # (d,)
    diff: FloatArray  # (M, d) x - X
    k: FloatArray  # (M,) kernel vector k(x)
    Kk: FloatArray  # (M,) K⁻¹ k(x)
    f: FloatArray  # (D,) GP mean f(x)
    u: FloatArray  # (D,) W (y - f(x))
    s2: float  # σ²(x)
    L: float  # L_IK(x, y)


def _scored(
    x: FloatArray,
    diff: FloatArray,
    k: FloatArray,
    Kk: FloatArray,
    f: FloatArray,
    s2: float,
    y: FloatArray,
    w: FloatArray,
) -> _LatentPoint:
    """The latent point with its kernel quantities, ``u = W (y - f)`` and ``L_IK``."""
    u = w * (y - f)
    L = 0.5 * float(u @ u) / s2 + 0.5 * len(y) * math.log(s2) + 0.5 * float(x @ x)
    return _LatentPoint(x, diff, k, Kk, f, u, s2, L)


@dataclass(frozen=True)
class _GP:
    """A fitted SGPLVM (see the module docstring); arrays over the active set."""

    mean: FloatArray  # (D,)
    X: FloatArray  # (M, d) latent positions
    Yc: FloatArray  # (M, D) centred features
    w: FloatArray  # (D,) feature scales
    alpha: float
    beta: float
    gamma: float
    Kinv: FloatArray = field(repr=False)  # (M, M)
    KinvY: FloatArray = field(repr=False)  # (M, D)
    Wy: FloatArray = field(repr=False)  # (M, D) scaled examples, for the nearest start
    inner_steps: int = 1

    @property
    def dim(self) -> int:
        return len(self.mean) + self.X.shape[1] + 1

    # ----- the latent cost L_IK(x, y) and its x-gradient
    def _point(self, x: FloatArray, y: FloatArray) -> _LatentPoint:
        """Everything ``L_IK`` and its gradient need at latent ``x``: one kernel vector."""
        diff = x[None, :] - self.X
        k = self.alpha * np.exp(-0.5 * self.gamma * np.einsum("md,md->m", diff, diff))
        Kk = self.Kinv @ k
        s2 = max(self.alpha + 1.0 / self.beta - float(k @ Kk), 1.0 / self.beta)
        return _scored(x, diff, k, Kk, self.mean + self.KinvY.T @ k, s2, y, self.w)

    def _rescored(self, p: _LatentPoint, y: FloatArray) -> _LatentPoint:
        """The point ``p`` (its kernel quantities depend on ``x`` only) for features ``y``."""
        return _scored(p.x, p.diff, p.k, p.Kk, p.f, p.s2, y, self.w)

    def cost(self, x: FloatArray, y: FloatArray) -> float:
        return self._point(x, y).L

    def _gradient(self, p: _LatentPoint) -> tuple[FloatArray, FloatArray]:
        """``∂L/∂x`` and the Gauss-Newton matrix of the data term at ``p``."""
        dk = -self.gamma * p.k[:, None] * p.diff  # (M, d)
        du = -self.w[:, None] * (self.KinvY.T @ dk)  # ∂u/∂x (D, d)
        ds2 = -2.0 * p.Kk @ dk  # (d,)
        uu = float(p.u @ p.u)
        g = du.T @ p.u / p.s2 + (0.5 * len(p.u) / p.s2 - 0.5 * uu / (p.s2 * p.s2)) * ds2 + p.x
        H = du.T @ du / p.s2 + np.eye(len(p.x))
        return g, H

    def cost_grad(self, x: FloatArray, y: FloatArray) -> tuple[float, FloatArray, FloatArray]:
        """``L_IK``, ``∂L/∂x`` and the Gauss-Newton matrix of the data term."""
        p = self._point(x, y)
        return (p.L, *self._gradient(p))

    def argmin(
        self,
        y: FloatArray,
        x0: FloatArray | None,
        steps: int,
        *,
        state: _LatentState | None = None,
    ) -> _LatentPoint:
        """A latent point near ``argmin_x L_IK(x, y)``: from ``x0``, or from the nearest
        active example where that is better by more than one nat (so that successive
        calls do not flip between two minima), ``steps`` damped Gauss-Newton steps.
        With a ``state`` of the previous call (whose point is ``x0``) the nearest example
        is tried only when it is another one than then, and the kernel vector at ``x0``
        is reused. Each step costs one kernel vector when its full length is accepted."""
        i = int(np.argmin(((self.Wy - self.w * y) ** 2).sum(axis=1)))
        fresh = x0 is None or state is None or state.near != i
        if state is not None:
            state.near = i
        if x0 is not None and state is not None and state.point is not None and x0 is state.point.x:
            cur = self._rescored(state.point, y)
        else:
            cur = self._point(self.X[i] if x0 is None else x0, y)
        if x0 is not None and fresh:
            near = self._point(self.X[i], y)
            if near.L + 1.0 <= cur.L:
                cur = near
        for _ in range(steps):
            g, H = self._gradient(cur)
            dx = -_solve_spd(H, g)
            if -float(g @ dx) < _LATENT_TOL:  # at the minimum: no step can lower L
                break
            t = 1.0
            for _ in range(6):
                cand = self._point(cur.x + t * dx, y)
                if cand.L < cur.L:
                    cur = cand
                    break
                t *= 0.5
            else:
                break
        return cur

    def residual(self, y: FloatArray, state: _LatentState) -> tuple[FloatArray, FloatArray]:
        p = self.argmin(y, state.x, self.inner_steps, state=state)
        state.point = p
        s = math.sqrt(p.s2)
        D, d = len(y), len(p.x)
        r = np.concatenate([p.u / s, p.x, [math.sqrt(max(D * math.log(self.beta * p.s2), 0.0))]])
        Ry = np.zeros((D + d + 1, D))
        Ry[np.arange(D), np.arange(D)] = self.w / s
        return r, Ry

    def nll(self, y: FloatArray) -> tuple[float, FloatArray]:
        """``min_x L_IK(x, y)`` (solved tightly) and its gradient in ``y``."""
        from scipy.optimize import minimize

        p = self.argmin(y, None, 10)
        res = minimize(
            lambda z: self.cost_grad(z, y)[:2],
            p.x,
            jac=True,
            method="BFGS",
            options={"gtol": 1e-10},
        )
        tight = self._point(res.x, y)
        p = tight if tight.L <= p.L else p
        return p.L, self.w * p.u / p.s2


# ----------------------------------------------------------------- SGPLVM fit
def _gp_objective(theta: FloatArray, Y: FloatArray, d: int) -> tuple[float, FloatArray]:
    """``L_GP`` and its gradient in ``theta = [X.ravel(), ln α, ln β, ln γ, ln w]``."""
    M, D = Y.shape
    X = theta[: M * d].reshape(M, d)
    la, lb, lg = theta[M * d : M * d + 3]
    lw = theta[M * d + 3 :]
    a, b, g, w = math.exp(la), math.exp(lb), math.exp(lg), np.exp(lw)
    sq = ((X[:, None, :] - X[None, :, :]) ** 2).sum(axis=2)
    Kr = a * np.exp(-0.5 * g * sq)
    K = Kr + (1.0 / b) * np.eye(M)
    try:
        c = np.linalg.cholesky(K)
    except np.linalg.LinAlgError:
        return 1e300, np.zeros_like(theta)
    Kinv = np.linalg.solve(c.T, np.linalg.solve(c, np.eye(M)))
    Z = Y * w
    KZ = Kinv @ Z
    logdet = 2.0 * float(np.log(np.diag(c)).sum())
    L = 0.5 * D * logdet + 0.5 * float((Z * KZ).sum()) + 0.5 * float((X * X).sum())
    L += la + lb + lg - M * float(lw.sum())
    G = 0.5 * (D * Kinv - KZ @ KZ.T)
    A = G * Kr
    dX = -2.0 * g * (A.sum(axis=1)[:, None] * X - A @ X) + X
    grad = np.concatenate(
        [
            dX.ravel(),
            [
                float(A.sum()) + 1.0,
                -float(np.trace(G)) / b + 1.0,
                g * float((A * (-0.5 * sq)).sum()) + 1.0,
            ],
            w * w * (Y * (Kinv @ Y)).sum(axis=0) - M,
        ]
    )
    return L, grad


def _farthest_points(Y: FloatArray, m: int, seed: int) -> NDArray[np.int_]:
    """Indices of ``m`` rows of ``Y`` chosen by farthest-point sampling."""
    rng = np.random.default_rng(seed)
    idx = [int(rng.integers(len(Y)))]
    dist = ((Y - Y[idx[0]]) ** 2).sum(axis=1)
    for _ in range(m - 1):
        i = int(np.argmax(dist))
        idx.append(i)
        dist = np.minimum(dist, ((Y - Y[i]) ** 2).sum(axis=1))
    return np.array(sorted(idx), dtype=int)


def _fit_gp(Y: FloatArray, *, latent_dim: int, active: int, max_iter: int, seed: int) -> _GP:
    from scipy.optimize import minimize

    mean = Y.mean(axis=0)
    Yc_all = Y - mean
    std = np.maximum(Yc_all.std(axis=0), 5e-2)  # [rad]; a joint that never moves stays stiff
    m = min(int(active), len(Y))
    sel = _farthest_points(Yc_all / std, m, seed)
    Yc = Yc_all[sel]
    d = int(latent_dim)
    # Initial latent positions: PCA of the scaled examples, unit variance along the first.
    u, s, _ = np.linalg.svd(Yc / std, full_matrices=False)
    X0 = u[:, :d] * s[:d]
    X0 = X0 / max(float(X0[:, 0].std()), 1e-9)
    if X0.shape[1] < d:
        X0 = np.hstack([X0, np.zeros((m, d - X0.shape[1]))])
    lw0 = np.log(1.0 / std)
    theta0 = np.concatenate([X0.ravel(), [0.0, math.log(100.0), 0.0], lw0])
    # Bounds keep the hyperparameters where the kernel matrix stays well conditioned and
    # a feature's scale within a factor 10 of its inverse spread.
    bounds = [(None, None)] * (m * d) + [(-5.0, 5.0), (-2.0, 9.0), (-6.0, 4.0)]
    bounds += [(lo - 2.3, lo + 2.3) for lo in lw0]
    res = minimize(
        _gp_objective,
        theta0,
        args=(Yc, d),
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options={"maxiter": int(max_iter)},
    )
    theta = res.x if np.isfinite(res.x).all() else theta0
    log.info(
        "SGPLVM fit: %d active of %d, L_GP %.3f, %d iterations (%s)",
        m,
        len(Y),
        res.fun,
        res.nit,
        res.message,
    )
    return _gp_from_theta(theta, mean, Yc, d)


def _gp_from_theta(theta: FloatArray, mean: FloatArray, Yc: FloatArray, d: int) -> _GP:
    M = len(Yc)
    X = theta[: M * d].reshape(M, d)
    a, b, g = (math.exp(float(v)) for v in theta[M * d : M * d + 3])
    w = np.exp(theta[M * d + 3 :])
    return _gp_model(mean, X, Yc, w, a, b, g)


def _gp_model(
    mean: FloatArray, X: FloatArray, Yc: FloatArray, w: FloatArray, a: float, b: float, g: float
) -> _GP:
    sq = ((X[:, None, :] - X[None, :, :]) ** 2).sum(axis=2)
    K = a * np.exp(-0.5 * g * sq) + (1.0 / b) * np.eye(len(X))
    Kinv = np.linalg.inv(K)
    Kinv = 0.5 * (Kinv + Kinv.T)
    return _GP(mean, X, Yc, w, a, b, g, Kinv, Kinv @ Yc, (Yc + mean) * w)


# ------------------------------------------------------------------- dynamics
@dataclass(frozen=True)
class _Dynamics:
    """A linear dynamical model of the examples' latent coordinates ``z = Pᵀ (y - μ)``
    (``P``: the k principal directions of the features): with the history
    ``h_t = [z_{t-s}; z_{t-2s}; …; z_{t-ps}]`` of the last ``p`` tracked frames (``s``
    example frames apart), ``z_t ~ N(A h_t + b, Q)``. The residual
    ``r = L⁻¹ (z_t - A h_t - b)`` with ``Q = L Lᵀ`` gives ``½‖r‖² = -ln p(z_t | h_t)``
    up to a constant."""

    mean: FloatArray  # (D,) μ
    basis: FloatArray  # (D, k) P
    A: FloatArray  # (k, p k)
    b: FloatArray  # (k,)
    noise: FloatArray  # (k, k) Q
    step: int  # s: example frames between two tracked frames
    whiten: FloatArray = field(repr=False)  # (k, k) L⁻¹

    @property
    def order(self) -> int:
        return self.A.shape[1] // self.A.shape[0]

    @property
    def dim(self) -> int:
        return self.A.shape[0]

    def latent(self, y: FloatArray) -> FloatArray:
        """``z = Pᵀ (y - μ)`` (k,) of features ``y`` (D,)."""
        return self.basis.T @ (y - self.mean)

    def predict(self, history: Sequence[FloatArray]) -> FloatArray:
        """The predicted latent ``A h + b`` from the last ``p`` latents, newest last."""
        h = np.concatenate([history[-1 - i] for i in range(self.order)])
        return self.A @ h + self.b

    def residual(self, y: FloatArray, pred: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``r = L⁻¹ (z - pred)`` and ``∂r/∂y`` (k, D)."""
        Ry = self.whiten @ self.basis.T
        return Ry @ (y - self.mean) - self.whiten @ pred, Ry


def _dynamics_model(
    mean: FloatArray, basis: FloatArray, A: FloatArray, b: FloatArray, noise: FloatArray, step: int
) -> _Dynamics:
    L = np.linalg.cholesky(noise)
    return _Dynamics(mean, basis, A, b, noise, int(step), np.linalg.inv(L))


def _fit_dynamics(
    clips: Sequence[FloatArray],
    *,
    variance_kept: float,
    order: int,
    step: int,
    process_noise: float,
) -> _Dynamics:
    """Least-squares ``A, b`` and the residual covariance ``Q`` (plus ``process_noise``
    on its diagonal) of the latent trajectories of feature sequences ``clips`` (each
    (F_i, D); no transition crosses from one clip into the next)."""
    if order < 1 or step < 1:
        raise InputError(f"dynamics order and step must be >= 1; got {order} and {step}")
    if not process_noise >= 0.0:
        raise InputError(f"process_noise must be >= 0 [rad²]; got {process_noise}")
    Y = np.concatenate(clips)
    mean = Y.mean(axis=0)
    lam, U = np.linalg.eigh(np.cov(Y, rowvar=False, bias=True).reshape(Y.shape[1], -1))
    lam, U = np.maximum(lam[::-1], 0.0), U[:, ::-1]
    share = np.cumsum(lam) / max(float(lam.sum()), 1e-300)
    k = min(int(np.searchsorted(share, variance_kept) + 1), Y.shape[1])
    basis = U[:, :k]
    H, Z = [], []
    lag = order * step
    for c in clips:
        z = (c - mean) @ basis
        for t in range(lag, len(z)):
            H.append(np.concatenate([z[t - (i + 1) * step] for i in range(order)]))
            Z.append(z[t])
    if len(Z) <= order * k + 1:
        raise InputError(
            f"dynamics of order {order} over {k} latent dimensions need more than "
            f"{order * k + 1} transitions {step} frames apart within one clip; the "
            f"examples have {len(Z)}"
        )
    Hb = np.hstack([np.array(H), np.ones((len(H), 1))])
    Zs = np.array(Z)
    ridge = 1e-9 * float(np.trace(Hb.T @ Hb)) / Hb.shape[1]
    coef = np.linalg.solve(Hb.T @ Hb + ridge * np.eye(Hb.shape[1]), Hb.T @ Zs)  # (p k + 1, k)
    E = Zs - Hb @ coef
    noise = E.T @ E / len(E) + max(process_noise, 1e-10) * np.eye(k)
    return _dynamics_model(mean, basis, coef[:-1].T, coef[-1], noise, step)


# --------------------------------------------------------- tracked-point matching
_MATCH_EXCLUDE = 30
"""Example frames either side of an example (same clip) left out of its own neighbours
when the matching's residual covariance is estimated."""


def _point_features(history: Sequence[FloatArray], lags: Sequence[int]) -> FloatArray:
    """:func:`_window_features` of the current points ``history[-1]`` and those ``lag``
    frames back (the oldest frame there is where the history is shorter)."""
    n = len(history)
    return _window_features(history[-1], [history[max(n - 1 - g, 0)] for g in lags])


def _window_features(P: FloatArray, lagged: Sequence[FloatArray]) -> FloatArray:
    """Features of tracked points (F,): with the current points ``P`` (K, 3) [m], in a
    heading frame whose lateral axis is the horizontal part of ``P[1] - P[2]`` (the
    hands), the points relative to ``P[0]`` (the head), ``P[0]``'s height, and each of
    the earlier points ``lagged`` relative to the current ``P[0]``."""
    lat = np.array([P[1, 0] - P[2, 0], P[1, 1] - P[2, 1], 0.0])
    n = float(np.linalg.norm(lat))
    lat = lat / n if n > 1e-9 else np.array([0.0, 1.0, 0.0])
    R = np.array([[lat[1], -lat[0], 0.0], lat, [0.0, 0.0, 1.0]])  # rows: forward, lateral, up
    out = [((P[1:] - P[0]) @ R.T).ravel(), P[0, 2:3]]
    out += [((L - P[0]) @ R.T).ravel() for L in lagged]
    return np.concatenate(out)


def _nearest_before(times: Sequence[float], t: float) -> int:
    """Index of the time in ``times`` (non-decreasing) nearest ``t``; 0 before the first."""
    i = int(np.searchsorted(np.asarray(times), t))
    if i == 0:
        return 0
    if i == len(times) or t - times[i - 1] <= times[i] - t:
        return i - 1
    return i


@dataclass(frozen=True)
class _PointMatch:
    """Poses from a window of tracked points: the mean features of the ``k`` examples
    whose point features (:func:`_point_features`, standardized) are nearest, as the
    mean of a Gaussian ``y ~ N(ŷ, S)`` with the examples' residual covariance ``S`` (the
    nearest-neighbour control of Chai & Hodgins 2005, "Performance animation from
    low-dimensional control signals"). The residual is ``L⁻¹ (y - ŷ)``, ``S = L Lᵀ``.

    With the examples' frame period ``frame_time`` [s] (0: unknown) the lags are also
    times, ``lag · step · frame_time`` [s] back, so a stream at another rate than the
    tracked frames the fit assumed compares the same window (:meth:`predict_at`)."""

    frames: tuple[str, ...]  # the tracked points' robot frames, head first, then the hands
    lags: tuple[int, ...]  # [tracked frames]
    step: int  # example frames per tracked frame
    k: int
    X: FloatArray  # (N, F) standardized point features of the examples
    x_mean: FloatArray  # (F,)
    x_scale: FloatArray  # (F,)
    Y: FloatArray  # (N, D) the examples' pose features
    noise: FloatArray  # (D, D) S
    whiten: FloatArray = field(repr=False)  # (D, D) L⁻¹
    frame_time: float = 0.0  # [s] the examples' frame period; 0: lags count frames only

    @property
    def lag_times(self) -> tuple[float, ...]:
        """The lags as times back [s] (empty when ``frame_time`` is unknown)."""
        if self.frame_time <= 0:
            return ()
        return tuple(g * self.step * self.frame_time for g in self.lags)

    @property
    def dim(self) -> int:
        return self.Y.shape[1]

    @property
    def depth(self) -> int:
        """Tracked frames of point history the features look back on."""
        return max(self.lags, default=0) + 1

    def neighbours(
        self, x: FloatArray, exclude: NDArray[np.bool_] | None = None
    ) -> NDArray[np.intp]:
        """Indices of the ``k`` examples nearest the standardized features ``x``."""
        d = ((self.X - x) ** 2).sum(axis=1)
        if exclude is not None:
            d[exclude] = np.inf
        return np.asarray(np.argpartition(d, self.k)[: self.k], dtype=np.intp)

    def predict(self, history: Sequence[FloatArray]) -> FloatArray:
        """``ŷ`` (D,) from the tracked points of the last frames, newest last."""
        return self._predict(_point_features(history, self.lags))

    def predict_at(self, history: Sequence[FloatArray], times: Sequence[float]) -> FloatArray:
        """``ŷ`` (D,) from tracked points stamped ``times`` [s] (non-decreasing, newest
        last): for each lag, the points whose time is nearest that lag back."""
        lagged = [history[_nearest_before(times, times[-1] - lt)] for lt in self.lag_times]
        return self._predict(_window_features(history[-1], lagged))

    def _predict(self, features: FloatArray) -> FloatArray:
        x = (features - self.x_mean) / self.x_scale
        return np.asarray(self.Y[self.neighbours(x)].mean(axis=0))

    def residual(self, y: FloatArray, pred: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self.whiten @ (y - pred), self.whiten


def _match_model(
    frames: Sequence[str],
    lags: Sequence[int],
    step: int,
    k: int,
    X: FloatArray,
    x_mean: FloatArray,
    x_scale: FloatArray,
    Y: FloatArray,
    noise: FloatArray,
    frame_time: float = 0.0,
) -> _PointMatch:
    whiten = np.linalg.inv(np.linalg.cholesky(noise))
    return _PointMatch(
        tuple(frames),
        tuple(int(g) for g in lags),
        int(step),
        int(k),
        X,
        x_mean,
        x_scale,
        Y,
        noise,
        whiten,
        float(frame_time),
    )


def _fit_match(
    robot: Robot,
    clips: Sequence[FloatArray],
    Ys: Sequence[FloatArray],
    *,
    frames: Sequence[str],
    lags: Sequence[int],
    step: int,
    k: int,
    floor: float,
    frame_time: float | None = None,
    points: Sequence[ArrayLike] | None = None,
) -> _PointMatch:
    """The matching model of the example clips (configurations and their features);
    ``points``: each clip's tracked points (F, K, 3) [m] (default: the clip's poses'
    ``frames`` positions)."""
    if frame_time is not None and not (math.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"frame_time must be a positive number [s]; got {frame_time!r}")
    if points is not None and (not frames or len(points) != len(clips)):
        raise InputError(
            f"match_points needs match_frames and one array per clip ({len(clips)} "
            f"clips); got {len(points)} arrays, match_frames {list(frames)}"
        )
    if len(frames) < 3:
        raise InputError(
            f"point matching needs the head and two hands (3 frames); got {list(frames)}"
        )
    if k < 1 or step < 1 or any(g < 1 for g in lags):
        raise InputError(f"match_k, step and lags must be >= 1; got {k}, {step}, {list(lags)}")
    X, clip_of = [], []
    for c_i, c in enumerate(clips):
        if points is None:
            P = np.array([[robot.frame_pose(q, f)[0] for f in frames] for q in c])
        else:
            P = _checked_points(points[c_i], len(c), len(frames), c_i)
        for t in range(len(c)):
            hist = [P[max(t - g * step, 0)] for g in range(max(lags, default=0), -1, -1)]
            X.append(_point_features(hist, lags))
            clip_of.append(c_i)
    Xa, Y = np.array(X), np.concatenate(Ys)
    if len(Xa) <= k:
        raise InputError(f"point matching with match_k={k} needs more than {k} examples")
    x_mean, x_scale = Xa.mean(axis=0), Xa.std(axis=0) + 1e-6
    m = _match_model(
        frames, lags, step, k, (Xa - x_mean) / x_scale, x_mean, x_scale, Y, np.eye(Y.shape[1])
    )
    idx, owner = np.arange(len(Y)), np.array(clip_of)
    E = []
    for i in range(0, len(Y), 5):
        near = (owner == owner[i]) & (np.abs(idx - i) <= _MATCH_EXCLUDE)
        E.append(Y[i] - Y[m.neighbours(m.X[i], exclude=near)].mean(axis=0))
    Ea = np.array(E)
    noise = Ea.T @ Ea / len(Ea) + floor * np.eye(Y.shape[1])
    return _match_model(frames, lags, step, k, m.X, x_mean, x_scale, Y, noise, frame_time or 0.0)


def _checked_points(P: ArrayLike, frames: int, k: int, clip: int) -> FloatArray:
    """A clip's given tracked points as a finite ``(frames, k, 3)`` array."""
    arr = np.asarray(P, dtype=float)
    if arr.shape != (frames, k, 3) or not np.isfinite(arr).all():
        raise InputError(
            f"match_points of clip {clip} must be finite, shape ({frames}, {k}, 3) (a point "
            f"per match frame for each example pose); got shape {arr.shape}"
        )
    return arr


# ----------------------------------------------------------------- the prior
class StylePrior:
    """A pose prior learned from example poses of one robot (or human figure).

    Make one with :meth:`fit` or :meth:`load`. ``nll(q)`` / ``nll_gradient(q)`` score a
    pose; :class:`StyleTask` puts the prior into an IK problem.

    Attributes:
        method: ``"pca"`` or ``"sgplvm"``.
        robot_name: the name of the robot the examples came from.
        joint_names: the joints whose coordinates are the features.
    """

    def __init__(
        self,
        method: PriorMethod,
        *,
        robot_name: str,
        joint_names: Sequence[str],
        joint_types: Sequence[str],
        reference: FloatArray,
        model: _PCA | _GP,
        base_joint: str | None = None,
        dynamics: _Dynamics | None = None,
        match: _PointMatch | None = None,
    ) -> None:
        self.method: PriorMethod = method
        self.robot_name = str(robot_name)
        self.joint_names = tuple(joint_names)
        self.joint_types = tuple(joint_types)
        self.reference = np.array(reference, dtype=float)  # the joints' qpos, concatenated
        self._model = model
        self.base_joint = base_joint
        self._dynamics = dynamics
        self._match = match
        self._bound: tuple[Robot, _Features] | None = None

    # ---------------------------------------------------------------- fitting
    @classmethod
    def fit(
        cls,
        examples: ArrayLike | Sequence[ArrayLike],
        *,
        robot: Robot,
        method: PriorMethod = "pca",
        joints: Sequence[str] | None = None,
        n_components: int | None = None,
        variance_kept: float = 0.99,
        min_variance: float = 1e-4,
        latent_dim: int = 3,
        active: int = 64,
        max_iter: int = 300,
        seed: int = 0,
        base: bool = True,
        dynamics_order: int = 0,
        frame_step: int = 1,
        process_noise: float = 0.0,
        match_frames: Sequence[str] = (),
        match_lags: Sequence[int] = (),
        match_k: int = 10,
        frame_time: float | None = None,
        match_points: Sequence[ArrayLike] | None = None,
    ) -> StylePrior:
        """Learn a prior from example poses.

        Args:
            examples: ``(F, nq)`` configurations of ``robot``, or a list of such arrays
                (several clips).
            robot: the robot the examples belong to.
            method: ``"pca"`` (latent linear Gaussian) or ``"sgplvm"``.
            joints: joints whose coordinates are modelled (default every hinge, slide
                and ball joint; free joints are never modelled).
            n_components: PCA components (default: the fewest keeping ``variance_kept``).
            variance_kept: share of the variance the default PCA components keep.
            min_variance: floor of every variance [rad²], so a joint the examples never
                move is held stiffly, not rigidly.
            latent_dim: SGPLVM latent dimension d.
            active: SGPLVM active-set size M (farthest-point sampled examples).
            max_iter: L-BFGS iterations of the SGPLVM fit.
            seed: seed of the active-set choice.
            base: with a free base, model its height and tilt (three features) too.
            dynamics_order: with ``p > 0``, also learn a latent linear dynamical model of
                order ``p`` from the examples as trajectories (each array of a list is
                one clip; see :meth:`predict`), which a :class:`StyleTask` uses to
                condition each tracked frame on the previous ones.
            frame_step: example frames between two tracked frames (the tracked
                sequence's frame period over the examples'), for the dynamics and the
                matching's lags.
            process_noise: variance added to the dynamics' process noise [rad²].
            match_frames: with the robot frames of tracked points (head, then the two
                hands), also learn the point matching (see :meth:`match_pose`) from the
                examples as trajectories, which a :class:`StyleTask` given the points
                (:meth:`StyleTask.observe`) uses as a pose prior conditioned on them.
            match_lags: tracked frames back (``frame_step`` example frames each)
                whose points the matching also compares.
            match_k: examples averaged by the matching.
            frame_time: the examples' frame period [s]: the matching's lags are then
                times (``lag · frame_step · frame_time`` back), the same window at any
                stream rate for a :class:`StyleTask` given each frame's timestamp
                (:meth:`StyleTask.observe`); without it the lags count tracked frames.
            match_points: per clip, ``(F, K, 3)`` the tracked points [m] the matching
                compares instead of ``match_frames``' positions in the poses, e.g.
                teleop's (:func:`~robot_ik.teleop.tracked_points.teleop_examples`).

        Raises:
            InputError: bad examples or match_points, an unknown method or joint.
        """
        clips = _clips(examples, robot)
        prior = cls._unfitted(method, robot, _examples(clips, robot), joints, base=base)
        Yc = prior._clip_features(robot, clips)
        Y = np.concatenate(Yc)
        if dynamics_order:
            prior._dynamics = _fit_dynamics(
                Yc,
                variance_kept=variance_kept,
                order=dynamics_order,
                step=frame_step,
                process_noise=process_noise,
            )
        if match_frames or match_points is not None:
            prior._match = _fit_match(
                robot,
                clips,
                Yc,
                frames=match_frames,
                lags=match_lags,
                step=frame_step,
                k=match_k,
                floor=min_variance,
                frame_time=frame_time,
                points=match_points,
            )
        if method == "pca":
            prior._model = _fit_pca(Y, n_components, variance_kept, min_variance)
        else:
            prior._model = _fit_gp(
                Y, latent_dim=latent_dim, active=active, max_iter=max_iter, seed=seed
            )
        return prior

    def _clip_features(self, robot: Robot, clips: list[FloatArray]) -> list[FloatArray]:
        """The features (F, D) of each clip's configurations."""
        feats = self._features(robot)
        buf = np.zeros(robot.nv)
        D = feats.nb + len(feats.dofs)
        return [np.array([feats.y(robot.model, q, buf) for q in c]).reshape(-1, D) for c in clips]

    @classmethod
    def _unfitted(
        cls,
        method: PriorMethod,
        robot: Robot,
        Q: FloatArray,
        joints: Sequence[str] | None,
        *,
        base: bool,
    ) -> StylePrior:
        """A prior over ``joints`` with the examples' mean as its reference, no model yet."""
        if method not in PRIOR_METHODS:
            raise InputError(
                f"unknown prior method {method!r}; methods: {', '.join(PRIOR_METHODS)}"
            )
        chosen = _prior_joints(robot, joints)
        ref = robot.q_neutral
        for jt in chosen:
            s = slice(jt.qpos_adr, jt.qpos_adr + jt.nq)
            ref[s] = _mean_quaternion(Q[:, s]) if jt.type == "ball" else Q[:, s].mean(axis=0)
        reference = np.concatenate([ref[jt.qpos_adr : jt.qpos_adr + jt.nq] for jt in chosen])
        return cls(
            method,
            robot_name=robot.name,
            joint_names=[jt.name for jt in chosen],
            joint_types=[jt.type for jt in chosen],
            reference=reference,
            model=_PCA(np.zeros(0), np.zeros((0, 0)), np.zeros(0), 0),
            base_joint=next((jt.name for jt in robot.joints if jt.type == "free"), None)
            if base
            else None,
        )

    # ------------------------------------------------------------ scoring
    @property
    def num_features(self) -> int:
        """Feature dimension D."""
        return len(self._model.mean)

    @property
    def residual_dim(self) -> int:
        """Rows of the :class:`StyleTask` residual."""
        return self._model.dim

    @property
    def covariance(self) -> FloatArray:
        """The PCA model's feature covariance ``Σ`` (D, D) [rad²].

        Raises:
            InputError: for an SGPLVM prior (its covariance depends on the latent point).
        """
        m = self._model
        if not isinstance(m, _PCA):
            raise InputError("only a 'pca' prior has one covariance; this prior is 'sgplvm'")
        return np.asarray((m.basis * m.var) @ m.basis.T)

    def features(self, robot: Robot, q: ArrayLike) -> FloatArray:
        """Features ``y(q)`` (D,) of a configuration of ``robot``."""
        feats = self._features(robot)
        return feats.y(robot.model, robot.check_q(q), np.zeros(robot.nv)).copy()

    def nll(self, robot: Robot, q: ArrayLike) -> float:
        """Negative log-likelihood of ``q`` (for the SGPLVM, ``min_x L_IK(x, y(q))``)."""
        return self._model.nll(self.features(robot, q))[0]

    def nll_gradient(self, robot: Robot, q: ArrayLike) -> FloatArray:
        """``∇ NLL`` (nv,) in the tangent sense: ``NLL(q ⊕ dq) ≈ NLL(q) + g·dq``."""
        feats = self._features(robot)
        y = self.features(robot, q)
        return feats.jac(y, robot.check_q(q), robot.nv).T @ self._model.nll(y)[1]

    @property
    def dynamics_order(self) -> int:
        """Order ``p`` of the latent dynamics (0: a static prior)."""
        return 0 if self._dynamics is None else self._dynamics.order

    @property
    def dynamics_step(self) -> int:
        """Example frames between two tracked frames of the dynamics (0: none)."""
        return 0 if self._dynamics is None else self._dynamics.step

    def predict(self, robot: Robot, previous: Sequence[ArrayLike]) -> FloatArray:
        """The dynamics' predicted features (D,) of the next tracked frame: the mean of
        ``z_t`` given the last :attr:`dynamics_order` configurations (oldest first),
        mapped back as ``μ + P z`` (the features off the latent subspace at ``μ``).

        Raises:
            InputError: the prior has no dynamics, or too few previous frames.
        """
        dyn = self._dynamics_or_raise()
        if len(previous) < dyn.order:
            raise InputError(
                f"the dynamics of order {dyn.order} need {dyn.order} previous frames; "
                f"got {len(previous)}"
            )
        hist = [dyn.latent(self.features(robot, q)) for q in previous]
        return np.asarray(dyn.mean + dyn.basis @ dyn.predict(hist))

    @property
    def match_frames(self) -> tuple[str, ...]:
        """The robot frames of the tracked points the matching reads (empty: none)."""
        return () if self._match is None else self._match.frames

    def match_pose(
        self, points: Sequence[ArrayLike], *, times: Sequence[float] | None = None
    ) -> FloatArray:
        """The matching's pose features ŷ (D,): the mean features of the examples
        whose tracked points over the last frames look most like ``points``.

        Args:
            points: the tracked points of the last frames, oldest first, each (K, 3)
                [m] in :attr:`match_frames` order, in the robot's world (z up).
            times: their timestamps [s], non-decreasing. With a prior fitted with
                ``frame_time`` the lags are then times back (the points nearest each);
                otherwise (or without ``times``) the lags count the given frames.

        Raises:
            InputError: the prior has no matching, points of another shape, or times
                that are not finite, not one per frame of points, or decrease.
        """
        m = self._match
        if m is None:
            raise InputError(
                "this prior has no point matching; fit one with "
                "StylePrior.fit(..., match_frames=('head', 'l_hand', 'r_hand'))"
            )
        hist = [np.asarray(p, dtype=float) for p in points]
        if not hist or any(p.shape != (len(m.frames), 3) for p in hist):
            raise InputError(
                f"points must be a non-empty list of ({len(m.frames)}, 3) arrays "
                f"(frames {', '.join(m.frames)})"
            )
        if not all(np.isfinite(p).all() for p in hist):
            raise InputError("tracked points contain NaN or inf; every value must be finite")
        if times is None or not m.lag_times:
            return m.predict(hist)
        ts = np.asarray(times, dtype=float)
        if ts.shape != (len(hist),) or not np.isfinite(ts).all() or np.any(np.diff(ts) < 0):
            raise InputError(
                f"times must be {len(hist)} finite, non-decreasing timestamps [s] (one per "
                f"frame of points); got {np.asarray(times).tolist()!r}"
            )
        return m.predict_at(hist, ts.tolist())

    def _dynamics_or_raise(self) -> _Dynamics:
        if self._dynamics is None:
            raise InputError(
                "this prior has no dynamics; fit one with StylePrior.fit(..., dynamics_order=2)"
            )
        return self._dynamics

    def _features(self, robot: Robot) -> _Features:
        if self._bound is not None and self._bound[0] is robot:
            return self._bound[1]
        q_ref = robot.q_neutral
        dofs: list[int] = []
        balls: list[int] = []
        a = 0
        for name, typ in zip(self.joint_names, self.joint_types, strict=True):
            jt = robot.joint(name)
            if jt.type != typ:
                raise InputError(
                    f"joint {name!r} of robot {robot.name!r} is a {jt.type} joint; the prior "
                    f"was learned on a {typ} joint (robot {self.robot_name!r})"
                )
            q_ref[jt.qpos_adr : jt.qpos_adr + jt.nq] = self.reference[a : a + jt.nq]
            a += jt.nq
            if jt.type == "ball":
                balls.append(len(dofs))
            dofs += range(jt.dof_adr, jt.dof_adr + jt.nv)
        base = None
        if self.base_joint is not None:
            bj = robot.joint(self.base_joint)
            if bj.type != "free":
                raise InputError(
                    f"joint {bj.name!r} of robot {robot.name!r} is a {bj.type} joint; the "
                    "prior models a free base there"
                )
            base = (bj.qpos_adr, bj.dof_adr)
        feats = _Features(q_ref, np.array(dofs, dtype=int), tuple(balls), base)
        self._bound = (robot, feats)
        return feats

    # ------------------------------------------------------------- files
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the prior to a ``.npz`` file; returns the path."""
        p = Path(path)
        m = self._model
        arrays: dict[str, NDArray[np.generic]] = {
            "format": np.array(_FORMAT),
            "method": np.array(self.method),
            "robot": np.array(self.robot_name),
            "joint_names": np.array(self.joint_names),
            "joint_types": np.array(self.joint_types),
            "reference": self.reference,
            "mean": m.mean,
            "base_joint": np.array("" if self.base_joint is None else self.base_joint),
        }
        if isinstance(m, _PCA):
            arrays |= {"basis": m.basis, "var": m.var, "k": np.array(m.k)}
        else:
            arrays |= {
                "X": m.X,
                "Yc": m.Yc,
                "w": m.w,
                "hyper": np.array([m.alpha, m.beta, m.gamma]),
            }
        if self._dynamics is not None:
            d = self._dynamics
            arrays |= {
                "dyn_mean": d.mean,
                "dyn_basis": d.basis,
                "dyn_A": d.A,
                "dyn_b": d.b,
                "dyn_noise": d.noise,
                "dyn_step": np.array(d.step),
            }
        if self._match is not None:
            mt = self._match
            arrays |= {
                "match_frames": np.array(mt.frames),
                "match_lags": np.array(mt.lags, dtype=int),
                "match_step_k": np.array([mt.step, mt.k]),
                "match_X": mt.X,
                "match_x_mean": mt.x_mean,
                "match_x_scale": mt.x_scale,
                "match_Y": mt.Y,
                "match_noise": mt.noise,
                "match_frame_time": np.array(mt.frame_time),
            }
        with p.open("wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> StylePrior:
        """Read a prior written by :meth:`save`.

        Raises:
            ModelError: the file is missing or is not a style prior.
        """
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise ModelError(f"cannot read style prior {p}: {exc}") from None
        need = {"format", "method", "robot", "joint_names", "joint_types", "reference", "mean"}
        if not need <= set(data) or int(data["format"]) != _FORMAT:
            raise ModelError(
                f"{p} is not a style prior (format {_FORMAT}); it has {sorted(data)}; "
                "write one with StylePrior.save or `robot-ik learn-prior`"
            )
        method = str(data["method"])
        model: _PCA | _GP
        if method == "pca":
            model = _PCA(data["mean"], data["basis"], data["var"], int(data["k"]))
        elif method == "sgplvm":
            a, b, g = (float(v) for v in data["hyper"])
            model = _gp_model(data["mean"], data["X"], data["Yc"], data["w"], a, b, g)
        else:
            raise ModelError(f"{p}: unknown prior method {method!r}; methods: pca, sgplvm")
        dynamics = None
        if "dyn_A" in data:
            dynamics = _dynamics_model(
                data["dyn_mean"],
                data["dyn_basis"],
                data["dyn_A"],
                data["dyn_b"],
                data["dyn_noise"],
                int(data["dyn_step"]),
            )
        match = None
        if "match_X" in data:
            step, k = (int(v) for v in data["match_step_k"])
            match = _match_model(
                [str(f) for f in data["match_frames"]],
                [int(g) for g in data["match_lags"]],
                step,
                k,
                data["match_X"],
                data["match_x_mean"],
                data["match_x_scale"],
                data["match_Y"],
                data["match_noise"],
                float(data["match_frame_time"]) if "match_frame_time" in data else 0.0,
            )
        return cls(
            method,  # type: ignore[arg-type]
            robot_name=str(data["robot"]),
            joint_names=[str(n) for n in data["joint_names"]],
            joint_types=[str(t) for t in data["joint_types"]],
            reference=data["reference"],
            model=model,
            base_joint=str(data["base_joint"]) or None if "base_joint" in data else None,
            dynamics=dynamics,
            match=match,
        )

    def __repr__(self) -> str:
        return (
            f"StylePrior(method={self.method!r}, robot={self.robot_name!r}, "
            f"features={self.num_features}, dynamics_order={self.dynamics_order})"
        )


def _clips(examples: ArrayLike | Sequence[ArrayLike], robot: Robot) -> list[FloatArray]:
    """The examples as a list of clips, each (F_i, nq)."""
    if isinstance(examples, list | tuple) and examples and np.ndim(examples[0]) == 2:
        clips = [np.asarray(e, dtype=float) for e in examples]
    else:
        clips = [np.asarray(examples, dtype=float)]
    bad = [c.shape for c in clips if c.ndim != 2 or c.shape[1] != robot.nq]
    if bad:
        raise InputError(
            f"examples must be configurations of robot {robot.name!r}, shape (F, {robot.nq}); "
            f"got {bad[0]}"
        )
    return clips


def _examples(clips: list[FloatArray], robot: Robot) -> FloatArray:
    arr = np.concatenate(clips)
    if arr.ndim != 2 or arr.shape[1] != robot.nq:
        raise InputError(
            f"examples must be configurations of robot {robot.name!r}, shape (F, {robot.nq}); "
            f"got {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise InputError("examples contain NaN or inf; every value must be finite")
    if len(arr) < 3:
        raise InputError(f"a prior needs at least 3 example poses; got {len(arr)}")
    return arr


def _prior_joints(robot: Robot, joints: Sequence[str] | None) -> list[Joint]:
    if joints is None:
        chosen = [jt for jt in robot.joints if jt.type != "free"]
    else:
        chosen = [robot.joint(n) for n in joints]
        bad = [jt.name for jt in chosen if jt.type == "free"]
        if bad:
            raise InputError(f"free joints cannot be modelled by a pose prior: {', '.join(bad)}")
    if not chosen:
        raise InputError(f"robot {robot.name!r} has no hinge, slide or ball joint to model")
    return chosen


def _fit_pca(Y: FloatArray, k: int | None, kept: float, floor: float) -> _PCA:
    mean = Y.mean(axis=0)
    C = np.cov(Y, rowvar=False, bias=True).reshape(Y.shape[1], Y.shape[1])
    lam, U = np.linalg.eigh(C)
    lam, U = np.maximum(lam[::-1], 0.0), U[:, ::-1]
    D = len(lam)
    if k is None:
        share = np.cumsum(lam) / max(float(lam.sum()), 1e-300)
        k = int(np.searchsorted(share, kept) + 1)
    if not 1 <= k <= D:
        raise InputError(f"n_components must be in 1..{D}; got {k}")
    sigma2 = max(float(lam[k:].mean()) if k < D else 0.0, floor)
    var = np.concatenate([np.maximum(lam[:k], sigma2), np.full(D - k, sigma2)])
    return _PCA(mean, U, var, int(k))


# ------------------------------------------------------------------ the task
class StyleTask(WriterTask):
    """The prior's negative log-likelihood as an IK task (see the module docstring).

    ``‖e‖² = 2 w² NLL(q) + const``: a Gauss-Newton method (``dls``, ``nullspace``)
    steps along the likelihood, ``optimize`` minimizes it with the other tasks.

    With a prior that has dynamics (``StylePrior.fit(..., dynamics_order=p)``), a
    tracking loop calls :meth:`advance` with each frame's solved pose; the task then adds
    the rows ``w_d L⁻¹ (z(q) - A h - b)`` of the dynamics given the last ``p`` frames
    (only past frames: the loop is causal), so that ``‖e‖²/2w²`` is the static NLL plus
    ``w_d²`` times ``-ln p(z_t | h_t)``. Until ``p`` frames have been advanced those rows
    are zero.

    With a prior that has point matching (``StylePrior.fit(..., match_frames=...)``),
    the loop calls :meth:`observe` with each frame's tracked points before its solve;
    the task then adds the rows ``w_m L⁻¹ (y(q) - ŷ)`` of the matching's Gaussian
    (:meth:`StylePrior.match_pose`), zero until the first observation.

    Args:
        prior: a fitted :class:`StylePrior`.
        weight: row weight (≥ 0). Its residual is in standard deviations of the examples,
            so against position tasks in metres 0.001-0.01 lets the points win; as the
            second level of ``nullspace`` about 0.01 keeps the damped solve well scaled.
        dynamics_weight: weight ``w_d`` (≥ 0) of the dynamics' rows relative to the
            static prior's (0 here: the task has no dynamics rows).
        match_weight: weight ``w_m`` (≥ 0) of the matching's rows relative to the
            static prior's (0 here: the task has no matching rows).

    The rows are fixed when the task is made (an IK problem sizes its buffers by them):
    a weight changed later to 0 zeroes its rows, and a part made with weight 0 stays
    without rows.
    """

    def __init__(
        self,
        prior: StylePrior,
        *,
        weight: float = 1.0,
        dynamics_weight: float = 1.0,
        match_weight: float = 1.0,
    ) -> None:
        if not isinstance(prior, StylePrior):
            raise InputError(f"a StyleTask needs a StylePrior, got {type(prior).__name__}")
        self.prior = prior
        self.weight = check_weight(weight)
        self.dynamics_weight = check_weight(dynamics_weight, "dynamics_weight")
        self.match_weight = check_weight(match_weight, "match_weight")
        self._latent = _LatentState()  # the last inner minimizer (SGPLVM warm start)
        self._history: list[FloatArray] = []  # latents of the last frames, newest last
        self._pred: FloatArray | None = None  # the dynamics' prediction from _history
        self._points: list[FloatArray] = []  # tracked points of the last frames
        self._times: list[float] = []  # their timestamps [s] (empty: not stamped)
        self._match_pred: FloatArray | None = None  # the matching's ŷ from _points
        # the temporal parts that have rows (fixed: the task's dim must not change)
        d, m = prior._dynamics, prior._match
        self._dyn = d if d is not None and self.dynamics_weight > 0 else None
        self._mat = m if m is not None and self.match_weight > 0 else None

    @property
    def dim(self) -> int:
        d, m = self._dyn, self._mat
        return self.prior.residual_dim + (0 if d is None else d.dim) + (0 if m is None else m.dim)

    def observe(self, points: ArrayLike, *, t: float | None = None) -> None:
        """The tracked points (K, 3) [m] of the frame about to be solved, in the order of
        :attr:`StylePrior.match_frames` (no effect without point matching).

        Args:
            points: the frame's tracked points.
            t: the frame's timestamp [s]. With it (every frame) and a prior fitted with
                ``frame_time``, the matching's lags are times back, whatever the
                stream's rate; without it they count observed frames.

        Raises:
            InputError: points of another shape, or not finite; a timestamp that is not
                finite or earlier than the last one.
        """
        m = self._mat
        if m is None:
            return
        P = np.asarray(points, dtype=float)
        if t is None or not m.lag_times:
            hist = [*self._points, P][-m.depth :]
            self._match_pred = self.prior.match_pose(hist)
            self._points, self._times = hist, []
            return
        if len(self._times) != len(self._points):  # the earlier frames were not stamped
            self._points = []
        times, hist = [*self._times, float(t)], [*self._points, P]
        self._match_pred = self.prior.match_pose(hist, times=times)
        # keep the newest frame at or before the longest lag back, and the ones after it
        start = max(0, int(np.searchsorted(times, times[-1] - max(m.lag_times), "right")) - 1)
        self._points, self._times = hist[start:], times[start:]

    def advance(self, robot: Robot, q: ArrayLike) -> None:
        """Take ``q`` (nq,) as the pose of the frame just tracked: the next solves'
        dynamics rows condition on it (no effect without dynamics)."""
        d = self._dyn
        if d is None:
            return
        self._history = [*self._history, d.latent(self.prior.features(robot, q))][-d.order :]
        self._pred = d.predict(self._history) if len(self._history) == d.order else None

    def reset(self) -> None:
        """Forget the tracked frames (a new sequence starts) and the latent warm start."""
        self._history, self._pred = [], None
        self._points, self._times, self._match_pred = [], [], None
        self._latent = _LatentState()

    def bind(self, robot: Robot) -> None:
        self.prior._features(robot)

    def dofs(self, robot: Robot) -> set[int]:
        return {int(i) for i in self.prior._features(robot).dofs}

    def make_writer(self, robot: Robot, e: FloatArray, J: FloatArray) -> Writer:
        feats = self.prior._features(robot)
        model, data, nv = robot.model, robot.data, robot.nv
        res = self.prior._model.residual
        n = self.prior.residual_dim
        state = self._latent
        buf = np.zeros(nv)

        def write() -> tuple[float, float]:
            w = self.weight
            y = feats.y(model, data.qpos, buf)
            r, Ry = res(y, state)
            Jy = feats.jac(y, data.qpos, nv)
            e[:n] = w * r
            J[:n] = (w * Ry) @ Jy
            a = n
            extra: tuple[tuple[_Dynamics | _PointMatch | None, FloatArray | None, float], ...]
            extra = (
                (self._dyn, self._pred, self.dynamics_weight),
                (self._mat, self._match_pred, self.match_weight),
            )
            for part, pred, wx in extra:
                if part is None:
                    continue
                b = a + part.dim
                if pred is None:
                    e[a:b], J[a:b] = 0.0, 0.0
                else:
                    rx, Rx = part.residual(y, pred)
                    e[a:b] = (w * wx) * rx
                    J[a:b] = (w * wx * Rx) @ Jy
                a = b
            return 0.0, 0.0

        return write


def observe_tasks(tasks: Sequence[Task], points: ArrayLike, *, t: float | None = None) -> None:
    """Call :meth:`StyleTask.observe` of every style task among ``tasks`` with the
    tracked points (K, 3) [m] of the frame about to be solved (and its timestamp ``t``
    [s], if known)."""
    for task in tasks:
        if isinstance(task, StyleTask):
            task.observe(points, t=t)


def advance_tasks(tasks: Sequence[Task], robot: Robot, q: ArrayLike) -> None:
    """Call :meth:`StyleTask.advance` of every style task among ``tasks`` with the
    pose ``q`` of the frame just tracked (for a tracking loop's list of tasks)."""
    for t in tasks:
        if isinstance(t, StyleTask):
            t.advance(robot, q)


# ------------------------------------------------------------- bundled priors
def bundled_priors() -> tuple[str, ...]:
    """Names of the priors shipped with the package (``robot_ik/data/prior_*.npz``)."""
    d = Path(__file__).resolve().parent.parent / "data"
    return tuple(sorted(p.stem[len("prior_") :] for p in d.glob("prior_*.npz")))


def bundled_prior(name: str) -> StylePrior:
    """A prior shipped with the package, by name (see :func:`bundled_priors`).

    Raises:
        UnknownNameError: no bundled prior has that name (the message lists them).
    """
    from robot_ik.errors import UnknownNameError

    names = bundled_priors()
    if name not in names:
        raise UnknownNameError("bundled prior", name, names)
    return StylePrior.load(Path(__file__).resolve().parent.parent / "data" / f"prior_{name}.npz")


def load_prior(spec: str) -> StylePrior:
    """A prior from a ``.npz`` file, or a bundled prior by name."""
    if spec.endswith(".npz") or Path(spec).exists():
        return StylePrior.load(spec)
    return bundled_prior(spec)
