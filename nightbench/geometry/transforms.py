"""Rigid-body transforms in float64: Euler angles (RobotCar), quaternions (nuScenes), SE(3) helpers.

Conventions: 4x4 homogeneous matrices; a stack of N transforms has shape (N, 4, 4).
RobotCar Euler angles: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (the SDK's ``euler_to_so3``).
Quaternions are (w, x, y, z), as nuScenes stores them.
"""

from __future__ import annotations

import numpy as np


def euler_to_matrix(roll, pitch, yaw) -> np.ndarray:
    """Rotation matrices ``Rz(yaw) Ry(pitch) Rx(roll)`` for angles in radians; shape (..., 3, 3)."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw)))
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty(roll.shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def matrix_to_euler(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix`: (..., 3, 3) -> (..., 3) as (roll, pitch, yaw), pitch in [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=np.float64)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def se3_from_xyzrpy(xyzrpy) -> np.ndarray:
    """4x4 transforms from ``[x, y, z, roll, pitch, yaw]`` rows (metres, radians); (..., 6) -> (..., 4, 4).

    This is the SDK's ``build_se3_transform``: ``[R | t]`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
    """
    v = np.asarray(xyzrpy, dtype=np.float64)
    T = np.zeros(v.shape[:-1] + (4, 4))
    T[..., :3, :3] = euler_to_matrix(v[..., 3], v[..., 4], v[..., 5])
    T[..., :3, 3] = v[..., :3]
    T[..., 3, 3] = 1.0
    return T


def xyzrpy_from_se3(T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`se3_from_xyzrpy`: (..., 4, 4) -> (..., 6)."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[..., :3, 3], matrix_to_euler(T[..., :3, :3])], axis=-1)


def inv_se3(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4) using the transpose of the rotation."""
    T = np.asarray(T, dtype=np.float64)
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", R_t, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrices from unit quaternions (w, x, y, z); (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) with w >= 0 from rotation matrices; (..., 3, 3) -> (..., 4)."""
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Magnitudes from the diagonal, signs from the off-diagonal terms (stable for all rotations).
    w = np.sqrt(np.maximum(0.0, 1 + m00 + m11 + m22)) / 2
    x = np.sqrt(np.maximum(0.0, 1 + m00 - m11 - m22)) / 2
    y = np.sqrt(np.maximum(0.0, 1 - m00 + m11 - m22)) / 2
    z = np.sqrt(np.maximum(0.0, 1 - m00 - m11 + m22)) / 2
    x = np.copysign(x, R[..., 2, 1] - R[..., 1, 2])
    y = np.copysign(y, R[..., 0, 2] - R[..., 2, 0])
    z = np.copysign(z, R[..., 1, 0] - R[..., 0, 1])
    q = np.stack([w, x, y, z], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def se3_from_quat(translation, rotation_wxyz) -> np.ndarray:
    """4x4 transforms from translations (..., 3) and quaternions (..., 4) as nuScenes stores them."""
    t = np.asarray(translation, dtype=np.float64)
    T = np.zeros(t.shape[:-1] + (4, 4))
    T[..., :3, :3] = quat_to_matrix(rotation_wxyz)
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def slerp_quat(q0: np.ndarray, q1: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of quaternions (N, 4) with weights alpha (N,) in [0, 1]."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64).copy()
    alpha = np.asarray(alpha, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # take the short way round
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-9
    safe = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1 - alpha, np.sin((1 - alpha) * theta) / safe)
    w1 = np.where(small, alpha, np.sin(alpha * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def interpolate_poses(t_query, t_samples, T_world_samples) -> np.ndarray:
    """Poses at ``t_query`` (M,) from a sorted pose log (``t_samples`` (N,), ``T_world_samples`` (N, 4, 4)).

    Linear in translation, slerp in rotation, between the two bracketing samples; one
    ``searchsorted`` for all queries. Raises ``ValueError`` naming the first query outside
    ``[t_samples[0], t_samples[-1]]``: never extrapolates, never wraps.
    Timestamps are int64 (microseconds) or float; weights are computed in float64.
    """
    t_query = np.asarray(t_query)
    t_samples = np.asarray(t_samples)
    T = np.asarray(T_world_samples, dtype=np.float64)
    outside = (t_query < t_samples[0]) | (t_query > t_samples[-1])
    if np.any(outside):
        bad = t_query[outside]
        raise ValueError(
            f"{outside.sum()} timestamp(s) outside the pose log [{t_samples[0]}, {t_samples[-1]}], "
            f"first {bad[0]}"
        )
    hi = np.clip(np.searchsorted(t_samples, t_query, side="right"), 1, len(t_samples) - 1)
    lo = hi - 1
    span = (t_samples[hi] - t_samples[lo]).astype(np.float64)
    alpha = np.where(span > 0, (t_query - t_samples[lo]).astype(np.float64) / np.where(span > 0, span, 1), 0.0)
    q = slerp_quat(matrix_to_quat(T[lo, :3, :3]), matrix_to_quat(T[hi, :3, :3]), alpha)
    out = np.zeros((len(t_query), 4, 4))
    out[:, :3, :3] = quat_to_matrix(q)
    out[:, :3, 3] = (1 - alpha)[:, None] * T[lo, :3, 3] + alpha[:, None] * T[hi, :3, 3]
    out[:, 3, 3] = 1.0
    return out
