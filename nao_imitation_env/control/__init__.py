"""The controller loop: human frame and robot state in, joint command out."""

from nao_imitation_env.control.state import JointCommand, RobotState

__all__ = ["JointCommand", "RobotState"]
