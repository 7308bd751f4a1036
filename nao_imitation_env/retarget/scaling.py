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

import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.retarget.geometry import unit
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


def _step(parent_robot: np.ndarray, parent_h: np.ndarray, child_h: np.ndarray, length: float):
    """Eq. 6.6: the child point at ``length`` from the parent, in the human segment's direction."""
    return parent_robot + length * unit(child_h - parent_h)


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
    ankle = np.zeros((2, 3))
    knee = np.zeros((2, 3))
    hip = np.zeros((2, 3))
    centres = np.zeros((2, 3))
    if hip_centre_m is not None:
        return _upper_body(human, np.asarray(hip_centre_m, dtype=float), sg)
    if phase == SupportPhase.DOUBLE:
        stance = (0, 1)
    elif phase == SupportPhase.LEFT:
        stance = (0,)
    else:
        stance = (1,)
    for k in stance:
        ankle[k] = _step(sole[k], human.sole[k], human.ankle[k], sg.foot_height_m)
        knee[k] = _step(ankle[k], human.ankle[k], human.knee[k], sg.tibia_m)
        hip[k] = _step(knee[k], human.knee[k], human.hip[k], sg.thigh_m)
        centres[k] = _step(hip[k], human.hip[k], human.hip_centre, sg.hip_offset_y_m)
    if phase == SupportPhase.DOUBLE:
        w = min(1.0, max(0.0, float(right_weight)))
        hip_centre = (1.0 - w) * centres[0] + w * centres[1]
    else:
        hip_centre = centres[stance[0]]
        k = 1 - stance[0]
        hip[k] = _step(hip_centre, human.hip_centre, human.hip[k], sg.hip_offset_y_m)
        knee[k] = _step(hip[k], human.hip[k], human.knee[k], sg.thigh_m)
        ankle[k] = _step(knee[k], human.knee[k], human.ankle[k], sg.tibia_m)
        sole[k] = _step(ankle[k], human.ankle[k], human.sole[k], sg.foot_height_m)

    return _with_upper_body(human, hip_centre, sole, ankle, knee, hip, sg)


def _upper_body(human: HumanKeypoints, hip_centre: np.ndarray, sg: RobotSegments) -> ScaledBody:
    """Legs straight below fixed hips, upper body scaled from ``hip_centre``."""
    hip = np.array([hip_centre + s * np.array([0.0, sg.hip_offset_y_m, 0.0]) for s in (1, -1)])
    up = np.array([0.0, 0.0, 1.0])
    knee = hip - sg.thigh_m * up
    ankle = knee - sg.tibia_m * up
    sole = ankle - sg.foot_height_m * up
    return _with_upper_body(human, hip_centre, sole, ankle, knee, hip, sg)


def _with_upper_body(human, hip_centre, sole, ankle, knee, hip, sg: RobotSegments) -> ScaledBody:
    sh_c = _step(hip_centre, human.hip_centre, human.shoulder_centre, sg.torso_m)
    shoulder = np.array(
        [
            _step(sh_c, human.shoulder_centre, human.shoulder[k], sg.shoulder_offset_y_m)
            for k in range(2)
        ]
    )
    elbow = np.array(
        [_step(shoulder[k], human.shoulder[k], human.elbow[k], sg.upper_arm_m) for k in range(2)]
    )
    hand = np.array(
        [_step(elbow[k], human.elbow[k], human.hand[k], sg.forearm_hand_m) for k in range(2)]
    )
    head = _step(sh_c, human.shoulder_centre, human.head, sg.neck_m)
    return ScaledBody(
        sole=sole,
        ankle=ankle,
        knee=knee,
        hip=hip,
        hip_centre=hip_centre,
        shoulder_centre=sh_c,
        shoulder=shoulder,
        elbow=elbow,
        hand=hand,
        head=head,
    )
