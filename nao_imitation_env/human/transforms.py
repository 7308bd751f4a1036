"""Copies of a take as if recorded elsewhere: turned and moved, mirrored left to right, or by
a performer of another size.

For held-out evaluation (the same gestures, another heading or the other side) and for the
symmetry and invariance tests: the pipeline must give the same, or the mirrored, robot motion.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from nao_imitation_env.human import rotations
from nao_imitation_env.human.segments import JOINT_NAMES, SEGMENT_NAMES
from nao_imitation_env.human.take import Take

_VECTOR_FIELDS = ("velocities", "accelerations", "com_velocity", "com_acceleration")
_AXIAL_FIELDS = ("angular_velocities", "angular_accelerations")  # pseudo-vectors


def _map_optional(take: Take, names, fn) -> dict:
    return {n: None if getattr(take, n) is None else fn(getattr(take, n)) for n in names}


def turned(take: Take, yaw_rad: float, shift_m: np.ndarray) -> Take:
    """``take`` rotated by ``yaw_rad`` about the world z axis, then moved by ``shift_m``."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    q_yaw = np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])

    def orient(q: np.ndarray) -> np.ndarray:
        return rotations.multiply(np.broadcast_to(q_yaw, q.shape), q)

    calibration = {
        name: dataclasses.replace(
            pose, positions=pose.positions @ rot.T + shift_m, orientations=orient(pose.orientations)
        )
        for name, pose in take.calibration.items()
    }
    return dataclasses.replace(
        take,
        positions=take.positions @ rot.T + shift_m,
        orientations=orient(take.orientations),
        com=None if take.com is None else take.com @ rot.T + shift_m,
        calibration=calibration,
        **_map_optional(take, _VECTOR_FIELDS + _AXIAL_FIELDS, lambda a: a @ rot.T),
    )


def _other_side(name: str) -> str:
    return name.replace("Left", "#").replace("Right", "Left").replace("#", "Right")


def mirrored(take: Take) -> Take:
    """``take`` reflected through the world x-z plane (y -> -y), left and right swapped.

    A rotation R becomes S R S with S = diag(1, -1, 1): quaternion (w, -x, y, -z); ZXY Euler
    joint angles (z, x, y) become (-z, -x, y); positions and vectors flip y, pseudo-vectors
    (angular rates) flip x and z.
    """
    seg = np.array([SEGMENT_NAMES.index(_other_side(n)) for n in SEGMENT_NAMES])
    joint = np.array([JOINT_NAMES.index(_other_side(n)) for n in JOINT_NAMES])
    flip_y, flip_xz = np.array([1.0, -1.0, 1.0]), np.array([-1.0, 1.0, -1.0])
    flip_q = np.array([1.0, -1.0, 1.0, -1.0])

    def per_segment(sign):
        return lambda a: a[:, seg] * sign

    calibration = {
        name: dataclasses.replace(
            pose,
            positions=pose.positions[seg] * flip_y,
            orientations=pose.orientations[seg] * flip_q,
        )
        for name, pose in take.calibration.items()
    }
    return dataclasses.replace(
        take,
        positions=take.positions[:, seg] * flip_y,
        orientations=take.orientations[:, seg] * flip_q,
        joint_angles=None
        if take.joint_angles is None
        else take.joint_angles[:, joint] * np.array([-1.0, -1.0, 1.0]),
        joint_angles_xzy=None,
        com=None if take.com is None else take.com * flip_y,
        foot_contacts=None if take.foot_contacts is None else take.foot_contacts[:, [2, 3, 0, 1]],
        calibration=calibration,
        **_map_optional(take, ("velocities", "accelerations"), per_segment(flip_y)),
        **_map_optional(take, _AXIAL_FIELDS, per_segment(flip_xz)),
        **_map_optional(take, ("com_velocity", "com_acceleration"), lambda a: a * flip_y),
    )


def resized(take: Take, factor: float) -> Take:
    """``take`` as performed by a person ``factor`` times as large, moving alike.

    Every length is scaled about the world origin: positions, the CoM, the calibration poses'
    positions and the segment points by ``factor``, and so are linear velocities and
    accelerations (the same motion in the same time). Orientations, joint angles, angular rates
    and foot contacts are unchanged.
    """
    if not (math.isfinite(factor) and factor > 0.0):
        raise ValueError(f"resized: factor must be a finite number > 0, got {factor}")
    calibration = {
        name: dataclasses.replace(pose, positions=pose.positions * factor)
        for name, pose in take.calibration.items()
    }
    points = {
        segment: {label: np.asarray(offset) * factor for label, offset in labels.items()}
        for segment, labels in take.points.items()
    }
    lengths = ("com", *_VECTOR_FIELDS)
    return dataclasses.replace(
        take,
        positions=take.positions * factor,
        calibration=calibration,
        points=points,
        **_map_optional(take, lengths, lambda a: a * factor),
    )


def repeated(take: Take, count: int) -> Take:
    """``take`` played ``count`` times in a row, as one longer session.

    Each copy follows the last one frame period after its last frame (the frame period is
    ``1 / frame_rate``); every per-frame array is repeated and the frame indices count on.
    A take that ends in the pose it starts in (most do: the N-pose) repeats smoothly.
    """
    if count < 1:
        raise ValueError(f"repeated: count must be at least 1, got {count}")
    span_s = float(take.times[-1] - take.times[0]) + 1.0 / take.frame_rate
    per_frame = {
        f.name: np.concatenate([getattr(take, f.name)] * count)
        for f in dataclasses.fields(take)
        if isinstance(getattr(take, f.name), np.ndarray)
        and getattr(take, f.name).shape[:1] == (take.num_frames,)
    }
    per_frame["times"] = np.concatenate([take.times + k * span_s for k in range(count)])
    per_frame["frame_indices"] = np.arange(take.num_frames * count)
    return dataclasses.replace(take, **per_frame)


def excerpt(take: Take, start_s: float) -> Take:
    """The frames of ``take`` from take time ``start_s`` on, times and frame indices unchanged.

    A recording that starts mid-motion (a person already squatting, a foot already up), for
    testing calibration and control on starts other than the N-pose.
    """
    i = int(np.searchsorted(take.times, start_s, side="left"))
    if i >= take.num_frames:
        raise ValueError(
            f"excerpt: start {start_s:.3f} s is after the take's last frame "
            f"({take.times[-1]:.3f} s)"
        )
    per_frame = {
        f.name: getattr(take, f.name)[i:]
        for f in dataclasses.fields(take)
        if isinstance(getattr(take, f.name), np.ndarray)
    }
    return dataclasses.replace(take, **per_frame)
