"""Planar (floor-plane) poses: ``(x_m, y_m, yaw_rad)`` arrays of shape (3,).

A pose ``T = (x, y, yaw)`` of frame B in frame A maps a point from B to A as
``p_A = R(yaw) p_B + (x, y)`` with ``R(yaw) = [[cos, -sin], [sin, cos]]``.
"""

from __future__ import annotations

import math

import numpy as np

from nao_imitation_env.balance.errors import BalanceInputError
from nao_imitation_env.balance.phase import SupportPhase


def as_pose(pose: np.ndarray, name: str = "pose") -> np.ndarray:
    """``pose`` as a float (3,) array ``(x_m, y_m, yaw_rad)``; raises if malformed or not finite."""
    arr = np.asarray(pose, dtype=float)
    if arr.shape != (3,):
        raise BalanceInputError(f"{name} must be (x_m, y_m, yaw_rad), shape (3,), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise BalanceInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def pose_tuple(pose: np.ndarray, name: str = "pose") -> tuple[float, float, float]:
    """:func:`as_pose` as three floats (cheaper for a single pose)."""
    if np.ndim(pose) != 1 or len(pose) != 3:
        raise BalanceInputError(
            f"{name} must be (x_m, y_m, yaw_rad), shape (3,), got {np.shape(pose)}"
        )
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
        raise BalanceInputError(f"{name} must be finite, got {[x, y, yaw]}")
    return x, y, yaw


def rotation(yaw_rad: float) -> np.ndarray:
    """2x2 rotation matrix ``R(yaw)``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def transform_points(pose: np.ndarray, points_m: np.ndarray) -> np.ndarray:
    """Points (..., 2) given in frame B, expressed in frame A, where ``pose`` is B in A."""
    pose = np.asarray(pose, dtype=float)
    return np.asarray(points_m, dtype=float) @ rotation(pose[2]).T + pose[:2]


def inverse(pose: np.ndarray) -> np.ndarray:
    """Pose of A in B, given the pose of B in A."""
    x, y, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([-(c * x + s * y), s * x - c * y, -yaw])


def compose(a_in_w: np.ndarray, b_in_a: np.ndarray) -> np.ndarray:
    """Pose of B in W from the pose of A in W and of B in A."""
    xy = transform_points(a_in_w, np.asarray(b_in_a, dtype=float)[:2])
    return np.array([xy[0], xy[1], wrap_angle(float(a_in_w[2]) + float(b_in_a[2]))])


def relative(frame_in_w: np.ndarray, pose_in_w: np.ndarray) -> np.ndarray:
    """``pose_in_w`` expressed in ``frame`` (both given in the same frame W)."""
    return compose(inverse(frame_in_w), pose_in_w)


def wrap_angle(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def yaw_from_rotation(rotation_matrix: np.ndarray) -> float:
    """Heading (rotation about world z) of a 3x3 rotation matrix: ``atan2(R[1,0], R[0,0])``."""
    r = np.asarray(rotation_matrix, dtype=float)
    return math.atan2(r[1, 0], r[0, 0])


def support_frame_pose(
    phase: SupportPhase, left_foot_pose: np.ndarray, right_foot_pose: np.ndarray
) -> np.ndarray:
    """The support frame: the stance foot's pose in single support; in double support the
    midpoint of the two ankles with the mean heading (the circular mean of the two yaws)."""
    left = as_pose(left_foot_pose, "left_foot_pose")
    right = as_pose(right_foot_pose, "right_foot_pose")
    if phase == SupportPhase.LEFT:
        return left.copy()
    if phase == SupportPhase.RIGHT:
        return right.copy()
    (lx, ly, lyaw), (rx, ry, ryaw) = left.tolist(), right.tolist()
    yaw = math.atan2(math.sin(lyaw) + math.sin(ryaw), math.cos(lyaw) + math.cos(ryaw))
    return np.array([(lx + rx) / 2.0, (ly + ry) / 2.0, yaw])
