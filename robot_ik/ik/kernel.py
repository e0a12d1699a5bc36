"""The compiled arithmetic of one iteration of the Jacobian methods' loop (numba).

:func:`advance` is the one kernel: from the stacked error ``e`` (m,) and Jacobian ``J``
(m, nv) that the tasks wrote into the loop's buffers (whatever the tasks are), it forms
the normal equations of the active columns, solves them with the method's linear rule
(damped least squares or the pseudo-inverse), clamps the joints that would cross their
limits and re-solves over the others (Baerlocher & Boulic 2004), bounds ``‖dq‖₂``, and
integrates the hinge and slide coordinates with the clip into the limits. It does in one
call what :class:`~robot_ik.ik.loop.ClampedStep` and :meth:`IKProblem.integrate
<robot_ik.ik.problem.IKProblem.integrate>` did in twenty numpy calls, whose per-call
overhead dominated on the 6 × 6 systems of IK.

The rules are those of :func:`robot_ik.ik.dls.dls_normal` and
:func:`robot_ik.ik.pinv.pinv_normal`, with the same sequence of shifts; the
factorizations (Cholesky, LU with partial pivoting) are written out here, so a step
agrees with the LAPACK one to rounding.

Every array is float64 (int64 for indices) and C-contiguous; ``cache=True`` keeps the
compiled code on disk beside the module, so only the first import on a machine compiles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from robot_ik.rotations import unit_quat_matrix_entries

__all__ = [
    "PARAMS",
    "P_ADAPTIVE",
    "P_ALL_ACTIVE",
    "P_DAMPING",
    "P_EPS2",
    "P_LAMBDA_MAX",
    "P_LIMITED",
    "P_RANK",
    "P_RULE",
    "RULE_DLS",
    "RULE_PINV",
    "advance",
    "axes_error",
    "axes_jacobian",
    "body_points",
    "box_lsq",
    "boxes_apart",
    "clip_into",
    "direction_error",
    "direction_jacobian",
    "distance_rows",
    "normal_solve",
    "point_jacobians",
    "points_error",
    "pose_axes_error",
    "pose_axes_jacobian",
    "write_pose_goal",
]

#: The linear rules, by code (``state[P_RULE]``).
RULE_DLS = 0
RULE_PINV = 1
#: Where each setting sits in the ``state`` vector of :func:`advance`.
P_RULE, P_DAMPING, P_ADAPTIVE, P_EPS2, P_LAMBDA_MAX, P_RANK, P_LIMITED, P_ALL_ACTIVE = range(8)
#: The number of settings at the head of the ``state`` vector of :func:`advance`.
PARAMS = 8


@njit(cache=True)
def _cholesky_solve(A, rhs, L, x):
    """``A x = rhs`` for a symmetric ``A`` (its lower triangle) by Cholesky into the work
    matrix ``L``; returns ``(info, smallest pivot L_ii)``, ``info > 0`` when ``A`` is not
    positive definite (as LAPACK ``dposv``)."""
    n = A.shape[0]
    smallest = math.inf
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return j + 1, 0.0
        d = math.sqrt(s)
        L[j, j] = d
        smallest = min(smallest, d)
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    for i in range(n):  # L y = rhs
        t = rhs[i]
        for k in range(i):
            t -= L[i, k] * x[k]
        x[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ x = y
        t = x[i]
        for k in range(i + 1, n):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]
    return 0, smallest


@njit(cache=True)
def _lu_solve(A, rhs, W, x):
    """``A x = rhs`` by LU with partial pivoting in the work matrix ``W`` (as LAPACK
    ``dgesv``); returns ``info > 0`` for an exactly singular ``A`` (``x`` unusable)."""
    n = A.shape[0]
    for i in range(n):  # loops: slice assignment costs seconds to compile
        x[i] = rhs[i]
        for j in range(n):
            W[i, j] = A[i, j]
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(W[i, j]) > abs(W[p, j]):
                p = i
        if W[p, j] == 0.0:
            return j + 1
        if p != j:
            for k in range(n):
                W[j, k], W[p, k] = W[p, k], W[j, k]
            x[j], x[p] = x[p], x[j]
        for i in range(j + 1, n):
            f = W[i, j] / W[j, j]
            W[i, j] = f
            for k in range(j + 1, n):
                W[i, k] -= f * W[j, k]
            x[i] -= f * x[j]
    for i in range(n - 1, -1, -1):
        t = x[i]
        for k in range(i + 1, n):
            t -= W[i, k] * x[k]
        x[i] = t / W[i, i]
    return 0


@njit(cache=True)
def _shift(A, value, B):
    """``B = A + value I``."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            B[i, j] = A[i, j]
        B[i, i] += value


@njit(cache=True)
def _zero(x):
    """``x = 0``."""
    for i in range(x.shape[0]):
        x[i] = 0.0


@njit(cache=True)
def _trace(A):
    """``tr A``."""
    t = 0.0
    for i in range(A.shape[0]):
        t += A[i, i]
    return t


@njit(cache=True)
def normal_solve(A, rhs, params, deficient, x):
    """``x`` from the normal equations ``A x = rhs`` by the rule in ``params``; returns
    whether there is a step (``False``: a zero step, as ``None`` from the rules).

    DLS: the sequence of :func:`robot_ik.ik.dls.dls_normal` (``A + λI`` with the fixed
    damping, the adaptive part from the smallest Cholesky pivot, or at once when
    ``deficient``, then ``1e-9 · trace`` if still not positive definite). Pinv: LU, and
    on an exactly singular ``A`` the ``1e-9 · trace`` shift of
    :func:`robot_ik.ik.pinv.pinv_normal`.
    """
    n = A.shape[0]
    B = np.empty((n, n))
    W = np.empty((n, n))
    if params[P_RULE] == RULE_PINV:
        if _lu_solve(A, rhs, W, x) == 0:
            return True
        _shift(A, 1e-9 * max(_trace(A), 1e-12), B)
        return _lu_solve(B, rhs, W, x) == 0
    damping, eps2, lambda_max = params[P_DAMPING], params[P_EPS2], params[P_LAMBDA_MAX]
    adaptive = params[P_ADAPTIVE] != 0.0
    if adaptive and deficient:
        _shift(A, damping + lambda_max, B)
        adaptive = False  # the adaptive part is in
    else:
        _shift(A, damping, B)
    info, p = _cholesky_solve(B, rhs, W, x)
    if adaptive:
        s = p * p if info == 0 else 0.0
        if s < eps2:
            for i in range(n):
                B[i, i] += lambda_max * (1.0 - s / eps2)
            info, p = _cholesky_solve(B, rhs, W, x)
    if info != 0:
        t = 1e-9 * max(_trace(B), 1e-12)
        for i in range(n):
            B[i, i] += t
        info, p = _cholesky_solve(B, rhs, W, x)
    return info == 0


@njit(cache=True)
def _least_squares(Jf, v, params, deficient, x):
    """``x`` with ``Jf x ≈ v`` by the rule: on ``Jf Jfᵀ`` (then ``x = Jfᵀ y``) when
    ``Jf`` is wide or square, else on ``Jfᵀ Jf`` (``deficient`` applies there)."""
    m, n = Jf.shape
    if m > n:
        A, b = _normal_equations(Jf, v)
        if not normal_solve(A, b, params, deficient, x):
            _zero(x)
        return
    G = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            t = 0.0
            for k in range(n):
                t += Jf[i, k] * Jf[j, k]
            G[i, j] = G[j, i] = t
    y = np.empty(m)
    _zero(x)
    if normal_solve(G, v, params, False, y):
        for i in range(m):
            for k in range(n):
                x[k] += Jf[i, k] * y[i]


@njit(cache=True)
def _clamp(Ja, v, A, b, d, lo, hi, params, tall):
    """Clamp the joints of the step ``d`` that cross ``lo ≤ d ≤ hi`` onto the bound and
    re-solve over the others, at most twice, then clip: :func:`robot_ik.ik.loop.clamp_normal`
    on ``A = JaᵀJa``, ``b = Jaᵀv`` (``tall``), else :func:`robot_ik.ik.loop.clamp_step`
    on ``Ja``."""
    n = d.shape[0]
    rank = params[P_RANK]
    fixed = np.zeros(n, dtype=np.bool_)
    free = np.empty(n, dtype=np.int64)
    for _ in range(2):
        newly = 0
        for i in range(n):
            if not fixed[i] and (d[i] < lo[i] or d[i] > hi[i]):
                fixed[i] = True
                newly += 1
                d[i] = lo[i] if d[i] < lo[i] else hi[i]
        nf = 0
        for i in range(n):
            if not fixed[i]:
                free[nf] = i
                nf += 1
        if newly == 0 or nf == 0:
            break
        x = np.empty(nf)
        if tall:
            rhs = np.empty(nf)
            Af = np.empty((nf, nf))
            for a in range(nf):
                i = free[a]
                t = b[i]
                for j in range(n):
                    if fixed[j]:
                        t -= A[i, j] * d[j]
                rhs[a] = t
                for c in range(nf):
                    Af[a, c] = A[i, free[c]]
            if not normal_solve(Af, rhs, params, rank < nf, x):
                _zero(x)
        else:
            m = Ja.shape[0]
            v2 = v.copy()
            Jf = np.empty((m, nf))
            for k in range(m):
                for j in range(n):
                    if fixed[j]:
                        v2[k] -= Ja[k, j] * d[j]
                for c in range(nf):
                    Jf[k, c] = Ja[k, free[c]]
            _least_squares(Jf, v2, params, False, x)
        for a in range(nf):
            d[free[a]] = x[a]
    for i in range(n):
        d[i] = min(max(d[i], lo[i]), hi[i])


@njit(cache=True)
def _normal_equations(Ja, v):
    """``A = JaᵀJa`` and ``b = Jaᵀv``: plain loops on the small systems of one arm (a
    BLAS call costs more than the arithmetic there), BLAS on a humanoid's."""
    m, n = Ja.shape
    if m * n * n > 4096:
        return Ja.T @ Ja, Ja.T @ v
    A = np.zeros((n, n))
    b = np.zeros(n)
    for k in range(m):
        for i in range(n):
            a = Ja[k, i]
            b[i] += a * v[k]
            for j in range(i + 1):
                A[i, j] += a * Ja[k, j]
    for i in range(n):
        for j in range(i):
            A[j, i] = A[i, j]
    return A, b


@njit(cache=True)
def advance(J, e, q, index, state, max_step, out):
    """One step of the clamped linear rule from ``q``: the next iterate.

    Args:
        J: the stacked weighted Jacobian, full width (m, nv).
        e: the stacked weighted error (m,); the step solves ``J dq ≈ -e``.
        q: the hinge and slide coordinates the active dofs index (any length).
        index: (2, na) int64: row 0, where each active dof's coordinate sits in ``q``;
            row 1, its column in ``J``.
        state: ``PARAMS + 3 na`` numbers: the rule and its settings (``P_*``), the lower
            and the upper limits of the active coordinates, and (output) the bounded
            step ``dq`` (na) [rad or m].
        max_step: bound on ``‖dq‖₂`` [rad or m].
        out: output like ``q``, a copy of it on entry: the active coordinates are
            overwritten with ``clip(q + dq)``.

    Returns:
        whether the step is finite (else ``dq`` and ``out`` are not to be used).
    """
    n = index.shape[1]
    qi = index[0]
    params = state[:PARAMS]
    lower = state[PARAMS : PARAMS + n]
    upper = state[PARAMS + n : PARAMS + 2 * n]
    dq = state[PARAMS + 2 * n :]
    if params[P_ALL_ACTIVE] != 0.0:
        Ja = J
    else:
        Ja = np.empty((J.shape[0], n))
        for c in range(n):
            for k in range(J.shape[0]):
                Ja[k, c] = J[k, index[1, c]]
    v = np.empty(e.shape[0])
    for k in range(e.shape[0]):
        v[k] = -e[k]
    tall = Ja.shape[0] > n
    A = np.empty((0, 0))
    b = np.empty(0)
    if tall:  # the normal equations are formed once, kept for the clamping
        A, b = _normal_equations(Ja, v)
        if not normal_solve(A, b, params, params[P_RANK] < n, dq):
            _zero(dq)
    else:
        _least_squares(Ja, v, params, False, dq)
    if params[P_LIMITED] != 0.0:
        crosses = False
        for i in range(n):
            y = q[qi[i]] + dq[i]
            if y < lower[i] or y > upper[i]:
                crosses = True
        if crosses:
            lo = np.empty(n)
            hi = np.empty(n)
            for i in range(n):
                lo[i] = lower[i] - q[qi[i]]
                hi[i] = upper[i] - q[qi[i]]
            _clamp(Ja, v, A, b, dq, lo, hi, params, tall)
    norm = 0.0
    for i in range(n):
        norm += dq[i] * dq[i]
    norm = math.sqrt(norm)
    if not norm < 1e300:  # NaN or inf: never take the step
        return False
    scale = max_step / norm if norm > max_step else 1.0
    for i in range(n):
        dq[i] *= scale
        y = q[qi[i]] + dq[i]
        out[qi[i]] = min(max(y, lower[i]), upper[i])
    return True


@njit(cache=True)
def clip_into(q, lower, upper):
    """Clip ``q`` into ``[lower, upper]`` in place; returns ``False`` (``q`` untouched)
    when a value is not finite."""
    for i in range(q.shape[0]):
        if not math.isfinite(q[i]):
            return False
    for i in range(q.shape[0]):
        q[i] = min(max(q[i], lower[i]), upper[i])
    return True


# ------------------------------------------------- the arithmetic of the pose task
@njit(cache=True)
def write_pose_goal(p, quat, goal):
    """A pose goal into the buffer ``goal`` (22,): the position ``p`` (3) [m], the flat
    rotation matrix (9) of the normalized ``quat`` (w, x, y, z), its x and y axes (6) and
    the unit quaternion (4). Returns ``False``, writing nothing, unless every number is
    finite and ``1e-18 < ‖quat‖² < inf`` (the caller then validates the slow way)."""
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    n2 = w * w + x * x + y * y + z * z
    if not (1e-18 < n2 < math.inf and math.isfinite(p[0] + p[1] + p[2])):
        return False
    s = 1.0 / math.sqrt(n2)
    w, x, y, z = w * s, x * s, y * s, z * s
    m = unit_quat_matrix_entries(w, x, y, z)
    goal[0], goal[1], goal[2] = p[0], p[1], p[2]
    for i in range(9):
        goal[3 + i] = m[i]
    for r in range(3):  # the x axis is column 0 of R, the y axis column 1
        goal[12 + r] = m[3 * r]
        goal[15 + r] = m[3 * r + 1]
    goal[18], goal[19], goal[20], goal[21] = w, x, y, z
    return True


@njit(cache=True)
def pose_axes_error(pos, rot, goal, wp, wr, e):
    """The two-axis pose error of a frame's origin (Zhao & Badler 1994): ``e = [w_p (p -
    p_g); w_r (r_x - r_x^g); w_r (r_y - r_y^g)]`` (9,) from the frame's position ``pos``
    (3,) and flat rotation ``rot`` (9,), with ``goal`` = (p_g (3), flat R_g (9)).

    Returns:
        ``(‖p - p_g‖ [m], the angle between R and R_g [rad])``.
    """
    ex, ey, ez = pos[0] - goal[0], pos[1] - goal[1], pos[2] - goal[2]
    e[0], e[1], e[2] = wp * ex, wp * ey, wp * ez
    for r in range(3):  # the x axis is column 0 of R, the y axis column 1
        e[3 + r] = wr * (rot[3 * r] - goal[3 + 3 * r])
        e[6 + r] = wr * (rot[3 * r + 1] - goal[4 + 3 * r])
    c = -1.0
    for i in range(9):
        c += rot[i] * goal[3 + i]
    c = min(1.0, max(-1.0, 0.5 * c))
    return math.sqrt(ex * ex + ey * ey + ez * ez), math.acos(c)


@njit(cache=True)
def pose_axes_jacobian(J6, rot, wp, wr, J):
    """The Jacobian (9, nv) of :func:`pose_axes_error` into ``J`` from the frame's
    ``J6 = [J_p; J_ω]`` (6, nv): ``w_p J_p`` and ``w_r K J_ω`` with ``K = -[[r_x]×;
    [r_y]×]``, since ``ṙ = ω × r = -[r]× ω``."""
    for j in range(J6.shape[1]):
        w0, w1, w2 = J6[3, j], J6[4, j], J6[5, j]
        J[0, j] = wp * J6[0, j]
        J[1, j] = wp * J6[1, j]
        J[2, j] = wp * J6[2, j]
        for a in range(2):  # a = 0: the x axis, 1: the y axis
            r0, r1, r2 = rot[a], rot[3 + a], rot[6 + a]
            J[3 + 3 * a, j] = wr * (r2 * w1 - r1 * w2)
            J[4 + 3 * a, j] = wr * (r0 * w2 - r2 * w0)
            J[5 + 3 * a, j] = wr * (r1 * w0 - r0 * w1)


@njit(cache=True)
def body_points(xpos, xmat, bodies, local, points):
    """``points[i] = x_b + R_b c_i`` (n, 3) [m]: points fixed on bodies, with ``x_b`` =
    ``xpos[bodies[i]]``, flat ``R_b`` = ``xmat[bodies[i]]`` and ``c_i`` = ``local[i]``."""
    for i in range(bodies.shape[0]):
        b = bodies[i]
        for r in range(3):
            points[i, r] = xpos[b, r] + (
                xmat[b, 3 * r] * local[i, 0]
                + xmat[b, 3 * r + 1] * local[i, 1]
                + xmat[b, 3 * r + 2] * local[i, 2]
            )


@njit(cache=True)
def points_error(xpos, xmat, bodies, local, goals, wrows, points, e):
    """The stacked position error of points fixed on bodies (:func:`body_points`,
    written into ``points``): ``e[3i:3i+3] = w (p_i - goals[i])`` with ``w`` =
    ``wrows[3i]``.

    Returns:
        the largest ``‖p_i - goals[i]‖`` [m].
    """
    body_points(xpos, xmat, bodies, local, points)
    worst = 0.0
    for i in range(bodies.shape[0]):
        s = 0.0
        for r in range(3):
            d = points[i, r] - goals[i, r]
            e[3 * i + r] = wrows[3 * i + r] * d
            s += d * d
        worst = max(worst, s)
    return math.sqrt(worst)


@njit(cache=True)
def direction_error(points, ends, goal, active, weights, n, length, e):
    """The rows ``e_s = w_s (n_s - u_s)`` (3 per segment) of segments ``s`` from point
    ``ends[s, 0]`` to ``ends[s, 1]`` of ``points`` (n, 3) [m]: ``n_s`` their unit
    directions (written into ``n``, the lengths [m] into ``length``), ``u_s`` = ``goal[s]``,
    ``w_s`` = ``weights[s]``; zero rows where ``active[s]`` is false."""
    for s in range(ends.shape[0]):
        a, b = ends[s, 0], ends[s, 1]
        dx, dy, dz = (
            points[b, 0] - points[a, 0],
            points[b, 1] - points[a, 1],
            points[b, 2] - points[a, 2],
        )
        L = max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-9)
        length[s] = L
        n[s, 0], n[s, 1], n[s, 2] = dx / L, dy / L, dz / L
        w = weights[s]
        for r in range(3):
            e[3 * s + r] = w * (n[s, r] - goal[s, r]) if active[s] else 0.0


@njit(cache=True)
def direction_jacobian(JP, ends, n, length, weights, active, J):
    """The Jacobian (3 S, nv) of :func:`direction_error` into ``J`` from the points'
    Jacobians ``JP`` (n, 3, nv): ``w_s (I - n_s n_sᵀ) (J_b - J_a) / ‖d_s‖``."""
    nv = JP.shape[2]
    proj = np.empty((3, 3))
    for s in range(ends.shape[0]):
        a, b = ends[s, 0], ends[s, 1]
        if not active[s]:
            for r in range(3):
                for j in range(nv):
                    J[3 * s + r, j] = 0.0
            continue
        k = weights[s] / length[s]
        for r in range(3):
            for c in range(3):
                proj[r, c] = ((1.0 if r == c else 0.0) - n[s, r] * n[s, c]) * k
        for j in range(nv):
            d0, d1, d2 = (
                JP[b, 0, j] - JP[a, 0, j],
                JP[b, 1, j] - JP[a, 1, j],
                JP[b, 2, j] - JP[a, 2, j],
            )
            for r in range(3):
                J[3 * s + r, j] = proj[r, 0] * d0 + proj[r, 1] * d1 + proj[r, 2] * d2


@njit(cache=True)
def distance_rows(
    jac, pair_bodies, witness, pairs, hits, dist, slopes, geom_xpos, scale, groups, JW, J
):
    """The Jacobian rows of pair distances (:mod:`robot_ik.ik.collision`) into ``J``
    (rows past the hits zeroed): row ``r``, of pair ``i = hits[r]``, is ``slopes[r] nᵀ
    (J_b - J_a)`` times the column factors ``scale[groups[r]]`` (nv,), with ``J_a``,
    ``J_b`` the Jacobians (into ``JW[r]`` (6, nv)) of the pair's witness points
    ``witness[i]`` = ``(p_a, p_b)`` [m] on its bodies ``pair_bodies[i]``
    (:func:`point_jacobians`, with ``jac`` = ``(cdof, subtree_com, body_rootid,
    chains)``) and ``n`` the unit normal from geom a to geom b (``pairs[i]``):
    along the witness points, flipped when the pair penetrates (``dist[r] < 0``), along
    the geoms' centres (``geom_xpos``) when the points coincide."""
    nv = J.shape[1]
    for r in range(J.shape[0]):
        for j in range(nv):
            J[r, j] = 0.0
    cdof, subtree_com, body_rootid, chains = jac
    for r in range(hits.shape[0]):
        i = hits[r]
        _point_jacobian(
            cdof, subtree_com, body_rootid, chains, pair_bodies[i, 0], witness[i, :3], JW[r, :3]
        )
        _point_jacobian(
            cdof, subtree_com, body_rootid, chains, pair_bodies[i, 1], witness[i, 3:], JW[r, 3:]
        )
        vx = witness[i, 3] - witness[i, 0]
        vy = witness[i, 4] - witness[i, 1]
        vz = witness[i, 5] - witness[i, 2]
        norm = math.sqrt(vx * vx + vy * vy + vz * vz)
        if norm > 1e-9:
            s = (1.0 if dist[r] >= 0 else -1.0) / norm
        else:
            a, b = pairs[i, 0], pairs[i, 1]
            vx = geom_xpos[b, 0] - geom_xpos[a, 0]
            vy = geom_xpos[b, 1] - geom_xpos[a, 1]
            vz = geom_xpos[b, 2] - geom_xpos[a, 2]
            s = 1.0 / max(math.sqrt(vx * vx + vy * vy + vz * vz), 1e-12)
        vx, vy, vz = vx * s, vy * s, vz * s
        g = groups[r]
        for j in range(nv):
            d = (
                vx * (JW[r, 3, j] - JW[r, 0, j])
                + vy * (JW[r, 4, j] - JW[r, 1, j])
                + vz * (JW[r, 5, j] - JW[r, 2, j])
            )
            J[r, j] = d * slopes[r] * scale[g, j]


@njit(cache=True)
def axes_error(rot, goal, w, e):
    """The two-axis orientation error (Zhao & Badler 1994) ``e = [w (r_x - r_x^g); w (r_y
    - r_y^g)]`` (6,) from the frame's flat rotation ``rot`` (9,) and the flat goal
    matrix ``goal`` (9,).

    Returns:
        the angle between R and R_g [rad].
    """
    c = -1.0
    for r in range(3):  # the x axis is column 0 of R, the y axis column 1
        e[r] = w * (rot[3 * r] - goal[3 * r])
        e[3 + r] = w * (rot[3 * r + 1] - goal[3 * r + 1])
    for i in range(9):
        c += rot[i] * goal[i]
    return math.acos(min(1.0, max(-1.0, 0.5 * c)))


@njit(cache=True)
def axes_jacobian(Jr, rot, w, J):
    """The Jacobian (6, nv) of :func:`axes_error` into ``J`` from the frame's rotation
    Jacobian ``Jr`` (3, nv): ``w K J_ω`` with ``K = -[[r_x]×; [r_y]×]``."""
    for j in range(Jr.shape[1]):
        w0, w1, w2 = Jr[0, j], Jr[1, j], Jr[2, j]
        for a in range(2):  # a = 0: the x axis, 1: the y axis
            r0, r1, r2 = rot[a], rot[3 + a], rot[6 + a]
            J[3 * a, j] = w * (r2 * w1 - r1 * w2)
            J[1 + 3 * a, j] = w * (r0 * w2 - r2 * w0)
            J[2 + 3 * a, j] = w * (r1 * w0 - r0 * w1)


@njit(cache=True)
def _spd_solve(A, rhs, W, x):
    """``A x = rhs`` for a symmetric positive definite ``A``: Cholesky, LU where rounding
    leaves ``A`` not quite positive definite (as :func:`robot_ik.retarget.boxlsq.spd_solve`)."""
    info, _ = _cholesky_solve(A, rhs, W, x)
    if info != 0:
        _lu_solve(A, rhs, W, x)


@njit(cache=True)
def _box_free_move(H, g, lo, hi, fixed, x, A, rhs, W, xs):
    """One free move of :func:`box_lsq`: the minimizer over the free variables with the
    fixed ones held, taken as far as the box allows; returns whether a bound blocked it
    (and that variable is fixed now)."""
    n = x.shape[0]
    free = np.empty(n, dtype=np.int64)
    nf = 0
    for i in range(n):
        if not fixed[i]:
            free[nf] = i
            nf += 1
    if nf == 0:
        return False
    for a in range(nf):
        i = free[a]
        t = g[i]
        for k in range(n):
            if fixed[k]:
                t += H[i, k] * x[k]
        rhs[a] = -t
        for b in range(nf):
            A[a, b] = H[i, free[b]]
    _spd_solve(A[:nf, :nf], rhs[:nf], W[:nf, :nf], xs[:nf])
    big = 0.0
    for a in range(nf):
        xs[a] -= x[free[a]]  # the move d
        big = max(big, abs(xs[a]))
    if not big > 1e-14:
        return False
    jmin, tmin = -1, math.inf
    for a in range(nf):
        i, d = free[a], xs[a]
        t = (hi[i] - x[i]) / d if d > 0 else ((lo[i] - x[i]) / d if d < 0 else math.inf)
        if t < tmin:
            jmin, tmin = a, t
    alpha = min(1.0, tmin)
    for a in range(nf):
        x[free[a]] += alpha * xs[a]
    if alpha < 1.0:
        i = free[jmin]
        x[i] = hi[i] if xs[jmin] > 0 else lo[i]
        fixed[i] = True
        return True
    return False


@njit(cache=True)
def box_lsq(J, e, lo, hi, damping, cap, x):
    """``x = argmin ‖J x + e‖² + λ‖x‖²`` over ``lo ≤ x ≤ hi`` (``lo ≤ 0 ≤ hi``) by the
    primal active-set method (:func:`robot_ik.retarget.boxlsq.box_lsq` describes it),
    at most ``cap`` active-set changes, written into ``x`` (n,)."""
    n = J.shape[1]
    H = J.T @ J
    for i in range(n):
        H[i, i] += damping
    g = J.T @ e
    W, A = np.empty((n, n)), np.empty((n, n))
    rhs, xs = np.empty(n), np.empty(n)
    for i in range(n):
        rhs[i] = -g[i]
    _spd_solve(H, rhs, W, x)
    fixed = np.zeros(n, dtype=np.bool_)
    out = False
    for i in range(n):
        if x[i] < lo[i] or x[i] > hi[i]:
            fixed[i] = True
            out = True
            x[i] = min(max(x[i], lo[i]), hi[i])
    if not out:
        return
    for _ in range(cap):
        if _box_free_move(H, g, lo, hi, fixed, x, A, rhs, W, xs):
            continue
        # No free move left: free the fixed variable whose multiplier has the wrong sign.
        worst, k, anyfixed = -math.inf, 0, False
        for i in range(n):
            gi = g[i]
            for j in range(n):
                gi += H[i, j] * x[j]
            w = 0.0
            if fixed[i]:
                anyfixed = True
                if x[i] <= lo[i]:
                    w -= gi
                if x[i] >= hi[i]:
                    w += gi
            if w > worst:
                worst, k = w, i
        if not anyfixed or worst <= 1e-12:
            break
        fixed[k] = False
    for i in range(n):
        x[i] = min(max(x[i], lo[i]), hi[i])


@njit(cache=True)
def _point_jacobian(cdof, subtree_com, body_rootid, chains, b, point, out):
    """:func:`point_jacobians` of one point on body ``b`` into ``out`` (3, nv)."""
    for r in range(3):
        for j in range(out.shape[1]):
            out[r, j] = 0.0
    c = body_rootid[b]
    ox = point[0] - subtree_com[c, 0]
    oy = point[1] - subtree_com[c, 1]
    oz = point[2] - subtree_com[c, 2]
    for k in range(chains.shape[1]):
        j = chains[b, k]
        if j < 0:
            break
        wx, wy, wz = cdof[j, 0], cdof[j, 1], cdof[j, 2]
        out[0, j] = cdof[j, 3] + (wy * oz - wz * oy)
        out[1, j] = cdof[j, 4] + (wz * ox - wx * oz)
        out[2, j] = cdof[j, 5] + (wx * oy - wy * ox)


@njit(cache=True)
def point_jacobians(cdof, subtree_com, body_rootid, chains, bodies, points, out):
    """The world-aligned position Jacobians ``out[i]`` (3, nv) of the points ``points[i]``
    [m] as points of the bodies ``bodies[i]``, MuJoCo's ``mj_jac`` for many points in one
    call: over the dofs ``j`` of the body's chain (``chains[b]``, :attr:`Robot.dof_chains
    <robot_ik.robot.Robot.dof_chains>`), ``J[:, j] = v_j + ω_j × (p - c)`` with ``(ω_j,
    v_j)`` = ``cdof[j]`` and ``c`` the centre of mass of the body's kinematic tree (needs
    ``mj_comPos`` after the kinematics)."""
    for i in range(bodies.shape[0]):
        _point_jacobian(cdof, subtree_com, body_rootid, chains, bodies[i], points[i], out[i])


@njit(cache=True)
def boxes_apart(geom_xpos, geom_xmat, geom_aabb, pairs, candidates, margins, out):
    """``out[c]``: whether the pair ``pairs[candidates[c]]`` is certainly at least its
    margin ``margins[candidates[c]]`` [m] apart, by the geoms' oriented bounding boxes
    (``geom_aabb``: centre and half-sizes in the geom's frame): their separation along
    any unit axis bounds the distance from below (the projection is 1-Lipschitz), and
    the six face normals are tried (a part of the separating-axis test, Gottschalk, Lin
    & Manocha 1996). ``False`` means only that the boxes come closer than the margin."""
    for c in range(candidates.shape[0]):
        i = candidates[c]
        a, b = pairs[i, 0], pairs[i, 1]
        ca = np.empty(3)
        cb = np.empty(3)
        for r in range(3):
            ca[r] = geom_xpos[a, r]
            cb[r] = geom_xpos[b, r]
            for k in range(3):
                ca[r] += geom_xmat[a, 3 * r + k] * geom_aabb[a, k]
                cb[r] += geom_xmat[b, 3 * r + k] * geom_aabb[b, k]
        apart = False
        for g in range(2):
            s = a if g == 0 else b
            for ax in range(3):  # the axis: column ax of the geom's rotation
                ux, uy, uz = geom_xmat[s, ax], geom_xmat[s, 3 + ax], geom_xmat[s, 6 + ax]
                gap = abs(ux * (cb[0] - ca[0]) + uy * (cb[1] - ca[1]) + uz * (cb[2] - ca[2]))
                for t in range(2):
                    o = a if t == 0 else b
                    for k in range(3):
                        dot = (
                            ux * geom_xmat[o, k]
                            + uy * geom_xmat[o, 3 + k]
                            + uz * geom_xmat[o, 6 + k]
                        )
                        gap -= geom_aabb[o, 3 + k] * abs(dot)
                if gap >= margins[i]:
                    apart = True
        out[c] = apart
