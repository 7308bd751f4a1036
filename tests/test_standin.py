"""The stand-in NAO, driven over real libqi from this process as a client drives a robot.

One ``nao-imitate standin`` process serves the whole module (fixture ``standin``); every test
starts from ``StandIn.reset()`` (standing, awake, no fault).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import qi

from nao_imitation_env.robot import almemory as keys
from nao_imitation_env.robot.constants import (
    HIP_YAW_PITCH_PAIR,
    JOINT_NAMES,
    TOTAL_MASS_KG,
    V_MAX_RAD_S,
)
from nao_imitation_env.standin.process import PROJECT_ROOT, StandinProcess

HEAD_YAW_CMD = keys.joint_key("HeadYaw", keys.POSITION_ACTUATOR)
HEAD_YAW_POS = keys.joint_key("HeadYaw", keys.POSITION_SENSOR)


def wait_for(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_set_angles_moves_at_fraction_of_max_speed_in_robot_time(standin_robot):
    motion, memory, _ = standin_robot
    motion.setAngles("HeadYaw", 1.0, 0.2)
    time.sleep(0.1)
    a0, t0 = memory.getListData([HEAD_YAW_CMD, keys.DCM_TIME_KEY])
    time.sleep(0.2)
    a1, t1 = memory.getListData([HEAD_YAW_CMD, keys.DCM_TIME_KEY])
    assert a0 > 0.0 and a1 < 1.0, "still on the way"
    speed = (a1 - a0) / ((t1 - t0) / 1000.0)
    assert speed == pytest.approx(0.2 * V_MAX_RAD_S[0], rel=0.06)
    assert wait_for(lambda: abs(motion.getAngles(["HeadYaw"], True)[0] - 1.0) < 0.02)
    # A new call replaces the target: back to 0 at full speed.
    motion.setAngles(["HeadYaw"], [0.0], 1.0)
    assert wait_for(lambda: abs(memory.getData(HEAD_YAW_POS)) < 0.02, 2.0)


def test_targets_outside_the_range_are_clipped(standin_robot):
    motion, _, _ = standin_robot
    motion.setAngles("HeadPitch", 3.0, 1.0)
    assert wait_for(lambda: motion.getAngles("HeadPitch", False)[0] == pytest.approx(0.514872))


def test_hip_yaw_pitch_is_one_motor_and_the_left_one_wins(standin_robot):
    motion, _, _ = standin_robot
    motion.setAngles(["RHipYawPitch", "LHipYawPitch"], [-0.2, -0.1], 0.5)
    time.sleep(0.4)
    left, right = motion.getAngles(["LHipYawPitch", "RHipYawPitch"], False)
    assert left == right == pytest.approx(-0.1)
    motion.setAngles("RHipYawPitch", -0.05, 0.5)
    time.sleep(0.3)
    assert motion.getAngles(["LHipYawPitch"], False)[0] == pytest.approx(-0.05)


def test_chains_name_their_joints(standin_robot):
    motion, _, _ = standin_robot
    assert motion.getJointNames("LArm") == list(JOINT_NAMES[2:7])
    assert len(motion.getAngles("Body", True)) == 24
    motion.setStiffnesses("Head", 0.5)
    assert motion.getStiffnesses("Head") == [0.5, 0.5]
    assert motion.getStiffnesses("LLeg") == [1.0] * 6


@pytest.mark.parametrize(
    "names, angles, fraction, message",
    [
        (["HeadYaw", "Foo"], [0.5, 0.1], 0.5, "unknown joint name 'Foo'"),
        ("LArm", [0.1, 0.2], 0.5, "lengths must match"),
        (["HeadYaw", "HeadPitch"], [0.5], 0.5, "lengths must match"),
        (["HeadYaw"], [math.nan], 0.5, "not finite"),
        (["HeadYaw"], [math.inf], 0.5, "not finite"),
        (["HeadYaw"], [True], 0.5, "must be a number"),
        (["HeadYaw"], [[0.5]], 0.5, "must be a number"),
        (["HeadYaw"], [0.5], 0.0, "fractionMaxSpeed"),
        (["HeadYaw"], [0.5], 1.5, "fractionMaxSpeed"),
        (["HeadYaw"], [0.5], math.nan, "not finite"),
        ([], [], 0.5, "names"),
    ],
)
def test_invalid_set_angles_is_refused_and_changes_nothing(
    standin_robot, names, angles, fraction, message
):
    motion, memory, _ = standin_robot
    with pytest.raises(RuntimeError, match=message):
        motion.setAngles(names, angles, fraction)
    time.sleep(0.05)
    assert memory.getData(HEAD_YAW_CMD) == pytest.approx(0.0, abs=1e-9)


def test_numpy_values_are_rejected(standin_robot):
    motion, memory, _ = standin_robot
    for angles in (np.array([0.5]), [np.float64(0.5)]):
        with pytest.raises(RuntimeError):
            motion.setAngles(["HeadYaw"], angles, 0.5)
    assert memory.getData(HEAD_YAW_CMD) == pytest.approx(0.0, abs=1e-9)


def _all_sensor_keys() -> list[str]:
    out = [keys.joint_key(j, q) for j in JOINT_NAMES for q in (
        keys.POSITION_SENSOR, keys.POSITION_ACTUATOR, keys.HARDNESS_ACTUATOR,
        keys.TEMPERATURE_VALUE, keys.TEMPERATURE_STATUS)]  # fmt: skip
    out += [*keys.IMU_ANGLE_KEYS, *keys.GYRO_KEYS, *keys.ACCEL_KEYS]
    out += [*keys.FSR_KEYS["left"], *keys.FSR_KEYS["right"], *keys.FSR_TOTAL_KEYS.values()]
    out += [keys.BATTERY_CHARGE_KEY, keys.FALLING_KEY, keys.HAS_FALLEN_KEY, keys.DCM_TIME_KEY]
    return out


def test_get_list_data_answers_the_real_keys_with_standing_values(standin_robot):
    _, memory, _ = standin_robot
    names = _all_sensor_keys()
    values = dict(zip(names, memory.getListData(names), strict=True))
    acc = [values[k] for k in keys.ACCEL_KEYS]
    assert acc[2] == pytest.approx(keys.ACCEL_SIGN * 9.81, abs=0.2)
    assert abs(acc[0]) < 0.5 and abs(acc[1]) < 0.5
    assert all(abs(values[k]) < 0.05 for k in keys.IMU_ANGLE_KEYS[:2])
    feet_kg = sum(values[k] for k in keys.FSR_TOTAL_KEYS.values())
    assert feet_kg == pytest.approx(TOTAL_MASS_KG, rel=0.05)
    left = sum(values[k] for k in keys.FSR_KEYS["left"])
    assert left == pytest.approx(values[keys.FSR_TOTAL_KEYS["left"]])
    assert values[keys.FALLING_KEY] is False and values[keys.HAS_FALLEN_KEY] is False
    assert all(values[keys.joint_key(j, keys.HARDNESS_ACTUATOR)] == 1.0 for j in JOINT_NAMES)
    assert all(values[keys.joint_key(j, keys.TEMPERATURE_STATUS)] == 0 for j in JOINT_NAMES)
    assert 0.0 < values[keys.BATTERY_CHARGE_KEY] <= 1.0
    t0 = values[keys.DCM_TIME_KEY]
    time.sleep(0.2)
    assert memory.getData(keys.DCM_TIME_KEY) - t0 >= 100  # ms: the device loop runs


def test_an_unknown_key_is_an_error_naming_it(standin_robot):
    _, memory, _ = standin_robot
    with pytest.raises(RuntimeError, match="Device/SubDeviceList/Nose"):
        memory.getData("Device/SubDeviceList/Nose/Sensor/Value")
    with pytest.raises(RuntimeError, match="NoSuchKey"):
        memory.getListData([keys.BATTERY_CHARGE_KEY, "NoSuchKey"])


def test_stiffness_zero_is_limp_and_the_fall_manager_reports_the_fall(standin_robot):
    motion, memory, standin = standin_robot
    motion.setStiffnesses("Body", 0.0)
    motion.setAngles("HeadYaw", 1.0, 1.0)  # a limp joint does not follow
    assert wait_for(lambda: memory.getData(keys.FALLING_KEY), 3.0)
    assert abs(memory.getData(HEAD_YAW_POS)) < 0.3
    assert not motion.robotIsWakeUp()
    assert wait_for(lambda: memory.getData(keys.HAS_FALLEN_KEY), 4.0)
    assert standin.torsoHeight() < 0.2
    assert motion.getStiffnesses("Body") == [0.0] * 24


def test_a_push_makes_a_stiff_robot_fall_and_the_fall_manager_cuts_stiffness(standin_robot):
    motion, memory, standin = standin_robot
    standin.push(25.0, 0.0, 0.0, 0.3)
    assert wait_for(lambda: memory.getData(keys.FALLING_KEY), 3.0)
    assert motion.getStiffnesses("Body") == [0.0] * 24


def test_rest_crouches_limp_without_a_fall_and_wake_up_stands_again(standin_robot):
    motion, memory, standin = standin_robot
    assert motion.robotIsWakeUp()
    motion.rest()
    assert not motion.robotIsWakeUp()
    assert motion.getStiffnesses("Body") == [0.0] * 24
    time.sleep(0.5)
    assert 0.15 < standin.torsoHeight() < 0.26
    assert memory.getListData([keys.FALLING_KEY, keys.HAS_FALLEN_KEY]) == [False, False]
    motion.wakeUp()
    assert motion.robotIsWakeUp()
    assert motion.getStiffnesses("Body") == [1.0] * 24
    assert standin.torsoHeight() == pytest.approx(0.33, abs=0.01)


def test_temperature_status_caps_stiffness(standin_robot):
    motion, memory, standin = standin_robot
    standin.setTemperatureStatus("LKneePitch", 2)
    assert motion.getStiffnesses(["LKneePitch"]) == [pytest.approx(0.7)]
    standin.setTemperatureStatus("RHipYawPitch", 3)  # the shared motor: both joints
    status_keys = [keys.joint_key(j, keys.TEMPERATURE_STATUS) for j in HIP_YAW_PITCH_PAIR]
    assert wait_for(lambda: memory.getListData(status_keys) == [3, 3], 1.0)  # next device cycle
    assert motion.getStiffnesses(["LHipYawPitch"]) == [0.0]
    with pytest.raises(RuntimeError, match="0..3"):
        standin.setTemperatureStatus("LKneePitch", 4)


def test_sigterm_stops_the_stand_in_cleanly_and_libqi_stays_quiet():
    process = StandinProcess().start()
    client = qi.Session()
    client.connect(process.url)
    assert client.service("ALMotion").robotIsWakeUp()
    client.close()
    assert process.stop() == 0
    assert process.stdout == "standin: stopped\n"
    assert process.stderr == ""


def test_a_port_in_use_is_one_clear_error_line(standin):
    port = standin.url.rsplit(":", 1)[1]
    result = subprocess.run(
        [sys.executable, "-m", "nao_imitation_env.cli", "standin", "--port", port],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, PYTHONPATH=str(PROJECT_ROOT)),
    )
    assert result.returncode == 1
    assert result.stderr == (
        f"nao-imitate standin: error: cannot listen on tcp://127.0.0.1:{port}: "
        "Address already in use\n"
    )
