"""Retargeting: human frames in, NAO targets out (no QP).

- :class:`HumanCalibration` (:mod:`.calibration`): the subject's dimensions, floor, N-pose.
- :func:`scale_to_robot` (:mod:`.scaling`): segment-wise scaling onto NAO (thesis eq. 6.6).
- :func:`map_joints` (:mod:`.joint_map`): NAO's 24 joint angles from segment orientations.
- :class:`Retargeter`, :class:`Targets`, :func:`retarget_take` (:mod:`.retargeter`): the
  per-frame pipeline with support phases, CoM reference and base targets.
"""

from nao_imitation_env.retarget.calibration import CalibrationError, HumanCalibration
from nao_imitation_env.retarget.joint_map import JointMapping, map_joints
from nao_imitation_env.retarget.keypoints import HumanKeypoints, human_keypoints
from nao_imitation_env.retarget.retargeter import (
    HumanSide,
    RetargetConfig,
    Retargeter,
    Targets,
    retarget_take,
)
from nao_imitation_env.retarget.scaling import (
    NAO_SEGMENTS,
    RobotSegments,
    ScaledBody,
    scale_to_robot,
)

__all__ = [
    "NAO_SEGMENTS",
    "CalibrationError",
    "HumanCalibration",
    "HumanKeypoints",
    "HumanSide",
    "JointMapping",
    "RetargetConfig",
    "Retargeter",
    "RobotSegments",
    "ScaledBody",
    "Targets",
    "human_keypoints",
    "map_joints",
    "retarget_take",
    "scale_to_robot",
]
