"""Rotation helpers shared by the kinematics, the simulator plugins and the tasks.

Convention everywhere in the SDK: quaternions are ``(w, x, y, z)``, unit norm, and a rotation
matrix ``R`` maps body-frame vectors into the parent (world) frame. Every function broadcasts
over leading dimensions: ``quat`` is ``(..., 4)`` and ``matrix`` is ``(..., 3, 3)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = [
    "axis_angle_from_matrix",
    "matrix_from_axis_angle",
    "matrix_from_quat",
    "matrix_from_rpy",
    "quat_angle",
    "quat_canonical",
    "quat_conj",
    "quat_from_axis_angle",
    "quat_from_matrix",
    "quat_mul",
    "rot_x",
    "rot_z",
    "rpy_from_matrix",
    "tilt_angle",
]


def _as_array(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=np.float64)


def quat_canonical(quat: ArrayLike) -> Array:
    """Normalise ``(..., 4)`` quaternions and flip them to ``w >= 0`` (the same rotation)."""
    q = _as_array(quat)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_conj(quat: ArrayLike) -> Array:
    """Conjugate (the inverse rotation of a unit quaternion), ``(..., 4)``."""
    q = _as_array(quat)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_mul(q1: ArrayLike, q2: ArrayLike) -> Array:
    """Hamilton product ``q1 * q2`` (apply ``q2`` first, then ``q1``), ``(..., 4)``."""
    a = _as_array(q1)
    b = _as_array(q2)
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def matrix_from_quat(quat: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` of ``(..., 4)`` quaternions (normalised first)."""
    q = _as_array(quat)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return m.reshape((*q.shape[:-1], 3, 3))


def quat_from_matrix(matrix: ArrayLike) -> Array:
    """Unit quaternions ``(..., 4)`` with ``w >= 0`` of rotation matrices ``(..., 3, 3)``.

    Shepperd's method: pick the largest of ``w, x, y, z`` to divide by, so the result is
    accurate to machine precision for every rotation (no branch loses precision near 180°).
    """
    m = _as_array(matrix)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    # 4 * (w², x², y², z²), one of them is >= 1 for a rotation
    cand = np.stack(
        [1 + trace, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1
    )
    k = np.argmax(cand, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-300))
    d21 = m[..., 2, 1] - m[..., 1, 2]
    d02 = m[..., 0, 2] - m[..., 2, 0]
    d10 = m[..., 1, 0] - m[..., 0, 1]
    s01 = m[..., 0, 1] + m[..., 1, 0]
    s02 = m[..., 0, 2] + m[..., 2, 0]
    s12 = m[..., 1, 2] + m[..., 2, 1]
    options = np.stack(
        [
            np.stack([s / 4, d21 / s, d02 / s, d10 / s], axis=-1),
            np.stack([d21 / s, s / 4, s01 / s, s02 / s], axis=-1),
            np.stack([d02 / s, s01 / s, s / 4, s12 / s], axis=-1),
            np.stack([d10 / s, s02 / s, s12 / s, s / 4], axis=-1),
        ],
        axis=-2,
    )
    q = np.take_along_axis(options, k[..., None, None], axis=-2)[..., 0, :]
    return quat_canonical(q)


def quat_angle(q1: ArrayLike, q2: ArrayLike | None = None) -> Array:
    """Rotation angle (rad, in ``[0, π]``) of ``q1``, or between ``q1`` and ``q2``.

    Uses ``2·atan2(|v|, |w|)`` of the relative quaternion, which stays accurate for tiny angles
    (``arccos`` of the dot product loses half the digits there).
    """
    a = _as_array(q1)
    rel = a if q2 is None else quat_mul(quat_conj(_as_array(q2)), a)
    rel = rel / np.linalg.norm(rel, axis=-1, keepdims=True)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def tilt_angle(quat: ArrayLike) -> Array:
    """Angle (rad, ``[0, π]``) between a body's z axis and the world z axis, ``(...,)``.

    The tilt of an upright object (vial, beaker) whatever its spin about its own axis: the
    body z axis in world coordinates is the third column of ``R``.
    """
    q = _as_array(quat)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    cos_t = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2]
    # sin from the other two components of the axis, for accuracy near 0
    sin_t = np.hypot(2.0 * (x * z + w * y), 2.0 * (y * z - w * x))
    return np.arctan2(sin_t, cos_t)


def quat_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> Array:
    """Quaternion ``(..., 4)`` of a rotation by ``angle`` (rad) about ``axis`` ``(..., 3)``."""
    ax = _as_array(axis)
    ax = ax / np.linalg.norm(ax, axis=-1, keepdims=True)
    half = 0.5 * _as_array(angle)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * ax], axis=-1)


def matrix_from_axis_angle(rotvec: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``(..., 3)`` (axis · angle, rad)."""
    v = _as_array(rotvec)
    angle = np.linalg.norm(v, axis=-1)
    safe = np.where(angle > 0, angle, 1.0)
    axis = np.where(angle[..., None] > 0, v / safe[..., None], np.array([0.0, 0.0, 1.0]))
    return matrix_from_quat(quat_from_axis_angle(axis, angle))


def axis_angle_from_matrix(matrix: ArrayLike) -> Array:
    """Rotation vectors ``(..., 3)`` (axis · angle, angle in ``[0, π]``) of ``(..., 3, 3)``."""
    q = quat_from_matrix(matrix)
    vnorm = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(vnorm, q[..., 0])
    # angle / sin(angle/2) -> 2 as angle -> 0
    scale = np.where(vnorm > 1e-12, angle / np.where(vnorm > 1e-12, vnorm, 1.0), 2.0)
    return q[..., 1:] * scale[..., None]


def rot_x(angle: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` about x by ``angle`` (rad)."""
    a = _as_array(angle)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    return np.stack([one, zero, zero, zero, c, -s, zero, s, c], axis=-1).reshape((*a.shape, 3, 3))


def rot_z(angle: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` about z by ``angle`` (rad)."""
    a = _as_array(angle)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, zero, s, c, zero, zero, zero, one], axis=-1).reshape((*a.shape, 3, 3))


def matrix_from_rpy(rpy: ArrayLike) -> Array:
    """URDF roll-pitch-yaw ``(..., 3)`` (fixed axes x, y, z) to matrices ``Rz·Ry·Rx``."""
    r, p, y = np.moveaxis(_as_array(rpy), -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    m = np.stack(
        [
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            -sp,
            cp * sr,
            cp * cr,
        ],
        axis=-1,
    )
    return m.reshape((*r.shape, 3, 3))


def rpy_from_matrix(matrix: ArrayLike) -> Array:
    """URDF roll-pitch-yaw ``(..., 3)`` of matrices ``(..., 3, 3)``; inverse of `matrix_from_rpy`.

    At gimbal lock (pitch = ±π/2) roll is set to 0 and yaw carries the whole rotation.
    """
    m = _as_array(matrix)
    pitch = np.arctan2(-m[..., 2, 0], np.hypot(m[..., 0, 0], m[..., 1, 0]))
    locked = np.hypot(m[..., 0, 0], m[..., 1, 0]) < 1e-12
    roll = np.where(locked, 0.0, np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    yaw = np.where(
        locked,
        np.arctan2(-m[..., 0, 1], m[..., 1, 1]),
        np.arctan2(m[..., 1, 0], m[..., 0, 0]),
    )
    return np.stack([roll, pitch, yaw], axis=-1)
