"""NAO V5 (H25) constants: joint names and limits, link lengths, the foot sole, model paths.

Numbers are Aldebaran's (the V5 URDF and documentation pages, as collected in the project's
reference ``nao_v5_h25.json``); ``tests/test_model_facts.py`` checks every one against that file
and against ``models/nao_v5.xml``. SI units: m, rad, rad/s, kg. Frames: x forward, y left, z up;
all joint frames are aligned with the torso in the zero pose (legs straight, arms forward).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Folder of the MJCF files (project root / models), found relative to this package.
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
#: The robot alone (what pinocchio loads).
MODEL_XML = MODELS_DIR / "nao_v5.xml"
#: The robot on a floor with light and cameras (what MuJoCo simulates); includes MODEL_XML.
SCENE_XML = MODELS_DIR / "scene.xml"

# (name, lower rad, upper rad, velocity limit rad/s), the order of the URDF/JSON without the
# grippers LHand/RHand (fixed in the model).
_JOINT_TABLE: tuple[tuple[str, float, float, float], ...] = (
    ("HeadYaw", -2.08567, 2.08567, 8.26797),
    ("HeadPitch", -0.671952, 0.514872, 7.19407),
    ("LShoulderPitch", -2.08567, 2.08567, 8.26797),
    ("LShoulderRoll", -0.314159, 1.32645, 7.19407),
    ("LElbowYaw", -2.08567, 2.08567, 8.26797),
    ("LElbowRoll", -1.54462, -0.0349066, 7.19407),
    ("LWristYaw", -1.82387, 1.82387, 24.6229),
    ("RShoulderPitch", -2.08567, 2.08567, 8.26797),
    ("RShoulderRoll", -1.32645, 0.314159, 7.19407),
    ("RElbowYaw", -2.08567, 2.08567, 8.26797),
    ("RElbowRoll", 0.0349066, 1.54462, 7.19407),
    ("RWristYaw", -1.82387, 1.82387, 24.6229),
    ("LHipYawPitch", -1.14529, 0.740718, 4.16174),
    ("LHipRoll", -0.379435, 0.79046, 4.16174),
    ("LHipPitch", -1.53589, 0.48398, 6.40239),
    ("LKneePitch", -0.0923279, 2.11255, 6.40239),
    ("LAnklePitch", -1.18944, 0.922581, 6.40239),
    ("LAnkleRoll", -0.397761, 0.768992, 4.16174),
    ("RHipYawPitch", -1.14529, 0.740718, 4.16174),
    ("RHipRoll", -0.79046, 0.379435, 4.16174),
    ("RHipPitch", -1.53589, 0.48398, 6.40239),
    ("RKneePitch", -0.0923279, 2.11255, 6.40239),
    ("RAnklePitch", -1.1863, 0.932006, 6.40239),
    ("RAnkleRoll", -0.768992, 0.397761, 4.16174),
)

#: The 24 joints of the model, in this order everywhere a "(24,)" joint vector appears.
JOINT_NAMES: tuple[str, ...] = tuple(row[0] for row in _JOINT_TABLE)
N_JOINTS = len(JOINT_NAMES)
#: Position limits, (24,) rad, in JOINT_NAMES order.
Q_MIN_RAD: np.ndarray = np.array([row[1] for row in _JOINT_TABLE])
Q_MAX_RAD: np.ndarray = np.array([row[2] for row in _JOINT_TABLE])
#: Velocity limits (motor no-load speed / reduction), (24,) rad/s, in JOINT_NAMES order.
V_MAX_RAD_S: np.ndarray = np.array([row[3] for row in _JOINT_TABLE])
for _a in (Q_MIN_RAD, Q_MAX_RAD, V_MAX_RAD_S):
    _a.setflags(write=False)

#: One motor drives both: q[RHipYawPitch] = q[LHipYawPitch] (the left one wins on the robot).
HIP_YAW_PITCH_PAIR: tuple[str, str] = ("LHipYawPitch", "RHipYawPitch")
#: The 23 position servos of the MJCF, in its actuator (ctrl) order: JOINT_NAMES without the
#: right HipYawPitch, which follows the left one through an equality constraint.
ACTUATOR_NAMES: tuple[str, ...] = tuple(n for n in JOINT_NAMES if n != "RHipYawPitch")

#: Mass of the 25 physical links (the URDF's 2 mg dummy links left out), kg.
TOTAL_MASS_KG = 5.30535

# Link lengths (Aldebaran "H25 links" page; the V5 URDF joint origins are identical), m.
NECK_OFFSET_Z_M = 0.1265
SHOULDER_OFFSET_Y_M = 0.098
SHOULDER_OFFSET_Z_M = 0.100
UPPER_ARM_LENGTH_M = 0.105
ELBOW_OFFSET_Y_M = 0.015
LOWER_ARM_LENGTH_M = 0.05595
HAND_OFFSET_X_M = 0.05775
HAND_OFFSET_Z_M = 0.01231
HIP_OFFSET_Y_M = 0.050
HIP_OFFSET_Z_M = 0.085
THIGH_LENGTH_M = 0.100
TIBIA_LENGTH_M = 0.1029
#: Ankle-roll axis to the sole plane (docs V3.3+; the URDF sole frame sits at 0.04511).
FOOT_HEIGHT_M = 0.04519

# Sole rectangle (B-Human robotDimensions), in the ankle-roll frame, bottom at z = -FOOT_HEIGHT_M.
# Also the support polygon of one foot.
SOLE_X_M: tuple[float, float] = (-0.048, 0.114)
SOLE_Y_LEFT_M: tuple[float, float] = (-0.038, 0.048)
SOLE_Y_RIGHT_M: tuple[float, float] = (-0.048, 0.038)

# Sites of the MJCF (pinocchio frames of the same names).
#: Accelerometer position in the torso (gyro, accelerometer and orientation sensors sit here).
IMU_SITE = "imu"
#: Foot task frames: ankle-roll frame moved down to the sole plane, (0, 0, -FOOT_HEIGHT_M).
SOLE_SITES: dict[str, str] = {"left": "l_sole", "right": "r_sole"}
#: Centres of the sole rectangles (on the sole plane).
SOLE_CENTER_SITES: dict[str, str] = {"left": "l_sole_center", "right": "r_sole_center"}
#: Hand effectors: (HAND_OFFSET_X_M, 0, -HAND_OFFSET_Z_M) in the wrist frame.
HAND_SITES: dict[str, str] = {"left": "l_hand", "right": "r_hand"}
#: FSR sites (and the names of their touch sensors), front/rear x left/right, per foot.
FSR_NAMES: dict[str, tuple[str, str, str, str]] = {
    "left": ("LFsrFL", "LFsrFR", "LFsrRL", "LFsrRR"),
    "right": ("RFsrFL", "RFsrFR", "RFsrRL", "RFsrRR"),
}
#: Bodies carrying the sole boxes (the only geoms that touch the floor in normal poses).
FOOT_BODIES: dict[str, str] = {"left": "l_ankle", "right": "r_ankle"}
#: Name of the standing keyframe of the MJCF.
STAND_KEYFRAME = "stand"
