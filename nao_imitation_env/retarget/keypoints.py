"""The human body points and aligned segment frames that scaling and joint mapping work on.

From one :class:`~nao_imitation_env.human.frame.HumanFrame` and the subject's
:class:`~nao_imitation_env.retarget.calibration.HumanCalibration`:

- joint centres are MVN segment origins (hip = UpperLeg origin, knee = LowerLeg, ankle = Foot,
  shoulder = UpperArm, elbow = ForeArm, wrist = Hand, head = Head origin, i.e. the C1 joint);
- ``hip_centre`` / ``shoulder_centre`` are the midpoints of the two hips / shoulders;
- ``hand`` is the hand point (palm centre) of the calibration, carried by the Hand segment;
- ``sole`` is the point of the sole under the ankle: ``ankle - h_ankle z_F`` with ``z_F`` the
  z axis of the aligned foot frame and ``h_ankle`` the calibrated ankle height (so ``sole`` lies on
  the floor while the foot is flat);
- ``sole_height_m`` is the height above the calibrated floor of each foot's lowest sole point;
- ``aligned`` (23, 3, 3) are the aligned frames ``F_s = R_s A_s`` (``B0`` in the N-pose).

All positions are world (MVN) frame, metres; per-side arrays are (2, 3), left first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.retarget.body import HEAD, LIMBS
from nao_imitation_env.retarget.calibration import HumanCalibration


@dataclass(frozen=True, eq=False)
class HumanKeypoints:
    """Human body points of one frame, world frame, metres (see the module docstring)."""

    hip: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    sole: np.ndarray
    ball: np.ndarray
    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    hand: np.ndarray
    hip_centre: np.ndarray
    shoulder_centre: np.ndarray
    head: np.ndarray
    sole_height_m: np.ndarray
    rotations: np.ndarray
    aligned: np.ndarray

    def expressed_in(self, rotation: np.ndarray, origin_m: np.ndarray) -> HumanKeypoints:
        """The same keypoints in a frame with ``rotation`` (3, 3) and ``origin_m`` (3,) in the
        world: ``p' = R^T (p - o)``, ``R_s' = R^T R_s``. Heights stay as they are."""
        r = np.asarray(rotation, dtype=float)
        o = np.asarray(origin_m, dtype=float)
        # The (2, 3) fields in one product: each row of a matrix product is computed alike
        # whatever the number of rows (the (3,) points, vector products, are done one by one).
        pairs = (np.concatenate([getattr(self, name) for name in _PAIR_FIELDS]) - o) @ r
        moved = {name: pairs[2 * i : 2 * i + 2] for i, name in enumerate(_PAIR_FIELDS)}
        for name in _SINGLE_FIELDS:
            moved[name] = (getattr(self, name) - o) @ r
        return HumanKeypoints(
            **moved,
            sole_height_m=self.sole_height_m,
            rotations=np.einsum("ji,sjk->sik", r, self.rotations),
            aligned=np.einsum("ji,sjk->sik", r, self.aligned),
        )


_PAIR_FIELDS = ("hip", "knee", "ankle", "sole", "ball", "shoulder", "elbow", "wrist", "hand")
_SINGLE_FIELDS = ("hip_centre", "shoulder_centre", "head")


# Entry (row-major) r of a unit quaternion's rotation matrix is 2 (q_a + sign q_b) off the diagonal
# and 1 - 2 (q_a + q_b) on it, with q_a, q_b products of two components (flat indices 4 i + j of
# q q^T, components w, x, y, z = 0, 1, 2, 3): rotations.to_matrix's formulas, term by term.
_QUAT_TERMS = (
    (2 * 4 + 2, 3 * 4 + 3, 1.0), (1 * 4 + 2, 0 * 4 + 3, -1.0), (1 * 4 + 3, 0 * 4 + 2, 1.0),
    (1 * 4 + 2, 0 * 4 + 3, 1.0), (1 * 4 + 1, 3 * 4 + 3, 1.0), (2 * 4 + 3, 0 * 4 + 1, -1.0),
    (1 * 4 + 3, 0 * 4 + 2, -1.0), (2 * 4 + 3, 0 * 4 + 1, 1.0), (1 * 4 + 1, 2 * 4 + 2, 1.0),
)  # fmt: skip
_QUAT_A, _QUAT_B, _QUAT_SIGN = (np.array(column) for column in zip(*_QUAT_TERMS, strict=True))


def rotation_matrices(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3), C-contiguous, of quaternions (..., 4) (w, x, y, z).

    The same values as :func:`nao_imitation_env.human.rotations.to_matrix`, bit for bit (the same
    normalisation, products and sums, term by term), in a few array operations instead of its
    thirty-odd: this runs once per retargeted frame.
    """
    q = np.asarray(q_wxyz, dtype=float)
    # rotations.normalize's arithmetic (linalg.norm's: the root of the summed squares), without
    # the wrappers of both.
    q = q / np.sqrt(np.add.reduce(q * q, axis=-1, keepdims=True))
    lead = q.shape[:-1]
    products = (q[..., :, None] * q[..., None, :]).reshape(lead + (16,))
    m = np.empty(lead + (9,))
    np.add(products.take(_QUAT_A, axis=-1), _QUAT_SIGN * products.take(_QUAT_B, axis=-1), out=m)
    m *= 2.0
    diagonal = m[..., ::4]  # flat entries 0, 4, 8
    np.subtract(1.0, diagonal, out=diagonal)
    return m.reshape(lead + (3, 3))


#: (left, right) MVN segment indices of each per-side body point.
_SIDE = {
    attr: np.array([getattr(m, attr) for m in LIMBS])
    for attr in ("thigh", "shank", "foot", "toe", "upper_arm", "forearm", "hand")
}


def human_keypoints(frame: HumanFrame, calib: HumanCalibration) -> HumanKeypoints:
    """Body points and aligned frames of ``frame`` (assumed finite)."""
    pos = frame.positions_world_m
    rots = rotation_matrices(frame.orientations_wxyz)
    aligned = rots @ calib.alignment
    ankle = pos[_SIDE["foot"]]
    sole = ankle - np.asarray(calib.ankle_height_m)[:, None] * aligned[_SIDE["foot"], :, 2]
    # Both hands in one stacked product: each matrix of the stack is its own BLAS product.
    wrist = pos[_SIDE["hand"]]
    hand = wrist + np.matmul(rots[_SIDE["hand"]], calib.hand_point_segment_m[:, :, None])[..., 0]
    # Each foot's lowest sole point, both feet at once (the same per-point arithmetic).
    seg, offsets, starts = calib.sole_points_both_feet
    z = pos[seg, 2] + np.einsum("kj,kj->k", rots[seg, 2, :], offsets)
    sole_height = np.minimum.reduceat(z, starts) - calib.floor_z_world_m
    hip = pos[_SIDE["thigh"]]
    shoulder = pos[_SIDE["upper_arm"]]
    return HumanKeypoints(
        hip=hip,
        knee=pos[_SIDE["shank"]],
        ankle=ankle,
        sole=sole,
        ball=pos[_SIDE["toe"]],
        shoulder=shoulder,
        elbow=pos[_SIDE["forearm"]],
        wrist=wrist,
        hand=hand,
        # The mean of two rows, as ``mean(axis=0)`` computes it, without its call overhead.
        hip_centre=(hip[0] + hip[1]) / 2.0,
        shoulder_centre=(shoulder[0] + shoulder[1]) / 2.0,
        head=pos[HEAD].copy(),
        sole_height_m=sole_height,
        rotations=rots,
        aligned=aligned,
    )
