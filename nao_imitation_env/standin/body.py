"""The stand-in NAO's body: MuJoCo behind a 10 ms device loop, as NAO's DCM runs its motors.

Each device cycle (:meth:`SimulatedNao.cycle`, :data:`DEVICE_PERIOD_S`):

1. every motor's command moves toward its target by at most ``fraction * v_max * 10 ms``
   (``fraction`` is the ``fractionMaxSpeed`` of the ``setAngles`` that set the target); a limp
   motor (stiffness 0) does not follow: its command and target track the measured angle, so it
   does not jump when it is stiffened again;
2. the commands go to the MuJoCo position servos, whose gains are scaled by each motor's
   stiffness (capped by its temperature status: 1 hot 0.9, 2 very hot 0.7, 3 critical 0);
3. physics advances 10 ms;
4. the fall manager decides the robot is falling when its centre of mass leaves the hull of the
   two soles by more than :data:`FALL_COM_MARGIN_M` (on the floor plane) or the torso tilts past
   :data:`FALL_TILT_RAD`; a robot bending at the hips over its feet is not falling. It then
   raises ``ALMotion/RobotIsFalling``, turns every stiffness to 0 and marks the robot not awake;
   once the torso has come to rest (or after :data:`FALL_TIMEOUT_S`) the flag drops and
   ``robotHasFallen`` is raised (the fall manager watches an awake robot only: a resting robot
   does not "fall");
5. the ALMemory view (:meth:`memory`) is rebuilt from the sensors, in NAOqi's keys and units.

The 24 joints have 23 motors: LHipYawPitch and RHipYawPitch share one. All public methods take
the lock, so service threads and the device loop (:meth:`run`) can call them concurrently.
"""

from __future__ import annotations

import copy
import math
import threading
import time

import mujoco
import numpy as np

from nao_imitation_env.balance.support_polygon import SupportPolygon
from nao_imitation_env.robot import almemory as keys
from nao_imitation_env.robot.constants import (
    ACTUATOR_NAMES,
    JOINT_NAMES,
    N_JOINTS,
    Q_MAX_RAD,
    Q_MIN_RAD,
    STAND_KEYFRAME,
    V_MAX_RAD_S,
)
from nao_imitation_env.robot.model import NaoModel
from nao_imitation_env.robot.sensors import SensorLayout, mj_id, set_servo_stiffness
from nao_imitation_env.robot.soles import SOLE_GEOMS, sole_corners_xy

#: NAO's DCM cycle, s.
DEVICE_PERIOD_S = 0.01
#: The fall manager takes over when the CoM is this far outside the soles' hull, or the torso
#: tilts this far from the vertical (the project's `fell` tilt).
FALL_COM_MARGIN_M = 0.03
FALL_TILT_RAD = math.radians(50.0)
#: A fallen torso is at rest when its gyro stays below this for FALL_REST_S.
FALL_REST_GYRO_RAD_S = 0.3
FALL_REST_S = 0.3
FALL_TIMEOUT_S = 2.0
#: Dry friction of each joint's gearbox, N m: NAO's high-reduction gears hold a limp crouch; a
#: frictionless limp joint would not (limp from standing, the robot still falls).
GEAR_FRICTION_NM = 0.2
#: Stiffness cap per temperature status 0..3.
TEMPERATURE_STIFFNESS_CAP = (1.0, 0.9, 0.7, 0.0)
#: Joint temperature reported per status, deg C (NAO publishes no thresholds; plausible values).
TEMPERATURE_C = (35.0, 65.0, 72.0, 80.0)
#: Device cycles simulated by reset() before the robot is read.
_SETTLE_CYCLES = 20
#: The crouch NAO's rest() goes to: knees folded, feet flat (hip + knee + ankle = 0), arms in.
CROUCH_RAD: dict[str, float] = {
    "HeadPitch": 0.0,
    "LShoulderPitch": 1.5,
    "LShoulderRoll": 0.15,
    "LElbowYaw": -1.2,
    "LElbowRoll": -0.5,
    "RShoulderPitch": 1.5,
    "RShoulderRoll": -0.15,
    "RElbowYaw": 1.2,
    "RElbowRoll": 0.5,
    "LHipYawPitch": 0.0,
    "LHipRoll": 0.0,
    "LHipPitch": -0.87,
    "LKneePitch": 2.05,
    "LAnklePitch": -1.18,
    "LAnkleRoll": 0.0,
    "RHipYawPitch": 0.0,
    "RHipRoll": 0.0,
    "RHipPitch": -0.87,
    "RKneePitch": 2.05,
    "RAnklePitch": -1.18,
    "RAnkleRoll": 0.0,
}


class SimulatedNao:
    """NAO in MuJoCo with NAOqi's motor, stiffness and fall semantics (module docstring).

    Args:
        nao: the loaded model (default ``models/scene.xml``); the body simulates its own copy.
    """

    def __init__(self, nao: NaoModel | None = None) -> None:
        nao = nao or NaoModel.load()
        self.nao = nao
        self.model = copy.copy(nao.mj_model)
        self.model.dof_frictionloss[np.asarray(nao.mj_qvel_idx)] = GEAR_FRICTION_NM
        self.data = mujoco.MjData(self.model)
        self.sensors = SensorLayout(self.model)
        self.substeps = round(DEVICE_PERIOD_S / float(self.model.opt.timestep))
        self.lock = threading.RLock()
        #: joint index (JOINT_NAMES) of each motor (ctrl order), and the motor of each joint.
        self.joint_of_motor = np.asarray(nao.ctrl_joint_idx)
        self.motor_of_joint = np.array(
            [
                ACTUATOR_NAMES.index(n if n != "RHipYawPitch" else "LHipYawPitch")
                for n in JOINT_NAMES
            ]
        )
        self._q_min = Q_MIN_RAD[self.joint_of_motor]
        self._q_max = Q_MAX_RAD[self.joint_of_motor]
        self.v_max_rad_s = V_MAX_RAD_S[self.joint_of_motor]
        self._kp = self.model.actuator_gainprm[:, 0].copy()
        self._torso = mj_id(self.model, mujoco.mjtObj.mjOBJ_BODY, "torso")
        self._sole_geoms = [
            mj_id(self.model, mujoco.mjtObj.mjOBJ_GEOM, SOLE_GEOMS[s]) for s in ("left", "right")
        ]
        stand = nao.stand_joints_rad()
        self.stand_motor_rad = stand[self.joint_of_motor]
        crouch = stand.copy()
        for name, value in CROUCH_RAD.items():
            crouch[JOINT_NAMES.index(name)] = value
        self.crouch_motor_rad = crouch[self.joint_of_motor]
        self._build_key_lists()
        #: setAngles calls accepted (never reset: a test counts commands across resets).
        self.set_angles_calls = 0
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Standing in ``stand`` (settled for 0.2 s), awake, full stiffness, no fall or fault,
        battery 90 %."""
        with self.lock:
            m, d = self.model, self.data
            mujoco.mj_resetDataKeyframe(m, d, mj_id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEYFRAME))
            nu = m.nu
            self.command_rad = self.stand_motor_rad.copy()
            self.target_rad = self.command_rad.copy()
            self.speed_rad_s = 0.1 * self.v_max_rad_s
            self.stiffness = np.ones(nu)
            self.temperature_status = np.zeros(N_JOINTS, dtype=int)
            self.battery_charge = 0.9
            self.awake = True
            self.falling = False
            self.fallen = False
            self.fall_manager_enabled = True
            self._fall_start_s = math.nan
            self._rest_since_s = math.nan
            self._push_until_s = -math.inf
            d.ctrl[:] = self.command_rad
            self._apply_stiffness()
            mujoco.mj_forward(m, d)
            for _ in range(_SETTLE_CYCLES):  # feet loaded, sensors steady before anyone reads
                self.cycle()

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def torso_height_m(self) -> float:
        """Height of the torso origin above the floor (ground truth, not a NAO sensor)."""
        with self.lock:
            return float(self.data.xpos[self._torso][2])

    def effective_stiffness(self) -> np.ndarray:
        """(23,) stiffness per motor after the temperature caps."""
        cap = np.array(TEMPERATURE_STIFFNESS_CAP)[self.temperature_status[self.joint_of_motor]]
        return np.minimum(self.stiffness, cap)

    def _apply_stiffness(self) -> None:
        set_servo_stiffness(self.model, self._kp, self.effective_stiffness())

    # -- commands (already validated by the services) ------------------------------------------
    def set_targets(self, motor_rad: dict[int, float], fraction: float) -> None:
        """New targets (clipped to the joint limits) and speeds for the given motors (one
        accepted ``setAngles``)."""
        with self.lock:
            self.set_angles_calls += 1
            for motor, angle in motor_rad.items():
                self.target_rad[motor] = min(max(angle, self._q_min[motor]), self._q_max[motor])
                self.speed_rad_s[motor] = fraction * self.v_max_rad_s[motor]

    def move_to(self, motor_rad: np.ndarray, duration_s: float) -> None:
        """Targets (23,) for every motor, with speeds that make all arrive after ``duration_s``
        (a straight line in joint space, as ALMotion's posture changes)."""
        with self.lock:
            target = np.clip(motor_rad, self._q_min, self._q_max)
            self.target_rad[:] = target
            self.speed_rad_s[:] = np.abs(target - self.command_rad) / duration_s + 1e-6

    def set_stiffnesses(self, motor_value: dict[int, float]) -> None:
        """Stiffness 0..1 (clipped) of the given motors, applied at once."""
        with self.lock:
            for motor, value in motor_value.items():
                self.stiffness[motor] = min(max(value, 0.0), 1.0)
            self._apply_stiffness()

    def angles(self, joints: list[int], use_sensors: bool) -> list[float]:
        """Measured (encoders) or commanded angles of the given joints, rad."""
        with self.lock:
            if use_sensors:
                q = self.sensors.q_rad(self.data)
                return [float(q[j]) for j in joints]
            return [float(self.command_rad[self.motor_of_joint[j]]) for j in joints]

    def stiffnesses(self, joints: list[int]) -> list[float]:
        with self.lock:
            s = self.effective_stiffness()
            return [float(s[self.motor_of_joint[j]]) for j in joints]

    def reached(self, tolerance_rad: float = 1e-3) -> bool:
        """Every stiff motor's command is at its target."""
        with self.lock:
            stiff = self.effective_stiffness() > 0.0
            return bool(np.all(np.abs(self.command_rad - self.target_rad)[stiff] <= tolerance_rad))

    # -- faults (for tests and rehearsals) -----------------------------------------------------
    def set_temperature_status(self, joint: int, status: int) -> None:
        """Force a joint's temperature status 0..3 (the shared HipYawPitch motor: both joints)."""
        with self.lock:
            motor = self.motor_of_joint[joint]
            for j in np.flatnonzero(self.motor_of_joint == motor):
                self.temperature_status[j] = status
            self._apply_stiffness()

    def set_battery_charge(self, charge: float) -> None:
        with self.lock:
            self.battery_charge = charge

    def push(self, force_world_n: tuple[float, float, float], duration_s: float) -> None:
        """A constant force on the torso for ``duration_s`` of simulated time."""
        with self.lock:
            self.data.xfrc_applied[self._torso, :3] = force_world_n
            self._push_until_s = self.time_s + duration_s

    # -- the device loop -----------------------------------------------------------------------
    def cycle(self) -> None:
        """One 10 ms device cycle (module docstring)."""
        with self.lock:
            m, d = self.model, self.data
            q_motor = self.sensors.q_rad(d)[self.joint_of_motor]
            limp = self.effective_stiffness() <= 0.0
            self.command_rad[limp] = q_motor[limp]
            self.target_rad[limp] = q_motor[limp]
            step = self.speed_rad_s * DEVICE_PERIOD_S
            self.command_rad += np.clip(self.target_rad - self.command_rad, -step, step)
            d.ctrl[:] = self.command_rad
            if self.time_s >= self._push_until_s:
                d.xfrc_applied[self._torso, :3] = 0.0
            mujoco.mj_step(m, d, nstep=self.substeps)
            mujoco.mj_forward(m, d)
            self._fall_manager()
            self._publish()

    def run(self, stop: threading.Event, on_cycle=None) -> None:
        """Run :meth:`cycle` every 10 ms of wall time until ``stop`` is set.

        A cycle that starts more than 0.1 s late restarts the schedule from now (the simulation
        then lags the wall clock instead of bunching cycles up). ``on_cycle`` (e.g. a viewer's
        sync) is called after each cycle, outside the lock.
        """
        next_s = time.monotonic()
        while not stop.is_set():
            self.cycle()
            if on_cycle is not None:
                on_cycle()
            next_s += DEVICE_PERIOD_S
            now = time.monotonic()
            if now - next_s > 0.1:
                next_s = now
            elif next_s > now:
                stop.wait(next_s - now)

    def _fall_manager(self) -> None:
        t = self.time_s
        if self.falling:
            gyro = float(np.linalg.norm(self.sensors.gyro_rad_s(self.data)))
            if gyro < FALL_REST_GYRO_RAD_S:
                if math.isnan(self._rest_since_s):
                    self._rest_since_s = t
            else:
                self._rest_since_s = math.nan
            rested = not math.isnan(self._rest_since_s) and t - self._rest_since_s >= FALL_REST_S
            if rested or t - self._fall_start_s >= FALL_TIMEOUT_S:
                self.falling = False
                self.fallen = True
            return
        if not self.fall_manager_enabled or self.fallen or not self.awake:
            return
        if self._tipping():
            self.falling = True
            self.awake = False
            self._fall_start_s = t
            self._rest_since_s = math.nan
            self.stiffness[:] = 0.0
            self._apply_stiffness()

    def _tipping(self) -> bool:
        d = self.data
        w, x, y, z = self.sensors.torso_quat_wxyz(d)
        if 1.0 - 2.0 * (x * x + y * y) < math.cos(FALL_TILT_RAD):
            return True
        corners = np.vstack([sole_corners_xy(self.model, d, g) for g in self._sole_geoms])
        com_xy = d.subtree_com[self._torso, 0:2]
        return bool(SupportPolygon(corners).signed_distance(com_xy) < -FALL_COM_MARGIN_M)

    # -- ALMemory ------------------------------------------------------------------------------
    def _build_key_lists(self) -> None:
        self._position_keys = [keys.joint_key(j, keys.POSITION_SENSOR) for j in JOINT_NAMES]
        self._actuator_keys = [keys.joint_key(j, keys.POSITION_ACTUATOR) for j in JOINT_NAMES]
        self._hardness_keys = [keys.joint_key(j, keys.HARDNESS_ACTUATOR) for j in JOINT_NAMES]
        self._temp_keys = [keys.joint_key(j, keys.TEMPERATURE_VALUE) for j in JOINT_NAMES]
        self._status_keys = [keys.joint_key(j, keys.TEMPERATURE_STATUS) for j in JOINT_NAMES]
        self._dcm_time_offset_ms = 1_000_000

    def _publish(self) -> None:
        d, s = self.data, self.sensors
        mem: dict[str, object] = {}
        mem.update(_zip(self._position_keys, s.q_rad(d).tolist()))
        mem.update(_zip(self._actuator_keys, self.command_rad[self.motor_of_joint].tolist()))
        hardness = self.effective_stiffness()[self.motor_of_joint]
        mem.update(_zip(self._hardness_keys, hardness.tolist()))
        status = self.temperature_status.tolist()
        mem.update(_zip(self._status_keys, status))
        mem.update(_zip(self._temp_keys, [TEMPERATURE_C[k] for k in status]))
        mem.update(_zip(keys.IMU_ANGLE_KEYS, _roll_pitch_yaw(s.torso_quat_wxyz(d))))
        mem.update(_zip(keys.GYRO_KEYS, s.gyro_rad_s(d).tolist()))
        mem.update(_zip(keys.ACCEL_KEYS, (keys.ACCEL_SIGN * s.accel_m_s2(d)).tolist()))
        for side in ("left", "right"):
            kg = s.fsr_n(d, side) / keys.G_M_S2
            mem.update(_zip(keys.FSR_KEYS[side], kg.tolist()))
            mem[keys.FSR_TOTAL_KEYS[side]] = float(kg.sum())
        mem[keys.BATTERY_CHARGE_KEY] = float(self.battery_charge)
        mem[keys.FALLING_KEY] = self.falling
        mem[keys.FALLING_KEY_OLD] = self.falling
        mem[keys.HAS_FALLEN_KEY] = self.fallen
        mem[keys.DCM_TIME_KEY] = self._dcm_time_offset_ms + int(round(d.time * 1000.0))
        self._memory = mem  # replaced whole: readers never see a half-built view

    def memory(self) -> dict[str, object]:
        """The ALMemory view of the last cycle (key -> float, int or bool); do not modify."""
        return self._memory


def _zip(names, values) -> zip:
    return zip(names, values, strict=True)


def _roll_pitch_yaw(quat_wxyz: np.ndarray) -> list[float]:
    """AngleX, AngleY, AngleZ of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, rad."""
    w, x, y, z = (float(c) for c in quat_wxyz)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return [roll, pitch, yaw]
