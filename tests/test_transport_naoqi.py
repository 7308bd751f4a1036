"""NaoqiTransport against the stand-in NAO in another process, over real libqi on loopback.

The module's stand-in (fixture ``standin``) is reset before each test through its ``StandIn``
service; the tests that kill a robot start their own.
"""

from __future__ import annotations

import socket
import sys
import threading
import time

import numpy as np
import pytest

from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.robot import almemory as keys
from nao_imitation_env.robot.constants import (
    JOINT_NAMES,
    TOTAL_MASS_KG,
    V_MAX_RAD_S,
)
from nao_imitation_env.standin.process import StandinProcess
from nao_imitation_env.transport.naoqi import (
    NaoqiTransport,
    RobotCommandError,
    RobotConnectionError,
    RobotDisconnectedError,
    RobotFaultError,
    RobotFellError,
)

HEAD_YAW = JOINT_NAMES.index("HeadYaw")


@pytest.fixture()
def transport(standin, standin_robot):
    t = NaoqiTransport(standin.url, stiffness_ramp_s=0.1)
    t.connect()
    yield t
    t.close()


def run_ticks(transport: NaoqiTransport, q_cmd: np.ndarray, ticks: int):
    state = None
    for _ in range(ticks):
        state = transport.read_state()
        transport.send(JointCommand(state.time_s, q_cmd))
        time.sleep(transport.control_period_s)
    return state


def test_read_state_is_shaped_like_robot_state_with_standing_values(transport):
    state = transport.read_state()
    assert state.q_rad.shape == (24,) and state.dq_rad_s is None
    assert state.torso_quat_wxyz.shape == (4,)
    assert np.linalg.norm(state.torso_quat_wxyz) == pytest.approx(1.0)
    assert abs(state.torso_quat_wxyz[0]) > 0.999  # upright, facing forward
    assert state.accel_torso_m_s2[2] == pytest.approx(9.81, abs=0.2)  # specific force: +g
    assert np.linalg.norm(state.gyro_torso_rad_s) < 0.05
    weight_n = state.fsr_left_n.sum() + state.fsr_right_n.sum()
    assert weight_n == pytest.approx(TOTAL_MASS_KG * 9.81, rel=0.05)
    assert state.fsr_left_n.sum() == pytest.approx(state.fsr_right_n.sum(), rel=0.1)
    assert state.q_rad[JOINT_NAMES.index("LKneePitch")] == pytest.approx(0.4, abs=0.02)
    assert state.time_s == pytest.approx(time.monotonic(), abs=0.5)
    assert transport.warnings == []


def test_send_moves_the_robot_within_its_speed(transport, standin_robot):
    motion, _, standin = standin_robot
    before = standin.setAnglesCount()
    state = transport.read_state()
    q = state.q_rad.copy()
    step = 0.5 * V_MAX_RAD_S[HEAD_YAW] * transport.control_period_s
    for k in range(1, 40):
        q[HEAD_YAW] = min(0.6, k * step)
        transport.send(JointCommand(time.monotonic(), q))
        transport.read_state()
        time.sleep(transport.control_period_s)
    state = run_ticks(transport, q, 20)
    assert state.q_rad[HEAD_YAW] == pytest.approx(0.6, abs=0.02)
    assert motion.getAngles("HeadYaw", False)[0] == pytest.approx(0.6, abs=1e-6)
    assert standin.setAnglesCount() - before == 39 + 20  # one setAngles per tick
    assert transport.wait_next_tick() == pytest.approx(time.monotonic(), abs=0.05)


def test_connect_wakes_a_resting_robot_and_close_puts_it_to_rest(standin, standin_robot):
    motion, _, _ = standin_robot
    motion.rest()
    assert not motion.robotIsWakeUp()
    transport = NaoqiTransport(standin.url, stiffness_ramp_s=0.1)
    transport.connect()
    assert motion.robotIsWakeUp()
    assert motion.getStiffnesses("Body") == [1.0] * 24
    sentence = transport.close()
    assert "rest" in sentence and "stiffness off" in sentence
    assert not motion.robotIsWakeUp()
    assert motion.getStiffnesses("Body") == [0.0] * 24
    assert transport.close() == sentence  # twice: the same, nothing more done


def test_dry_run_reads_but_never_moves_or_stiffens(standin, standin_robot):
    motion, _, standin_service = standin_robot
    motion.setStiffnesses("Head", 0.4)
    before = standin_service.setAnglesCount()
    transport = NaoqiTransport(standin.url, dry_run=True)
    transport.connect()
    state = transport.read_state()
    q = state.q_rad.copy()
    q[HEAD_YAW] = 0.3
    run_ticks(transport, q, 10)
    assert standin_service.setAnglesCount() == before
    assert motion.getStiffnesses("Head") == [0.4, 0.4]
    assert abs(motion.getAngles("HeadYaw", True)[0]) < 1e-3
    sentence = transport.close()
    assert "dry run" in sentence
    assert motion.robotIsWakeUp()  # left as found


def test_a_command_that_is_not_finite_is_refused_and_nothing_is_sent(transport, standin_robot):
    _, _, standin = standin_robot
    before = standin.setAnglesCount()
    q = transport.read_state().q_rad.copy()
    q[3] = np.nan
    with pytest.raises(RobotCommandError, match="LShoulderRoll"):
        transport.send(JointCommand(0.0, q))
    with pytest.raises(RobotCommandError, match="shape"):
        transport.send(JointCommand(0.0, q[:23]))
    assert standin.setAnglesCount() == before


@pytest.mark.parametrize("url", ["tcp://127.0.0.1:1", "tcp://nosuchhost.invalid:9559"])
def test_nothing_listening_is_a_connection_error_naming_the_address(url):
    transport = NaoqiTransport(url)
    with pytest.raises(RobotConnectionError, match=url.replace(".", r"\.")):
        transport.connect()
    assert "never connected" in transport.close()


@pytest.mark.parametrize("url", ["192.168.1.12", "http://nao.local:9559", "tcp://nao"])
def test_a_malformed_address_is_refused_with_the_expected_form(url):
    with pytest.raises(RobotConnectionError, match="tcp://HOST:PORT"):
        NaoqiTransport(url)


def test_a_listener_that_never_answers_times_out():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        url = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        transport = NaoqiTransport(url, connect_timeout_s=1.0)
        t0 = time.monotonic()
        with pytest.raises(RobotConnectionError, match=r"no NAOqi answer .* within 1 s"):
            transport.connect()
        assert time.monotonic() - t0 < 5.0  # the bound on a wrong address


def test_killed_robot_is_noticed_within_half_a_second_and_nothing_hangs():
    with StandinProcess() as robot:
        transport = NaoqiTransport(robot.url, stiffness_ramp_s=0.1)
        transport.connect()
        q = transport.read_state().q_rad.copy()
        run_ticks(transport, q, 10)
        killed_at = []

        def kill() -> None:
            killed_at.append(time.monotonic())
            robot.kill()

        killer = threading.Timer(0.1, kill)
        killer.start()
        with pytest.raises(RobotDisconnectedError, match=robot.url):
            while True:
                transport.read_state()
                transport.send(JointCommand(0.0, q))
                time.sleep(transport.control_period_s)
        noticed = time.monotonic()
        killer.join()
        assert killed_at and noticed - killed_at[0] < 0.5
        transport.send(JointCommand(0.0, q))  # after the loss: ignored, no error, no hang
        sentence = transport.close()
        assert "lost" in sentence and "check it" in sentence
        assert transport.close() == sentence


def test_a_fall_raises_and_stops_every_further_command(transport, standin_robot):
    _, _, standin = standin_robot
    q = transport.read_state().q_rad.copy()
    run_ticks(transport, q, 5)
    standin.push(25.0, 0.0, 0.0, 0.3)
    with pytest.raises(RobotFellError, match="RobotIsFalling"):
        run_ticks(transport, q, 200)
    count = standin.setAnglesCount()
    for _ in range(5):
        transport.send(JointCommand(0.0, q))
    time.sleep(0.1)
    assert standin.setAnglesCount() == count
    with pytest.raises(RobotFellError):
        transport.read_state()
    assert "fell" in transport.close()


def test_a_robot_lying_on_the_floor_is_refused_at_connect(standin, standin_robot):
    motion, memory, _ = standin_robot
    motion.setStiffnesses("Body", 0.0)
    deadline = time.monotonic() + 5.0
    while not memory.getData(keys.HAS_FALLEN_KEY) and time.monotonic() < deadline:
        time.sleep(0.05)
    transport = NaoqiTransport(standin.url)
    with pytest.raises(RobotFellError, match="not upright"):
        transport.connect()
    assert "nothing was sent" in transport.close()


def test_hot_joint_warns_once_critical_joint_stops(transport, standin_robot):
    _, _, standin = standin_robot
    q = transport.read_state().q_rad.copy()
    standin.setTemperatureStatus("LKneePitch", 2)
    time.sleep(0.05)
    warnings = []
    for _ in range(12):  # two rounds of the 24 statuses, 4 a read
        transport.read_state()
        warnings += transport.warnings
    assert len(warnings) == 1 and "LKneePitch" in warnings[0]
    standin.setTemperatureStatus("RAnklePitch", 3)
    time.sleep(0.05)
    with pytest.raises(RobotFaultError, match="RAnklePitch"):
        for _ in range(6):
            transport.read_state()
    count = standin.setAnglesCount()
    transport.send(JointCommand(0.0, q))
    assert standin.setAnglesCount() == count
    assert "rest" in transport.close()


def test_a_critical_joint_is_refused_at_connect(standin, standin_robot):
    _, _, standin_service = standin_robot
    standin_service.setTemperatureStatus("HeadYaw", 3)
    time.sleep(0.05)
    transport = NaoqiTransport(standin.url)
    with pytest.raises(RobotFaultError, match="HeadYaw"):
        transport.connect()
    assert "nothing was sent" in transport.close()


def test_low_battery_warns(transport, standin_robot):
    _, _, standin = standin_robot
    standin.setBatteryCharge(0.15)
    time.sleep(0.05)
    transport.read_state()
    assert transport.warnings == ["battery low: 15 % charge"]
    transport.read_state()
    assert transport.warnings == []


def test_missing_qi_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "qi", None)
    with pytest.raises(NaoImitationError, match=r"pip install 'nao-imitation\[robot\]'"):
        NaoqiTransport("tcp://127.0.0.1:9559").connect()


def test_the_keys_read_per_tick_are_one_list(transport):
    # 24 encoders, 9 IMU values, 8 FSRs, battery, fall flags, 4 temperature statuses.
    assert len(transport.memory_keys) == 24 + 9 + 8 + 1 + 3 + 4
    assert {keys.FALLING_KEY, keys.HAS_FALLEN_KEY} <= set(transport.memory_keys)
