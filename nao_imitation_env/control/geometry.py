"""Floor-plane and rotation helpers of the controller (pinocchio ``SE3`` placements).

The controller's world is a floor frame (z up). A placement's *planar pose* is
``(x_m, y_m, yaw_rad)`` with ``yaw = atan2(R[1, 0], R[0, 0])`` (see
:mod:`nao_imitation_env.balance.planar`); putting it *flat* keeps x, y and yaw and sets
z = roll = pitch = 0.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from nao_imitation_env.balance.planar import yaw_from_rotation


def planar_pose(placement: pin.SE3) -> np.ndarray:
    """(3,) ``(x_m, y_m, yaw_rad)`` of an SE3 placement on the floor plane."""
    t = placement.translation
    return np.array([t[0], t[1], yaw_from_rotation(placement.rotation)])


def flat_on_floor(placement: pin.SE3) -> pin.SE3:
    """The placement put flat on the floor: z = 0, roll = pitch = 0, same x, y and yaw."""
    x, y, yaw = planar_pose(placement)
    return pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, yaw), np.array([x, y, 0.0]))


def slerp_rotation(r0: np.ndarray, r1: np.ndarray, alpha: float) -> np.ndarray:
    """(3, 3) rotation a fraction ``alpha`` of the way from ``r0`` to ``r1`` along the geodesic:
    ``r0 exp(alpha log(r0^T r1))``."""
    return r0 @ pin.exp3(alpha * pin.log3(r0.T @ r1))


def tilt_rad(quat_wxyz: np.ndarray) -> float:
    """Angle between a body's z axis and the world's vertical, rad.

    For a unit quaternion ``(w, x, y, z)``, ``(R e_z) . e_z = 1 - 2 (x^2 + y^2)``; a
    non-normalised one is divided by its squared norm.
    """
    w, x, y, z = (float(v) for v in quat_wxyz)
    zz = 1.0 - 2.0 * (x * x + y * y)  # (R e_z) . e_z
    norm = w * w + x * x + y * y + z * z
    return math.acos(max(-1.0, min(1.0, zz / norm if norm > 0 else 1.0)))
