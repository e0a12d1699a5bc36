"""Rotations: the one home of the package's rotation conversions.

IK, motion capture, retargeting, skinning and the viewer all convert rotations
through this module, so each conversion has one behaviour.

Conventions:
    * Rotation matrices act on column vectors: ``v_parent = R_parent_child @ v_child``.
    * Quaternions are ``(w, x, y, z)`` (scalar first), as in :mod:`robot_ik.robot`
      and MuJoCo.
    * Euler sequences are *intrinsic* and written in the order the BVH channels list
      them: the sequence ``"ZYX"`` with angles ``(a, b, c)`` is
      ``R = Rz(a) @ Ry(b) @ Rx(c)``. Angles are radians here (BVH channel values
      are degrees; :class:`~robot_ik.mocap.motion.Motion` converts).
    * A quaternion need not be unit length: :func:`quat_to_matrix` normalizes it. A
      zero or non-finite quaternion has no rotation and raises
      :class:`~robot_ik.errors.InputError` (never a NaN or a zero matrix). Inner loops
      that call MuJoCo's ``mju_quat2Mat`` directly do so only on quaternions MuJoCo
      computed itself, which are unit length.

Everything is vectorized over leading axes (frames, joints).
"""

from __future__ import annotations

import warnings

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from robot_ik.errors import InputError

FloatArray = NDArray[np.float64]

AXES = "XYZ"


def axis_rotation(axis: str, angle_rad: ArrayLike) -> FloatArray:
    """Elementary rotation matrices about one coordinate axis.

    Args:
        axis: ``"X"``, ``"Y"`` or ``"Z"`` (case-insensitive).
        angle_rad: angles [rad], any shape ``S``.

    Returns:
        ``S + (3, 3)`` rotation matrices.

    Raises:
        InputError: for an axis other than X, Y, Z.
    """
    a = axis.upper()
    if a not in AXES or len(a) != 1:
        raise InputError(f"unknown rotation axis {axis!r}; axes: X, Y, Z")
    ang = np.asarray(angle_rad, dtype=np.float64)
    c, s = np.cos(ang), np.sin(ang)
    out = np.zeros((*ang.shape, 3, 3))
    i = AXES.index(a)
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def euler_to_matrix(angles_rad: ArrayLike, order: str) -> FloatArray:
    """Rotation matrices of intrinsic Euler sequences of any length.

    Args:
        angles_rad: ``S + (n,)`` angles [rad], one per letter of ``order``.
        order: axis letters in application order, e.g. ``"ZYX"`` or ``"XZY"``.

    Returns:
        ``S + (3, 3)``: ``R = R_order[0](a0) @ R_order[1](a1) @ ...``.
    """
    ang = np.asarray(angles_rad, dtype=np.float64)
    if ang.shape[-1:] != (len(order),):
        raise InputError(
            f"euler angles have shape {ang.shape}; expected (..., {len(order)}) for order {order!r}"
        )
    out = np.broadcast_to(np.eye(3), (*ang.shape[:-1], 3, 3)).copy()
    for n, axis in enumerate(order):
        out = out @ axis_rotation(axis, ang[..., n])
    return out


def matrix_to_euler(matrix: ArrayLike, order: str) -> FloatArray:
    """Intrinsic Euler angles [rad] of rotation matrices (inverse of :func:`euler_to_matrix`).

    Args:
        matrix: ``S + (3, 3)`` rotation matrices.
        order: three axis letters, Tait-Bryan (``"ZYX"``, ``"XZY"`` ...) or proper
            Euler (``"ZXZ"`` ...).

    Returns:
        ``S + (3,)`` angles [rad]; the first and last in ``(-pi, pi]``. Within
        1e-7 rad of gimbal lock (scipy's threshold) the rotation is taken as
        locked and the angles reproduce it to a few 1e-7 rad; elsewhere exactly.
    """
    o = order.upper()
    if len(o) != 3 or any(a not in AXES for a in o) or o[0] == o[1] or o[1] == o[2]:
        raise InputError(
            f"cannot invert euler order {order!r}; need three axes of X, Y, Z with no "
            "axis repeated next to itself (e.g. ZYX, XZY, ZXZ)"
        )
    m = np.asarray(matrix, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros((*m.shape[:-2], 3))
    with warnings.catch_warnings():
        # At gimbal lock scipy sets the third angle to 0, which still reproduces R.
        warnings.simplefilter("ignore", UserWarning)
        ang = Rotation.from_matrix(flat).as_euler(o, degrees=False)
    return np.asarray(ang.reshape(*m.shape[:-2], 3), dtype=np.float64)


def matrix_to_quat(matrix: ArrayLike) -> FloatArray:
    """Unit quaternions ``(w, x, y, z)`` of rotation matrices ``S + (3, 3)`` -> ``S + (4,)``."""
    m = np.asarray(matrix, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros((*m.shape[:-2], 4))
    xyzw = Rotation.from_matrix(flat).as_quat()
    return np.asarray(np.roll(xyzw, 1, axis=-1).reshape(*m.shape[:-2], 4), dtype=np.float64)


def quat_to_matrix(quat: ArrayLike) -> FloatArray:
    """Rotation matrices ``S + (3, 3)`` of quaternions ``S + (4,)`` (w, x, y, z), normalized."""
    q = np.asarray(quat, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~np.isfinite(norm)) or np.any(norm < 1e-12):
        raise InputError("quaternions must be finite and non-zero")
    w, x, y, z = np.moveaxis(q / norm, -1, 0)
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


@njit(cache=True)
def unit_quat_matrix_entries(
    w: float, x: float, y: float, z: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The nine row-major entries of the rotation matrix of a *unit* quaternion, on plain
    floats: the scalar form of :func:`quat_to_matrix` for inner loops that hold one
    quaternion (the IK's goal writers, in Python and in compiled code). The caller has
    validated and normalized it."""
    ww, wx, wy, wz = w * w, w * x, w * y, w * z
    xx, xy, xz, yy, yz, zz = x * x, x * y, x * z, y * y, y * z, z * z
    return (
        ww + xx - yy - zz,
        2.0 * (xy - wz),
        2.0 * (xz + wy),
        2.0 * (xy + wz),
        ww - xx + yy - zz,
        2.0 * (yz - wx),
        2.0 * (xz - wy),
        2.0 * (yz + wx),
        ww - xx - yy + zz,
    )


def rotation_between(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """The smallest rotation taking direction ``a`` onto direction ``b``.

    Args:
        a: ``S + (3,)`` vectors (need not be unit).
        b: ``S + (3,)`` vectors, broadcastable with ``a``.

    Returns:
        ``S + (3, 3)`` matrices with ``R @ a_hat = b_hat``; for opposite vectors a
        half turn about an axis perpendicular to ``a``. Zero vectors give identity.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    degenerate = (na[..., 0] < 1e-12) | (nb[..., 0] < 1e-12)
    ua = a / np.where(na < 1e-12, 1.0, na)
    ub = b / np.where(nb < 1e-12, 1.0, nb)
    v = np.cross(ua, ub)
    c = np.sum(ua * ub, axis=-1)
    # Rodrigues in the form R = I + [v]x + [v]x^2 / (1 + c), stable away from c = -1.
    vx = np.zeros((*v.shape[:-1], 3, 3))
    vx[..., 0, 1], vx[..., 0, 2] = -v[..., 2], v[..., 1]
    vx[..., 1, 0], vx[..., 1, 2] = v[..., 2], -v[..., 0]
    vx[..., 2, 0], vx[..., 2, 1] = -v[..., 1], v[..., 0]
    opposite = c < -1.0 + 1e-9
    denom = np.where(opposite, 1.0, 1.0 + c)[..., None, None]
    out = np.eye(3) + vx + (vx @ vx) / denom
    if np.any(opposite):
        # Half turn about any axis perpendicular to a: R = 2 n n^T - I.
        ao = ua[opposite]
        helper = np.where(np.abs(ao[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        n = np.cross(ao, helper)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        out[opposite] = 2 * n[:, :, None] * n[:, None, :] - np.eye(3)
    out[degenerate] = np.eye(3)
    return out


def kabsch(source: ArrayLike, target: ArrayLike, *, weights: ArrayLike | None = None) -> FloatArray:
    """Rotation best mapping ``source`` directions onto ``target`` (Wahba's problem).

    Minimizes ``sum_i w_i |R s_i - t_i|^2`` over rotations (Kabsch 1976), batched.

    Args:
        source: ``S + (n, 3)`` vectors.
        target: ``S + (n, 3)`` vectors.
        weights: ``(n,)`` or ``S + (n,)`` non-negative weights (default 1).

    Returns:
        ``S + (3, 3)`` proper rotations (det +1).
    """
    s = np.asarray(source, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    w = np.ones(s.shape[:-1]) if weights is None else np.broadcast_to(weights, s.shape[:-1])
    h = np.einsum("...n,...ni,...nj->...ij", w, t, s)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    fix = np.ones((*h.shape[:-2], 3))
    fix[..., 2] = d
    return np.asarray(u @ (fix[..., :, None] * vt), dtype=np.float64)
