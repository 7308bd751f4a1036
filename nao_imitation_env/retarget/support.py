"""Support frames of the human and the robot, and the robot's feet in them.

Planar poses are ``(x_m, y_m, yaw_rad)`` as in :mod:`nao_imitation_env.balance.planar`. A foot's
planar pose is its ankle's floor-plane position with the heading of its aligned frame (so both
feet head like the body in the calibration N-pose). The support frame
(:func:`~nao_imitation_env.balance.planar.support_frame_pose`) is the stance foot's pose in single
support and, in double support, the ankles' midpoint with the feet's mean heading; its origin lies
on the floor (z = the calibrated floor height of the stance foot, or the mean of both) and its z
axis is vertical.

The robot's support frame is defined the same way on the robot's soles. The retargeter places
the robot's soles, in that frame, at ``(0, +-a, 0)`` in double support (``a`` = half the ankle
separation the robot stands with) and the stance sole at the origin in single support, with the
other foot's nominal place at ``(0, -+2a, 0)``.
"""

from __future__ import annotations

import functools

import numpy as np

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.planar import support_frame_pose
from nao_imitation_env.retarget.body import LIMBS
from nao_imitation_env.retarget.calibration import HumanCalibration
from nao_imitation_env.retarget.geometry import rot_z, yaw_of
from nao_imitation_env.retarget.keypoints import HumanKeypoints


def foot_poses(kp: HumanKeypoints) -> tuple[np.ndarray, np.ndarray]:
    """Planar poses (3,) of the left and right foot (ankle xy, aligned-frame heading), world."""
    (lx, ly, _), (rx, ry, _) = kp.ankle.tolist()
    return (
        np.array([lx, ly, yaw_of(kp.aligned[LIMBS[0].foot])]),
        np.array([rx, ry, yaw_of(kp.aligned[LIMBS[1].foot])]),
    )


def human_support_frame(
    phase: SupportPhase, kp: HumanKeypoints, calib: HumanCalibration
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The human's support frame in the world: planar pose (3,), rotation (3, 3), origin (3,)."""
    left, right = foot_poses(kp)
    pose = support_frame_pose(phase, left, right)
    if phase == SupportPhase.LEFT:
        floor = calib.floor_z_world_m[0]
    elif phase == SupportPhase.RIGHT:
        floor = calib.floor_z_world_m[1]
    else:
        floor = calib.floor_height_world_m
    x, y, yaw = pose.tolist()
    return pose, rot_z(yaw), np.array([x, y, floor])


def robot_soles(phase: SupportPhase, half_separation_m: float) -> np.ndarray:
    """(2, 3) nominal robot sole points (left, right) in the robot's support frame (read-only:
    one array per phase and separation)."""
    return _robot_soles(SupportPhase(phase), float(half_separation_m))


@functools.lru_cache(maxsize=16)
def _robot_soles(phase: SupportPhase, a: float) -> np.ndarray:
    soles = _nominal_soles(phase, a)
    soles.setflags(write=False)
    return soles


def _nominal_soles(phase: SupportPhase, a: float) -> np.ndarray:
    if phase == SupportPhase.LEFT:
        return np.array([[0.0, 0.0, 0.0], [0.0, -2.0 * a, 0.0]])
    if phase == SupportPhase.RIGHT:
        return np.array([[0.0, 2.0 * a, 0.0], [0.0, 0.0, 0.0]])
    return np.array([[0.0, a, 0.0], [0.0, -a, 0.0]])
