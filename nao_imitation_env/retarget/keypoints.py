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

from nao_imitation_env.human import rotations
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
        moved = {name: (getattr(self, name) - o) @ r for name in _POINT_FIELDS}
        return HumanKeypoints(
            **moved,
            sole_height_m=self.sole_height_m,
            rotations=np.einsum("ji,sjk->sik", r, self.rotations),
            aligned=np.einsum("ji,sjk->sik", r, self.aligned),
        )


_POINT_FIELDS = (
    "hip", "knee", "ankle", "sole", "ball", "shoulder", "elbow", "wrist", "hand",
    "hip_centre", "shoulder_centre", "head",
)  # fmt: skip


def human_keypoints(frame: HumanFrame, calib: HumanCalibration) -> HumanKeypoints:
    """Body points and aligned frames of ``frame`` (assumed finite)."""
    pos = frame.positions_world_m
    rots = rotations.to_matrix(frame.orientations_wxyz)
    aligned = rots @ calib.alignment

    def side(attr: str) -> np.ndarray:
        return np.array([pos[getattr(m, attr)] for m in LIMBS])

    ankle = side("foot")
    sole = np.array(
        [ankle[k] - calib.ankle_height_m[k] * aligned[LIMBS[k].foot][:, 2] for k in range(2)]
    )
    hand = np.array(
        [pos[m.hand] + rots[m.hand] @ calib.hand_point_segment_m[k] for k, m in enumerate(LIMBS)]
    )
    sole_height = np.empty(2)
    for k in range(2):
        seg = calib.sole_point_segments[k]
        z = pos[seg, 2] + np.einsum("kj,kj->k", rots[seg, 2, :], calib.sole_point_offsets_m[k])
        sole_height[k] = float(np.min(z)) - calib.floor_z_world_m[k]
    hip = side("thigh")
    shoulder = side("upper_arm")
    return HumanKeypoints(
        hip=hip,
        knee=side("shank"),
        ankle=ankle,
        sole=sole,
        ball=side("toe"),
        shoulder=shoulder,
        elbow=side("forearm"),
        wrist=side("hand"),
        hand=hand,
        hip_centre=hip.mean(axis=0),
        shoulder_centre=shoulder.mean(axis=0),
        head=pos[HEAD].copy(),
        sole_height_m=sole_height,
        rotations=rots,
        aligned=aligned,
    )
