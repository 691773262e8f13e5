"""Rotations and rigid transforms used across the project.

Conventions (DESIGN section 4):

- ``rpy`` is roll, pitch, yaw [rad] with ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
- Quaternions are ``quat_xyzw`` (pinocchio's order), unit norm.
- A transform ``transform_a_to_b`` is a 4x4 homogeneous matrix mapping
  coordinates in frame ``a`` to frame ``b``: ``p_in_b = T[:3, :3] @ p_in_a + T[:3, 3]``.
- ``so3`` vectors are rotation vectors (axis times angle) [rad].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cubix_mission.errors import ConfigError

__all__ = [
    "skew",
    "matrix_from_rpy",
    "rpy_from_matrix",
    "matrix_from_quat_xyzw",
    "quat_xyzw_from_matrix",
    "exp_so3",
    "log_so3",
    "transform_from",
    "invert_transform",
    "project_to_so3",
]

Array = NDArray[np.float64]


def skew(v: ArrayLike) -> Array:
    """Return the cross-product matrix ``[v]x`` with ``skew(a) @ b == cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _floats3x3(R: ArrayLike) -> list[list[float]]:
    """The nine entries of a 3x3 matrix as Python floats (scalar arithmetic on them is
    several times faster than indexing a small numpy array, with the same IEEE results)."""
    a = np.asarray(R, dtype=float)
    if a.shape != (3, 3):
        raise ConfigError(f"a rotation matrix must be 3x3, got {a.shape}")
    return a.tolist()


def matrix_from_rpy(rpy: ArrayLike) -> Array:
    """Rotation matrix ``Rz(yaw) Ry(pitch) Rx(roll)`` from ``rpy`` [rad]."""
    roll, pitch, yaw = (float(v) for v in np.asarray(rpy, dtype=float).tolist())
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_from_matrix(R: ArrayLike) -> Array:
    """Inverse of :func:`matrix_from_rpy`; pitch in [-pi/2, pi/2] [rad]."""
    (r00, r01, _), (r10, r11, _), (r20, r21, r22) = _floats3x3(R)
    pitch = math.asin(max(-1.0, min(1.0, -r20)))
    if abs(r20) < 1.0 - 1e-12:
        roll = math.atan2(r21, r22)
        yaw = math.atan2(r10, r00)
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = math.atan2(-r01, r11)
    return np.array([roll, pitch, yaw])


def matrix_from_quat_xyzw(q: ArrayLike) -> Array:
    """Rotation matrix from a quaternion in ``xyzw`` order (normalised here)."""
    x, y, z, w = np.asarray(q, dtype=float).tolist()
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0 or not math.isfinite(n):
        raise ConfigError(f"quaternion must be finite and non-zero, got {q!r}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_xyzw_from_matrix(R: ArrayLike) -> Array:
    """Unit quaternion ``xyzw`` with ``w >= 0`` from a rotation matrix."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _floats3x3(R)
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = (0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s)
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0.0:
        n = -n
    return np.array([x / n, y / n, z / n, w / n])


def exp_so3(omega: ArrayLike) -> Array:
    """Rodrigues' formula: rotation matrix of the rotation vector ``omega`` [rad]."""
    omega = np.asarray(omega, dtype=float)
    theta = math.sqrt(float(omega @ omega))
    K = skew(omega)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return (
        np.eye(3)
        + (math.sin(theta) / theta) * K
        + ((1.0 - math.cos(theta)) / (theta * theta)) * (K @ K)
    )


def log_so3(R: ArrayLike) -> Array:
    """Rotation vector (axis * angle, angle in [0, pi]) of a rotation matrix."""
    R = np.asarray(R, dtype=float)
    cos_theta = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    theta = math.acos(cos_theta)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return 0.5 * v
    if math.pi - theta < 1e-4:
        # Near pi the antisymmetric part vanishes: take the axis from R + I.
        B = 0.5 * (R + np.eye(3))
        k = int(np.argmax(np.diag(B)))
        axis = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
        axis /= np.linalg.norm(axis)
        if axis @ v < 0.0:
            axis = -axis
        return theta * axis
    return (theta / (2.0 * math.sin(theta))) * v


def transform_from(rotation: ArrayLike, translation: ArrayLike) -> Array:
    """4x4 homogeneous transform from a 3x3 rotation and a translation [m]."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, dtype=float)
    T[:3, 3] = np.asarray(translation, dtype=float)
    return T


def invert_transform(T: ArrayLike) -> Array:
    """Inverse of a rigid transform, without a general matrix inverse."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def project_to_so3(R: ArrayLike) -> Array:
    """Nearest rotation matrix (SVD), to remove drift from integrated rotations."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt
