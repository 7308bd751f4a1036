"""Human centre of mass from segment positions, for frames that carry no MVN CoM.

``c = sum_i m_i c_i`` with the segment mass fractions ``m_i`` (summing to 1) and segment CoM
positions ``c_i = p_proximal + f_i (p_distal - p_proximal)`` of de Leva (1996, "Adjustments to
Zatsiorsky-Seluyanov's segment inertia parameters", J. Biomech. 29(9), male values): head and neck
6.94 %, trunk 43.46 % (lower 11.17, middle 16.33, upper 15.96), upper arm 2.71 % (f = 0.577),
forearm 1.62 % (0.457), hand 0.61 %, thigh 14.16 % (0.410), shank 4.33 % (0.446), foot 1.37 %.
MVN's spine segments stand in for de Leva's trunk parts: lower trunk between the Pelvis and L5
origins, middle trunk L5 to T12, upper trunk T8 to Neck. The hand's CoM is put at the hand point
(palm centre), the foot's halfway from the ankle to the ball joint, the head's along the head's
aligned z axis, ``head_com_offset_m`` above the head joint. Accurate to about 2 cm: the balance
retargeting uses only the CoM's offset between the feet.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.segments import segment_index
from nao_imitation_env.retarget.calibration import HumanCalibration

if TYPE_CHECKING:
    from nao_imitation_env.retarget.keypoints import HumanKeypoints

_PELVIS, _L5, _T12, _T8, _NECK = (segment_index(n) for n in ("Pelvis", "L5", "T12", "T8", "Neck"))

#: (mass fraction, proximal body point, distal body point, fraction from proximal), with body points
#: named as in :func:`segment_com_world`.
_SEGMENTS: tuple[tuple[float, str, str, float], ...] = (
    (0.1117, "pelvis", "l5", 0.5),
    (0.1633, "l5", "t12", 0.5),
    (0.1596, "t8", "neck", 0.5),
    (0.0694, "head_com", "head_com", 0.0),
    *(
        item
        for s in ("l", "r")
        for item in (
            (0.0271, f"shoulder_{s}", f"elbow_{s}", 0.5772),
            (0.0162, f"elbow_{s}", f"wrist_{s}", 0.4574),
            (0.0061, f"hand_{s}", f"hand_{s}", 0.0),
            (0.1416, f"hip_{s}", f"knee_{s}", 0.4095),
            (0.0433, f"knee_{s}", f"ankle_{s}", 0.4459),
            (0.0137, f"ankle_{s}", f"ball_{s}", 0.5),
        )
    ),
)

#: The fractions sum to 1 (checked at import: a typo here would bias every CoM).
assert abs(sum(m for m, *_ in _SEGMENTS) - 1.0) < 1e-9


def segment_com_world(
    frame: HumanFrame, calib: HumanCalibration, keypoints: HumanKeypoints | None = None
) -> np.ndarray:
    """(3,) CoM of the human in ``frame``, world frame, metres (frame assumed finite).

    ``keypoints``: ``human_keypoints(frame, calib)`` if the caller has them already (world frame).
    """
    from nao_imitation_env.retarget.keypoints import human_keypoints

    kp = human_keypoints(frame, calib) if keypoints is None else keypoints
    pos = frame.positions_world_m
    head_z = kp.aligned[segment_index("Head")][:, 2]
    points = {
        "pelvis": pos[_PELVIS],
        "l5": pos[_L5],
        "t12": pos[_T12],
        "t8": pos[_T8],
        "neck": pos[_NECK],
        "head_com": kp.head + calib.head_com_offset_m * head_z,
    }
    for k, s in enumerate(("l", "r")):
        for name in ("shoulder", "elbow", "wrist", "hand", "hip", "knee", "ankle", "ball"):
            points[f"{name}_{s}"] = getattr(kp, name)[k]
    com = np.zeros(3)
    for mass, a, b, f in _SEGMENTS:
        com += mass * (points[a] + f * (points[b] - points[a]))
    return com
