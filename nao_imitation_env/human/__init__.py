"""Human motion input: MVNX takes, the MVN network stream, synthetic takes."""

from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.segments import JOINT_NAMES, SEGMENT_NAMES

__all__ = ["HumanFrame", "JOINT_NAMES", "SEGMENT_NAMES"]
