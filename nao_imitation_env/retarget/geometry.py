"""Small rotation-matrix helpers used by the retargeting modules (single frames, no batching).

Conventions: rotation matrices ``R`` map child coordinates into parent coordinates
(``v_parent = R v_child``); ``R_x(a)``, ``R_y(a)``, ``R_z(a)`` are right-handed rotations by ``a``
radians about the unit axes; ``R_u(a)`` (Rodrigues) about a unit axis ``u``:
``R_u(a) = cos a I + sin a [u]x + (1 - cos a) u u^T``.
"""

from __future__ import annotations

import math

import numpy as np

#: World / support-frame vertical.
UP = np.array([0.0, 0.0, 1.0])


# The rotations are built from a flat list (a third cheaper than nested lists; they are made
# tens of times per retargeted frame).
def rot_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c]).reshape(3, 3)


def rot_y(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c]).reshape(3, 3)


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]).reshape(3, 3)


_EYE = np.eye(3)
_EYE.setflags(write=False)


class AxisRotation:
    """``R_u(angle)`` about one fixed axis ``u`` (normalised here), for many angles: the
    angle-free Rodrigues terms ``[u]x`` and ``u u^T`` are computed once."""

    def __init__(self, axis: np.ndarray) -> None:
        u = np.asarray(axis, dtype=float)
        u = u / np.linalg.norm(u)
        self.cross = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
        self.outer = np.outer(u, u)

    def __call__(self, angle_rad: float) -> np.ndarray:
        c, s = math.cos(angle_rad), math.sin(angle_rad)
        return c * _EYE + s * self.cross + (1.0 - c) * self.outer


def rot_axis(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """``R_u(angle)`` about the unit vector ``axis`` (Rodrigues' formula)."""
    return AxisRotation(axis)(angle_rad)


def unit(v: np.ndarray) -> np.ndarray:
    """``v / |v|``; a zero vector stays zero (callers reject degenerate input before)."""
    v = np.asarray(v, dtype=float)
    n = math.sqrt(float(v @ v))
    return v / n if n > 0.0 else v


def best_angle_about_axis(m: np.ndarray, axis: np.ndarray) -> float:
    """The angle ``a`` minimising ``||R_u(a) - M||_F``: the part of ``M`` that turns about ``u``.

    ``trace(R_u(a)^T M) = cos a (tr M - u^T M u) + sin a u . w + u^T M u`` with
    ``w = (M21 - M12, M02 - M20, M10 - M01)``, so ``a = atan2(u . w, tr M - u^T M u)``. For
    ``M = R_u(a0)`` it returns ``a0``; for ``M = R_u(a0) S`` with ``S`` a small swing it returns a
    twist angle close to ``a0`` (no singularity when ``M`` swings the axis away).
    """
    return best_angle_about_unit_axis(np.asarray(m), unit(axis))


def best_angle_about_unit_axis(m: np.ndarray, u: np.ndarray) -> float:
    """:func:`best_angle_about_axis` for an array ``m`` (3, 3) and an axis ``u`` already of unit
    length (skips normalising it)."""
    w = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    return math.atan2(float(u @ w), float(m.trace() - u @ m @ u))


_X = np.array([1.0, 0.0, 0.0])


def best_angle_about_x(m: np.ndarray) -> float:
    """:func:`best_angle_about_unit_axis` about ``x = (1, 0, 0)``, from plain floats:
    ``atan2(M21 - M12, tr M - M00)``. The same number: the products with ``x`` only pick
    entries, and the trace adds the diagonal in order; where a picked entry is zero (the sign
    of a zero sum could differ) the general function answers."""
    (m00, _, _), (_, m11, m12), (_, m21, m22) = m.tolist()
    w_x = m21 - m12
    if w_x == 0.0 or m00 == 0.0:
        return best_angle_about_unit_axis(m, _X)
    return math.atan2(w_x, ((m00 + m11) + m22) - m00)


def heading_rotation(forward: np.ndarray) -> np.ndarray:
    """The rotation about the vertical whose x axis is ``forward`` projected on the floor plane."""
    return rot_z(math.atan2(float(forward[1]), float(forward[0])))


def yaw_of(r: np.ndarray) -> float:
    """Heading of a rotation matrix: the angle of its x axis projected on the floor plane.

    Well defined unless the x axis is vertical; then the y axis is used (``atan2(-y_x, y_y)``).
    """
    (r00, r01, _), (r10, r11, _), _ = np.asarray(r).tolist()
    if math.hypot(r00, r10) > 1e-6:
        return math.atan2(r10, r00)
    return math.atan2(-r01, r11)


def rpy_from_matrix(r: np.ndarray) -> np.ndarray:
    """``(roll, pitch, yaw)`` with ``R = R_z(yaw) R_y(pitch) R_x(roll)``, pitch in [-pi/2, pi/2]."""
    (r00, _, _), (r10, _, _), (r20, r21, r22) = np.asarray(r, dtype=float).tolist()
    pitch = math.asin(max(-1.0, min(1.0, -r20)))
    roll = math.atan2(r21, r22)
    yaw = math.atan2(r10, r00)
    return np.array([roll, pitch, yaw])


def matrix_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """``R_z(yaw) R_y(pitch) R_x(roll)`` for ``rpy = (roll, pitch, yaw)``."""
    roll, pitch, yaw = (float(a) for a in rpy)
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    # rot_z, rot_y and rot_x in one array: each is a C-contiguous (3, 3), multiplied as alone.
    z, y, x = np.array(
        [cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0, cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp,
         1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr]
    ).reshape(3, 3, 3)  # fmt: skip
    return z @ y @ x


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad) between two non-zero vectors."""
    c = float(unit(a) @ unit(b))
    return math.acos(max(-1.0, min(1.0, c)))


def rotation_angle(r: np.ndarray) -> float:
    """Angle (rad) of the rotation ``R`` (0 to pi)."""
    return math.acos(max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0)))


def wrap_angle(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def wrap_angle_array(angle_rad: np.ndarray) -> np.ndarray:
    """Angles (any shape) wrapped to [-pi, pi)."""
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def smoothstep(x: float, x0: float, x1: float) -> float:
    """0 below ``x0``, 1 above ``x1``, ``3t^2 - 2t^3`` in between (C1-continuous blend weight)."""
    t = min(1.0, max(0.0, (x - x0) / (x1 - x0)))
    return t * t * (3.0 - 2.0 * t)


def average_rotation(rs: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to the mean of rotation matrices (k, 3, 3), by SVD."""
    u, _, vt = np.linalg.svd(np.mean(np.asarray(rs, dtype=float), axis=0))
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt
