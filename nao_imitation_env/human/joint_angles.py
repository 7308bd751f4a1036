"""MVN joint angles from segment orientations, and back.

MVN (2018 and later, MVNX v4) segment frames are all aligned with the world in the ``identity``
pose, a T-pose (arms horizontal, palms down): x forward, y left, z up. Joint angles are not
Euler angles of those frames directly. MVN first turns each segment frame into its ISB frame,
``R'_s = R_s C_s`` (``C_s`` is identity except for the arms, see :data:`ISB_OFFSETS_WXYZ`; in a
v4 file it is ``tpose^T tpose-isb``), then takes the relative rotation in ISB axes
(x forward, y up, z right; ``P`` maps them to MVN axes)::

    M = P^T (R'_parent^T R'_child) P = Rz(Z) Rx(X) Ry(Y)        (intrinsic Z, X, Y)
    jointAngle = S * (X, Y, Z)                                  (S: per-joint signs)

so the three numbers are (abduction/adduction or lateral bending, internal/external rotation,
flexion/extension) with clinical signs: flexion positive for trunk, hips, knees, shoulders and
elbows, abduction positive on both sides. Reverse-engineered from the four v4 recordings in
``../shared/mocap``: the rule reproduces every ``jointAngle`` value of every frame to within
0.003 degrees (``tests/test_joint_angles.py``). MVNX v3 (MVN 4.x) writes the arm segments
directly in their ISB frames; :func:`~nao_imitation_env.human.mvnx.read_mvnx` converts them.
"""

from __future__ import annotations

import numpy as np

from nao_imitation_env.human import rotations
from nao_imitation_env.human.segments import JOINTS, NUM_SEGMENTS, segment_index

_H = float(np.sqrt(0.5))

#: C_s: segment frame -> ISB frame, (23, 4) w, x, y, z. Upper arms turn 90 degrees about x;
#: forearms and hands additionally 90 degrees about their long axis.
ISB_OFFSETS_WXYZ = np.tile([1.0, 0.0, 0.0, 0.0], (NUM_SEGMENTS, 1))
ISB_OFFSETS_WXYZ[segment_index("RightUpperArm")] = (_H, -_H, 0.0, 0.0)
ISB_OFFSETS_WXYZ[segment_index("RightForeArm")] = (0.5, -0.5, 0.5, 0.5)
ISB_OFFSETS_WXYZ[segment_index("RightHand")] = (0.5, -0.5, 0.5, 0.5)
ISB_OFFSETS_WXYZ[segment_index("LeftUpperArm")] = (_H, _H, 0.0, 0.0)
ISB_OFFSETS_WXYZ[segment_index("LeftForeArm")] = (0.5, 0.5, 0.5, -0.5)
ISB_OFFSETS_WXYZ[segment_index("LeftHand")] = (0.5, 0.5, 0.5, -0.5)
ISB_OFFSETS_WXYZ.setflags(write=False)

#: Columns of P: the ISB axes (forward, up, right) in MVN coordinates.
_P = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _signs(name: str) -> tuple[float, float, float]:
    if name.startswith("jRight"):
        signs = [-1.0, 1.0, 1.0]
    elif name.startswith("jLeft"):
        signs = [1.0, -1.0, 1.0]
    else:  # spine, neck, head
        signs = [1.0, 1.0, -1.0]
    if name.endswith(("Knee", "BallFoot")):
        signs[2] = -1.0
    return signs[0], signs[1], signs[2]


#: S: (22, 3) sign of each stored component relative to (X, Y, Z) of the ISB Euler angles.
JOINT_ANGLE_SIGNS = np.array([_signs(name) for name, _, _ in JOINTS])
JOINT_ANGLE_SIGNS.setflags(write=False)

_PARENTS = np.array([parent for _, parent, _ in JOINTS])
_CHILDREN = np.array([child for _, _, child in JOINTS])
_C = rotations.to_matrix(ISB_OFFSETS_WXYZ)


def joint_angles_from_orientations(orientations_wxyz: np.ndarray) -> np.ndarray:
    """MVN joint angles (..., 22, 3), radians, of segment orientations (..., 23, 4)."""
    isb = rotations.to_matrix(orientations_wxyz) @ _C
    relative = np.swapaxes(isb[..., _PARENTS, :, :], -1, -2) @ isb[..., _CHILDREN, :, :]
    zxy = rotations.matrix_to_euler_zxy(_P.T @ relative @ _P)
    xyz = np.stack((zxy[..., 1], zxy[..., 2], zxy[..., 0]), axis=-1)
    return xyz * JOINT_ANGLE_SIGNS


def child_rotation(parent_rotation: np.ndarray, joint: int, angles_rad: np.ndarray) -> np.ndarray:
    """World rotation matrix (..., 3, 3) of joint ``joint``'s child segment.

    Inverse of :func:`joint_angles_from_orientations` for one joint: given the parent segment's
    rotation matrix (..., 3, 3) and the MVN joint angles (..., 3) in radians,
    ``R_child = R_parent C_parent P Rz(Z) Rx(X) Ry(Y) P^T C_child^T``.
    """
    _, parent, child = JOINTS[joint]
    x, y, z = np.moveaxis(np.asarray(angles_rad, dtype=float) * JOINT_ANGLE_SIGNS[joint], -1, 0)
    m = rotations.euler_zxy_to_matrix(np.stack((z, x, y), axis=-1))
    return parent_rotation @ _C[parent] @ _P @ m @ _P.T @ _C[child].T
