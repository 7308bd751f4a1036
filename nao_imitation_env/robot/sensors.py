"""Where NAO's sensors are in a MuJoCo model, and how its servos' stiffness is set.

The MJCF names one MuJoCo sensor per NAO sensor: ``jointpos_<Joint>`` (24 encoders), ``imu_quat``,
``imu_gyro``, ``imu_accel`` at the ``imu`` site (torso frame), and one ``touch`` sensor per FSR
(N). :class:`SensorLayout` finds their addresses in ``sensordata`` once, so that the simulated
transport and the stand-in NAO read the same numbers the same way.
"""

from __future__ import annotations

import mujoco
import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.robot.constants import FSR_NAMES, IMU_SITE, JOINT_NAMES


def mj_id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    """Id of the named object; NaoImitationError if the model has none."""
    oid = mujoco.mj_name2id(model, kind, name)
    if oid < 0:
        raise NaoImitationError(f"the MuJoCo model has no {kind.name[6:].lower()} {name!r}")
    return oid


def sensor_adr(model: mujoco.MjModel, name: str, dim: int) -> int:
    """Address in ``sensordata`` of the ``dim``-D sensor ``name``."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if sid < 0 or model.sensor_dim[sid] != dim:
        raise NaoImitationError(f"the MuJoCo model has no {dim}-D sensor {name!r}")
    return int(model.sensor_adr[sid])


class SensorLayout:
    """Addresses of NAO's sensors in ``MjData.sensordata``; each reader returns a fresh array.

    Readings are exact (what MuJoCo computed at the last ``mj_forward``): encoders (24,) rad in
    JOINT_NAMES order, torso quaternion (4,) wxyz torso to world, gyro (3,) rad/s and
    accelerometer (3,) m/s^2 (specific force: +g on z upright) in the torso frame, FSR forces
    (4,) N per foot in the order front-left, front-right, rear-left, rear-right.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.jointpos_adr = np.array(
            [sensor_adr(model, f"jointpos_{name}", 1) for name in JOINT_NAMES], dtype=int
        )
        quat = sensor_adr(model, "imu_quat", 4)
        gyro = sensor_adr(model, "imu_gyro", 3)
        accel = sensor_adr(model, "imu_accel", 3)
        self._quat = slice(quat, quat + 4)
        self._gyro = slice(gyro, gyro + 3)
        self._accel = slice(accel, accel + 3)
        self.fsr_adr = {
            side: np.array([sensor_adr(model, name, 1) for name in names], dtype=int)
            for side, names in FSR_NAMES.items()
        }
        mj_id(model, mujoco.mjtObj.mjOBJ_SITE, IMU_SITE)

    def q_rad(self, data: mujoco.MjData) -> np.ndarray:
        return data.sensordata[self.jointpos_adr]

    def torso_quat_wxyz(self, data: mujoco.MjData) -> np.ndarray:
        return data.sensordata[self._quat].copy()

    def gyro_rad_s(self, data: mujoco.MjData) -> np.ndarray:
        return data.sensordata[self._gyro].copy()

    def accel_m_s2(self, data: mujoco.MjData) -> np.ndarray:
        return data.sensordata[self._accel].copy()

    def fsr_n(self, data: mujoco.MjData, side: str) -> np.ndarray:
        return data.sensordata[self.fsr_adr[side]]


def set_servo_stiffness(
    model: mujoco.MjModel, kp: np.ndarray, stiffness: float | np.ndarray
) -> None:
    """Scale each position servo's gain ``kp`` (nu,) by ``stiffness`` (scalar or (nu,), 0..1).

    This is NAOqi's joint stiffness: the fraction of the motor's torque available to hold the
    target; 0 leaves the joint limp (only its damping remains).
    """
    gain = kp * stiffness
    model.actuator_gainprm[:, 0] = gain
    model.actuator_biasprm[:, 1] = -gain
