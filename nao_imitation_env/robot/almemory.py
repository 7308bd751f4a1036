"""NAOqi's names for NAO's sensors (ALMemory keys, joint chains) and the units behind them.

Shared by the robot client (:mod:`nao_imitation_env.transport.naoqi`) and the stand-in NAO
(:mod:`nao_imitation_env.standin`), so both speak the robot's vocabulary from one list.

Units as NAOqi publishes them: joint angles rad, stiffness ("Hardness") 0..1, gyroscope rad/s,
inertial angles rad (AngleX roll, AngleY pitch, AngleZ yaw: the torso orientation is
``Rz(AngleZ) Ry(AngleY) Rx(AngleX)``; AngleZ drifts), FSRs in **kg** (the weight each sensor
carries), battery charge 0..1, joint temperature status 0 (normal) to 3 (critical: stiffness 0),
``DCM/Time`` in ms. The accelerometer reads the opposite of the specific force (about -9.8 m/s^2
on z when upright; the sign convention published for NAO's inertial unit, not checked on a robot
here): :data:`ACCEL_SIGN` converts between the two.
"""

from __future__ import annotations

from nao_imitation_env.robot.constants import JOINT_NAMES

#: Standard gravity, m/s^2: NAOqi's FSR kilograms times this are newtons.
G_M_S2 = 9.80665
#: NAOqi accelerometer value = ACCEL_SIGN * specific force (torso frame).
ACCEL_SIGN = -1.0

_DEV = "Device/SubDeviceList"


def joint_key(joint: str, quantity: str) -> str:
    """``Device/SubDeviceList/<joint>/<quantity>``, e.g. quantity ``Position/Sensor/Value``."""
    return f"{_DEV}/{joint}/{quantity}"


POSITION_SENSOR = "Position/Sensor/Value"
POSITION_ACTUATOR = "Position/Actuator/Value"
HARDNESS_ACTUATOR = "Hardness/Actuator/Value"
TEMPERATURE_VALUE = "Temperature/Sensor/Value"
TEMPERATURE_STATUS = "Temperature/Sensor/Status"

#: Inertial angles AngleX, AngleY, AngleZ (rad).
IMU_ANGLE_KEYS: tuple[str, ...] = tuple(
    f"{_DEV}/InertialSensor/Angle{axis}/Sensor/Value" for axis in "XYZ"
)
#: Gyroscope X, Y, Z (rad/s, torso frame).
GYRO_KEYS: tuple[str, ...] = tuple(
    f"{_DEV}/InertialSensor/Gyroscope{axis}/Sensor/Value" for axis in "XYZ"
)
#: Accelerometer X, Y, Z (m/s^2, torso frame, see ACCEL_SIGN).
ACCEL_KEYS: tuple[str, ...] = tuple(
    f"{_DEV}/InertialSensor/Accelerometer{axis}/Sensor/Value" for axis in "XYZ"
)
#: Order of the four FSRs of a foot everywhere in the project (RobotState.fsr_*_n).
FSR_ZONES: tuple[str, ...] = ("FrontLeft", "FrontRight", "RearLeft", "RearRight")
#: FSR keys (kg) per side ("left", "right"), FSR_ZONES order.
FSR_KEYS: dict[str, tuple[str, ...]] = {
    side: tuple(f"{_DEV}/{foot}/FSR/{zone}/Sensor/Value" for zone in FSR_ZONES)
    for side, foot in (("left", "LFoot"), ("right", "RFoot"))
}
#: Sum of a foot's four FSRs (kg), per side.
FSR_TOTAL_KEYS: dict[str, str] = {
    side: f"{_DEV}/{foot}/FSR/TotalWeight/Sensor/Value"
    for side, foot in (("left", "LFoot"), ("right", "RFoot"))
}
BATTERY_CHARGE_KEY = f"{_DEV}/Battery/Charge/Sensor/Value"
#: Fall manager: raised when a fall starts (older NAOqi: ``robotIsFalling``), then the event
#: ``robotHasFallen`` once the robot is down.
FALLING_KEY = "ALMotion/RobotIsFalling"
FALLING_KEY_OLD = "robotIsFalling"
HAS_FALLEN_KEY = "robotHasFallen"
DCM_TIME_KEY = "DCM/Time"

#: Temperature status at which NAO reduces stiffness by more than 30 % / cuts it (0 = normal).
TEMPERATURE_STATUS_HOT = 2
TEMPERATURE_STATUS_CRITICAL = 3

#: ALMotion chain names -> joints (NAO V5 without the hands, which the model does not have).
CHAINS: dict[str, tuple[str, ...]] = {
    "Head": JOINT_NAMES[0:2],
    "LArm": JOINT_NAMES[2:7],
    "RArm": JOINT_NAMES[7:12],
    "LLeg": JOINT_NAMES[12:18],
    "RLeg": JOINT_NAMES[18:24],
    "Body": JOINT_NAMES,
    "BodyJoints": JOINT_NAMES,
    "JointActuators": JOINT_NAMES,
}
