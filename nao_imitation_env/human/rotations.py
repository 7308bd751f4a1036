"""Quaternion and Euler-angle helpers in MVN conventions (vectorised over leading axes).

Quaternions are (w, x, y, z), unit length, and rotate child (segment) coordinates into parent
(world) coordinates: ``v_world = R(q) v_segment``. MVN joint angles are the relative rotation
``R_rel = R_parent^T R_child`` written as intrinsic Z-X-Y Euler angles,
``R_rel = Rz(a) Rx(b) Ry(c)``, so ``angles = (a, b, c)`` in that order.
"""

from __future__ import annotations

import numpy as np

#: Below this angle between two quaternions, slerp falls back to normalised lerp (no 0/0).
_SLERP_LINEAR_BELOW_RAD = 1e-6


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``q / |q|`` along the last axis."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 * q2`` (apply q2 first, then q1)."""
    w1, x1, y1, z1 = np.moveaxis(np.asarray(q1, dtype=float), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(np.asarray(q2, dtype=float), -1, 0)
    return np.stack(
        (
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ),
        axis=-1,
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion, (w, -x, -y, -z)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def slerp(q0: np.ndarray, q1: np.ndarray, u: float | np.ndarray) -> np.ndarray:
    """Spherical linear interpolation from ``q0`` (u = 0) to ``q1`` (u = 1), shortest path.

    ``slerp = (sin((1-u) th) q0 + sin(u th) q1') / sin(th)`` with ``cos(th) = |q0 . q1|`` and
    ``q1' = sign(q0 . q1) q1`` (q and -q are the same rotation; the sign flip picks the short arc).
    """
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    u = np.asarray(u, dtype=float)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.minimum(np.abs(dot), 1.0)  # np.clip(|dot|, 0, 1), without its call overhead
    theta = np.arccos(dot)
    sin_theta = np.sin(theta)
    small = theta < _SLERP_LINEAR_BELOW_RAD
    if not small.any():  # the usual case: the np.where below would pick the sine weights
        w0 = np.sin((1.0 - u) * theta) / sin_theta
        w1 = np.sin(u * theta) / sin_theta
        return normalize(w0 * q0 + w1 * q1)
    safe_sin = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe_sin)
    w1 = np.where(small, u, np.sin(u * theta) / safe_sin)
    return normalize(w0 * q0 + w1 * q1)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    w, x, y, z = np.moveaxis(normalize(q), -1, 0)
    return np.stack(
        (
            np.stack((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)), -1),
            np.stack((2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)), -1),
            np.stack((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)), -1),
        ),
        axis=-2,
    )


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) with w >= 0 of rotation matrices (..., 3, 3).

    Uses the largest of the four ``4 q_i^2`` diagonal combinations as the pivot, which keeps the
    division well conditioned for every rotation.
    """
    m = np.asarray(m, dtype=float)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    candidates = np.stack(
        (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), -1
    )
    pivot = np.argmax(candidates, axis=-1)
    largest = np.take_along_axis(candidates, pivot[..., None], -1)[..., 0]
    s = 2.0 * np.sqrt(np.maximum(largest, 1e-300))
    d21 = m[..., 2, 1] - m[..., 1, 2]
    d02 = m[..., 0, 2] - m[..., 2, 0]
    d10 = m[..., 1, 0] - m[..., 0, 1]
    s01 = m[..., 0, 1] + m[..., 1, 0]
    s02 = m[..., 0, 2] + m[..., 2, 0]
    s12 = m[..., 1, 2] + m[..., 2, 1]
    by_pivot = np.stack(
        (
            np.stack((s / 4, d21 / s, d02 / s, d10 / s), -1),
            np.stack((d21 / s, s / 4, s01 / s, s02 / s), -1),
            np.stack((d02 / s, s01 / s, s / 4, s12 / s), -1),
            np.stack((d10 / s, s02 / s, s12 / s, s / 4), -1),
        ),
        axis=-2,
    )
    q = np.take_along_axis(by_pivot, pivot[..., None, None], -2)[..., 0, :]
    q = np.where(q[..., :1] < 0.0, -q, q)
    return normalize(q)


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == 0:
        rows = ((one, zero, zero), (zero, c, -s), (zero, s, c))
    elif axis == 1:
        rows = ((c, zero, s), (zero, one, zero), (-s, zero, c))
    else:
        rows = ((c, -s, zero), (s, c, zero), (zero, zero, one))
    return np.stack([np.stack(r, -1) for r in rows], -2)


def euler_zxy_to_matrix(angles_rad: np.ndarray) -> np.ndarray:
    """``Rz(a) Rx(b) Ry(c)`` for angles (..., 3) = (a, b, c) in radians."""
    a = np.asarray(angles_rad, dtype=float)
    return (
        _axis_rotation(2, a[..., 0]) @ _axis_rotation(0, a[..., 1]) @ _axis_rotation(1, a[..., 2])
    )


def matrix_to_euler_zxy(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_zxy_to_matrix`, with the X angle in [-pi/2, pi/2].

    For ``R = Rz(a) Rx(b) Ry(c)``: ``R[2,1] = sin b``, ``R[0,1] = -sin a cos b``,
    ``R[1,1] = cos a cos b``, ``R[2,0] = -cos b sin c``, ``R[2,2] = cos b cos c``.
    """
    m = np.asarray(m, dtype=float)
    b = np.arcsin(np.clip(m[..., 2, 1], -1.0, 1.0))
    a = np.arctan2(-m[..., 0, 1], m[..., 1, 1])
    c = np.arctan2(-m[..., 2, 0], m[..., 2, 2])
    return np.stack((a, b, c), axis=-1)


def wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Angles mapped to [-pi, pi)."""
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi
