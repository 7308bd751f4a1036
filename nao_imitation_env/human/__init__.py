"""Human motion input: MVNX takes, the MVN network stream, synthetic takes."""

from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.mvnx import MvnxError, read_mvnx
from nao_imitation_env.human.mvnx_writer import write_mvnx
from nao_imitation_env.human.segments import JOINT_NAMES, SEGMENT_NAMES
from nao_imitation_env.human.source import HumanSource, TakeSource
from nao_imitation_env.human.take import CalibrationPose, Take, TakeMetadata

__all__ = [
    "CalibrationPose",
    "HumanFrame",
    "HumanSource",
    "JOINT_NAMES",
    "MvnxError",
    "SEGMENT_NAMES",
    "Take",
    "TakeMetadata",
    "TakeSource",
    "read_mvnx",
    "write_mvnx",
]
