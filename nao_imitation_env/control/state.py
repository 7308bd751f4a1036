"""What crosses the boundary between the controller and a robot (simulated or real).

The controller reads a :class:`RobotState` every tick and answers with a :class:`JointCommand`.
Both are plain arrays in :data:`nao_imitation_env.robot.constants.JOINT_NAMES` order (24 joints),
so the same controller drives MuJoCo and NAOqi without knowing which.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotState:
    """Measurements of one tick, shaped like NAO's sensors.

    Attributes:
        time_s: robot clock, seconds (monotonic).
        q_rad: (24,) measured joint angles (encoders), JOINT_NAMES order.
        torso_quat_wxyz: (4,) torso orientation from the IMU, torso to world (yaw may drift).
        gyro_torso_rad_s: (3,) angular velocity in the torso frame.
        accel_torso_m_s2: (3,) specific force in the torso frame (reads +g on z when upright).
        fsr_left_n: (4,) left foot FSR forces, N: front-left, front-right, rear-left, rear-right.
        fsr_right_n: (4,) right foot FSR forces, N, same order.
        dq_rad_s: (24,) joint velocities if the robot provides them, else None.
    """

    time_s: float
    q_rad: np.ndarray
    torso_quat_wxyz: np.ndarray
    gyro_torso_rad_s: np.ndarray
    accel_torso_m_s2: np.ndarray
    fsr_left_n: np.ndarray
    fsr_right_n: np.ndarray
    dq_rad_s: np.ndarray | None = None


@dataclass(frozen=True)
class JointCommand:
    """Joint position targets for one tick.

    Attributes:
        time_s: controller time the command was computed for, seconds.
        q_cmd_rad: (24,) joint position targets, JOINT_NAMES order, always within limits.
        stiffness: 0..1, applied to every joint (1 = full; 0 = limp). NAOqi semantics.
    """

    time_s: float
    q_cmd_rad: np.ndarray
    stiffness: float = 1.0
