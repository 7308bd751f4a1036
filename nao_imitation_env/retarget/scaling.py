"""Segment-wise scaling of the human body onto NAO's proportions (thesis eq. 6.6).

For a link ``l`` with antecedent (parent) point ``a``:

    P_l^robot = P_a^robot + l_l^robot (P_l^human - P_a^human) / ||P_l^human - P_a^human||

so every robot segment keeps the direction of its human segment and has NAO's length. The chain
runs from the support foot upward, as in the thesis (section 6.3), over this tree:

    stance sole --FootHeight--> ankle --Tibia--> knee --Thigh--> hip --HipOffsetY--> hip centre
    hip centre --HipOffsetZ+ShoulderOffsetZ--> shoulder centre   (the torso: hip-joint centre to
                                                                  shoulder-joint centre)
    shoulder centre --ShoulderOffsetY--> shoulder --|(105, 15) mm|--> elbow
    elbow --|(LowerArm + HandOffsetX, HandOffsetZ)|--> hand      (NAO's hand is rigid with the
                                                                  forearm: one segment to the
                                                                  ``l_hand`` site)
    shoulder centre --NeckOffsetZ-ShoulderOffsetZ--> head (the HeadYaw joint)
    hip centre --HipOffsetY--> swing hip --Thigh--> knee --Tibia--> ankle --FootHeight--> sole

The human side is the :class:`~nao_imitation_env.retarget.keypoints.HumanKeypoints` (sole = the
point of the sole under the ankle, so the first segment is the foot height).

**Frames.** Everything here is in the *support frame*: a frame on the floor plane (z = 0 at the
floor), x forward, y left, z up, defined from the feet: in single support at the stance foot's
sole, under its ankle, with the foot's heading; in double support midway between the two ankles
with the mean heading of the two feet (see
:func:`nao_imitation_env.balance.planar.support_frame_pose`). The human keypoints are expressed
in the human's support frame; the robot chain starts at the robot's sole points in the robot's
support frame: ``(0, 0, 0)`` for the stance foot in single support and ``(0, +-a, 0)`` in double
support (``a`` = half the robot's ankle separation). In double support each leg gives a hip
centre; they are blended ``(1 - w) left + w right`` with ``w`` the human CoM's normalised offset
from the left foot to the right foot (eq. 3.10), so the hip centre moves continuously into the
stance leg's chain before a foot lifts (where ``w`` is 0 or 1).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.retarget.keypoints import HumanKeypoints
from nao_imitation_env.robot import constants as nao


@dataclass(frozen=True)
class RobotSegments:
    """NAO segment lengths of the scaling tree, metres (defaults: NAO V5 from the constants)."""

    foot_height_m: float = nao.FOOT_HEIGHT_M
    tibia_m: float = nao.TIBIA_LENGTH_M
    thigh_m: float = nao.THIGH_LENGTH_M
    hip_offset_y_m: float = nao.HIP_OFFSET_Y_M
    torso_m: float = nao.HIP_OFFSET_Z_M + nao.SHOULDER_OFFSET_Z_M
    neck_m: float = nao.NECK_OFFSET_Z_M - nao.SHOULDER_OFFSET_Z_M
    shoulder_offset_y_m: float = nao.SHOULDER_OFFSET_Y_M
    upper_arm_m: float = math.hypot(nao.UPPER_ARM_LENGTH_M, nao.ELBOW_OFFSET_Y_M)
    forearm_hand_m: float = math.hypot(
        nao.LOWER_ARM_LENGTH_M + nao.HAND_OFFSET_X_M, nao.HAND_OFFSET_Z_M
    )

    @property
    def leg_m(self) -> float:
        """Sole to hip joint with straight legs."""
        return self.foot_height_m + self.tibia_m + self.thigh_m


NAO_SEGMENTS = RobotSegments()


@dataclass(frozen=True, eq=False)
class ScaledBody:
    """The human body at NAO's scale, support frame, metres; per-side arrays (2, 3), left first.

    In double support both legs are chains from the robot's two sole points; in single support the
    stance leg is, and the swing leg hangs from the hip centre (its ``sole`` is the swing-foot
    target position).
    """

    sole: np.ndarray
    ankle: np.ndarray
    knee: np.ndarray
    hip: np.ndarray
    hip_centre: np.ndarray
    shoulder_centre: np.ndarray
    shoulder: np.ndarray
    elbow: np.ndarray
    hand: np.ndarray
    head: np.ndarray


# Rows of the human point table (:func:`_human_points`); per-side points are left, right.
_SOLE, _ANKLE, _KNEE, _HIP = 0, 2, 4, 6
_HIP_CENTRE, _SHOULDER_CENTRE, _SHOULDER, _ELBOW, _HAND, _HEAD = 8, 9, 10, 12, 14, 16


def _human_points(human: HumanKeypoints) -> np.ndarray:
    """(17, 3) the human points of the scaling tree, one per row (see the row constants)."""
    return np.concatenate(
        (
            human.sole, human.ankle, human.knee, human.hip, human.hip_centre[None],
            human.shoulder_centre[None], human.shoulder, human.elbow, human.hand, human.head[None],
        )
    )  # fmt: skip


def _upper_segments(sg: RobotSegments) -> list[tuple[int, int, float]]:
    """(parent row, child row, NAO length) above the hip centre: torso, shoulders, upper arms,
    forearms, neck; the order :func:`_with_upper_body` reads them in."""
    out = [(_HIP_CENTRE, _SHOULDER_CENTRE, sg.torso_m)]
    out += [(_SHOULDER_CENTRE, _SHOULDER + k, sg.shoulder_offset_y_m) for k in range(2)]
    out += [(_SHOULDER + k, _ELBOW + k, sg.upper_arm_m) for k in range(2)]
    out += [(_ELBOW + k, _HAND + k, sg.forearm_hand_m) for k in range(2)]
    return out + [(_SHOULDER_CENTRE, _HEAD, sg.neck_m)]


def _stance_leg(k: int, sg: RobotSegments) -> list[tuple[int, int, float]]:
    """Leg ``k`` as a chain up from its sole: foot, tibia, thigh, hip offset."""
    return [
        (_SOLE + k, _ANKLE + k, sg.foot_height_m),
        (_ANKLE + k, _KNEE + k, sg.tibia_m),
        (_KNEE + k, _HIP + k, sg.thigh_m),
        (_HIP + k, _HIP_CENTRE, sg.hip_offset_y_m),
    ]


@functools.lru_cache(maxsize=32)
def _tree(
    phase: SupportPhase | None, sg: RobotSegments
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parent rows, child rows and NAO lengths of every segment scaled in ``phase`` (None: the
    upper body only). Double support: both legs interleaved (foot left, foot right, tibia left,
    ...); single support: the stance leg up, then the swing leg down from the hip centre
    (hip offset, thigh, tibia, foot); then :func:`_upper_segments`."""
    if phase is None:
        legs = []
    elif phase == SupportPhase.DOUBLE:
        legs = [
            seg for pair in zip(_stance_leg(0, sg), _stance_leg(1, sg), strict=True) for seg in pair
        ]
    else:
        stance = 0 if phase == SupportPhase.LEFT else 1
        swing = [(parent, child, length) for child, parent, length in _stance_leg(1 - stance, sg)]
        legs = _stance_leg(stance, sg) + swing[::-1]
    rows = list(zip(*legs, *_upper_segments(sg), strict=True))
    parents, children = np.array(rows[0], dtype=np.intp), np.array(rows[1], dtype=np.intp)
    lengths = np.array(rows[2], dtype=float)
    for array in (parents, children, lengths):
        array.setflags(write=False)  # shared by every call (cached)
    return parents, children, lengths


def _scaled_steps(human: HumanKeypoints, phase: SupportPhase | None, sg: RobotSegments):
    """Eq. 6.6's ``l_l^robot (P_l - P_a) / ||P_l - P_a||`` of every segment of ``_tree(phase)``,
    one per row, each with the arithmetic of ``length * unit(child - parent)`` (the squared norm
    as the same BLAS dot product, row by row) in a few array operations."""
    parents, children, lengths = _tree(phase, sg)
    points = _human_points(human)
    d = points[children] - points[parents]
    norm = np.sqrt(np.matmul(d[:, None, :], d[:, :, None])[:, 0, 0])
    return lengths[:, None] * (d / np.where(norm > 0.0, norm, 1.0)[:, None])


def scale_to_robot(
    human: HumanKeypoints,
    phase: SupportPhase,
    robot_soles_m: np.ndarray,
    right_weight: float = 0.5,
    segments: RobotSegments = NAO_SEGMENTS,
    hip_centre_m: np.ndarray | None = None,
) -> ScaledBody:
    """Scale ``human`` (keypoints in the human support frame) onto NAO.

    Args:
        human: human keypoints expressed in the human's support frame.
        phase: support phase; decides which legs are chains from the floor.
        robot_soles_m: (2, 3) the robot's sole points (left, right) in its support frame; only the
            stance foot's is used in single support.
        right_weight: ``w`` in [0, 1], weight of the right leg's hip centre in double support.
        segments: NAO segment lengths.
        hip_centre_m: (3,) a given robot hip centre: the legs are not scaled (upper-body-only
            recordings, whose legs are not tracked); legs then hang straight from the hips.
    """
    sg = segments
    sole = np.array(robot_soles_m, dtype=float)
    if hip_centre_m is not None:
        return _upper_body(human, np.asarray(hip_centre_m, dtype=float), sg)
    phase = SupportPhase(phase)
    steps = _scaled_steps(human, phase, sg)
    upper = steps[8:]
    if phase == SupportPhase.DOUBLE:
        ankle = sole + steps[0:2]
        knee = ankle + steps[2:4]
        hip = knee + steps[4:6]
        centres = hip + steps[6:8]
        w = min(1.0, max(0.0, float(right_weight)))
        hip_centre = (1.0 - w) * centres[0] + w * centres[1]
        return _with_upper_body(upper, hip_centre, sole, ankle, knee, hip)
    ankle, knee, hip = np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3))
    k = 0 if phase == SupportPhase.LEFT else 1  # the stance leg
    ankle[k] = sole[k] + steps[0]
    knee[k] = ankle[k] + steps[1]
    hip[k] = knee[k] + steps[2]
    hip_centre = hip[k] + steps[3]
    k = 1 - k  # the swing leg, hanging from the hip centre
    hip[k] = hip_centre + steps[4]
    knee[k] = hip[k] + steps[5]
    ankle[k] = knee[k] + steps[6]
    sole[k] = ankle[k] + steps[7]
    return _with_upper_body(upper, hip_centre, sole, ankle, knee, hip)


def _upper_body(human: HumanKeypoints, hip_centre: np.ndarray, sg: RobotSegments) -> ScaledBody:
    """Legs straight below fixed hips, upper body scaled from ``hip_centre``."""
    hip = np.array([hip_centre + s * np.array([0.0, sg.hip_offset_y_m, 0.0]) for s in (1, -1)])
    up = np.array([0.0, 0.0, 1.0])
    knee = hip - sg.thigh_m * up
    ankle = knee - sg.tibia_m * up
    sole = ankle - sg.foot_height_m * up
    upper = _scaled_steps(human, None, sg)
    return _with_upper_body(upper, hip_centre, sole, ankle, knee, hip)


def _with_upper_body(upper: np.ndarray, hip_centre, sole, ankle, knee, hip) -> ScaledBody:
    """The body from its legs and the (8, 3) scaled steps of :func:`_upper_segments`."""
    sh_c = hip_centre + upper[0]
    shoulder = sh_c + upper[1:3]
    elbow = shoulder + upper[3:5]
    return ScaledBody(
        sole=sole,
        ankle=ankle,
        knee=knee,
        hip=hip,
        hip_centre=hip_centre,
        shoulder_centre=sh_c,
        shoulder=shoulder,
        elbow=elbow,
        hand=elbow + upper[5:7],
        head=sh_c + upper[7],
    )
