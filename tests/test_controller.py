"""The controller on bad input: it keeps running, and what it sends stays safe.

Real components throughout (pinocchio, piqp, the retargeter, the bundled synthetic take); the
robot is the kinematic one (it is where the plan says) unless a test says otherwise.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import PROJECT_ROOT

from nao_imitation_env.control.controller import Controller
from nao_imitation_env.control.kinematic import KinematicRobot
from nao_imitation_env.control.safety import command_within_limits
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.source import TakeSource
from nao_imitation_env.robot.model import NaoModel

TAKE = PROJECT_ROOT / "mocap" / "demo" / "left_arm_raise.mvnx"


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def _start(nao: NaoModel):
    controller = Controller(nao)
    robot = KinematicRobot(nao)
    controller.reset(robot.state(nao.stand_q(), 0.0))
    return controller, robot, TakeSource(read_mvnx(TAKE))


def _run(controller, robot, frames, t0=0.0, corrupt_state=None):
    """Step through (time, frame) pairs; returns the commands sent."""
    q = controller.q_plan
    previous = controller.safety.last_command_rad
    commands = []
    for t, frame in frames:
        state = robot.state(q, t)
        if corrupt_state is not None:
            state = corrupt_state(state)
        command = controller.step(frame, state)
        assert command_within_limits(command.q_cmd_rad, previous, controller.dt_s)
        previous = command.q_cmd_rad
        commands.append(command.q_cmd_rad)
        q = controller.last.q_plan
    return np.array(commands)


def test_nan_frames_are_held_and_commands_stay_safe(nao):
    controller, robot, source = _start(nao)
    dt = controller.dt_s
    good = [(k * dt, source.latest(k * dt)) for k in range(100)]
    _run(controller, robot, good)
    held = controller.last.hands_target_world_m.copy()
    bad = []
    for k in range(100, 130):
        frame = source.latest(k * dt)
        positions = frame.positions_world_m.copy()
        positions[5] = np.nan
        bad.append((k * dt, dataclasses.replace(frame, positions_world_m=positions)))
    commands = _run(controller, robot, bad)
    assert np.all(np.isfinite(commands))
    # The last valid targets are held while the frames are rejected.
    assert np.allclose(controller.last.hands_target_world_m, held, atol=1e-9)
    assert controller.retargeter.rejected_frames == 30


def test_nan_measurements_do_not_break_the_loop(nao):
    controller, robot, source = _start(nao)
    dt = controller.dt_s

    def corrupt(state):
        return dataclasses.replace(
            state,
            torso_quat_wxyz=np.full(4, np.nan),
            fsr_left_n=np.full(4, np.nan),
            fsr_right_n=np.array([np.inf, -5.0, np.nan, 1e9]),
        )

    commands = _run(
        controller,
        robot,
        [(k * dt, source.latest(k * dt)) for k in range(80)],
        corrupt_state=corrupt,
    )
    assert np.all(np.isfinite(commands))
    assert not controller.last.tipping


def test_lost_stream_goes_back_to_stand_within_limits(nao):
    controller, robot, source = _start(nao)
    dt = controller.dt_s
    _run(controller, robot, [(k * dt, source.latest(k * dt)) for k in range(150)])
    raised = controller.safety.last_command_rad
    stand = nao.stand_joints_rad()
    assert np.abs(raised - stand).max() > 0.3, "the arm is up before the stream is lost"
    # No new frame for 16 s: the same frame again and again, then nothing at all.
    last = source.latest(149 * dt)
    frames = [(k * dt, last if k < 200 else None) for k in range(150, 950)]
    commands = _run(controller, robot, frames)
    assert controller.safety.stale
    distance = np.abs(commands - stand).max(axis=1)
    assert np.all(np.diff(distance[100:]) <= 1e-12), "it moves steadily back to stand"
    assert distance[-1] < 1e-6


def test_measured_tipping_suspends_imitation(nao):
    controller, robot, source = _start(nao)
    dt = controller.dt_s
    _run(controller, robot, [(k * dt, source.latest(k * dt)) for k in range(20)])
    tilt = math.radians(40.0)
    tipped = np.array([math.cos(tilt / 2), 0.0, math.sin(tilt / 2), 0.0])

    def corrupt(state):
        return dataclasses.replace(state, torso_quat_wxyz=tipped)

    before = controller.safety.last_command_rad
    commands = _run(
        controller,
        robot,
        [(k * dt, source.latest(k * dt)) for k in range(20, 60)],
        corrupt_state=corrupt,
    )
    assert controller.last.tipping
    # Imitation stopped: the command no longer follows the raising arm, it holds.
    assert np.abs(commands[-1] - before).max() < 1e-6


def test_arm_commands_lead_the_plan_by_the_servo_lag_and_the_plan_ignores_the_lead(nao):
    """``servo_lead_s``: the arm and head commands are the plan plus tau times its velocity
    (over two ticks); the legs get the plan itself, and the plan is the same as without the lead
    (the lead never feeds back into it)."""
    from nao_imitation_env.control.controller import ControllerConfig
    from nao_imitation_env.control.nao_stack import LEG_JOINTS
    from nao_imitation_env.robot.constants import JOINT_NAMES, V_MAX_RAD_S

    take = read_mvnx(PROJECT_ROOT / "mocap" / "demo" / "arm_swings_slow.mvnx")
    runs = {}
    for lead_s in (0.0, 0.05):
        config = ControllerConfig(servo_lead_s=lead_s, servo_stiffness_nm_per_rad=None)
        controller = Controller(nao, config)
        robot = KinematicRobot(nao)
        controller.reset(robot.state(nao.stand_q(), 0.0))
        source = TakeSource(take)
        plans, commands = [], []
        q = controller.q_plan
        for k in range(150):  # 3 s: engagement, then the swings
            t = k * controller.dt_s
            commands.append(controller.step(source.latest(t), robot.state(q, t)).q_cmd_rad)
            q = controller.last.q_plan
            plans.append(controller.last.q_plan_rad)
        runs[lead_s] = np.array(plans), np.array(commands)
    plan0, command0 = runs[0.0]
    plan, command = runs[0.05]
    np.testing.assert_allclose(plan, plan0, atol=1e-9)
    np.testing.assert_allclose(command0, plan0, atol=1e-9)  # no lead: the plan is sent
    legs = np.array([n in LEG_JOINTS for n in JOINT_NAMES])
    np.testing.assert_allclose(command[:, legs], plan[:, legs], atol=1e-9)
    # The plan's velocity over the last two ticks (a plan alternating tick to tick is not led).
    velocity = (plan[2:] - plan[:-2]) / 0.04
    safety = controller.safety
    expected = np.clip(plan[2:] + 0.05 * velocity, safety.q_lo_rad, safety.q_hi_rad)
    # Where the led command stays within the rate limit, it is exactly that (in the box).
    free = np.abs(command[2:] - command[1:-1]) < 0.999 * V_MAX_RAD_S * 0.02
    arms = ~legs
    sel = free[:, arms]
    np.testing.assert_allclose(command[2:, arms][sel], expected[:, arms][sel], atol=1e-9)
    shoulder = JOINT_NAMES.index("LShoulderPitch")
    assert np.abs(command[:, shoulder] - plan[:, shoulder]).max() > 0.02  # it does lead


@pytest.mark.parametrize("speed", [1.0, 2.0])
def test_a_landing_foot_becomes_a_support_foot_only_once_it_is_down(nao, speed):
    """The kick played fast: the human's foot is down before the robot's. The support polygon
    must not include the robot's foot (double support) while that foot is still in the air."""
    from nao_imitation_env.control.offline import retarget_offline

    take = read_mvnx(PROJECT_ROOT / "mocap" / "demo" / "kick.mvnx")
    result = retarget_offline(take, speed=speed, nao_model=nao)
    support = result.support
    assert (support == 1).any() and (support[-1] == 0)  # it stood on the left foot, then both
    double = support == 0
    sole_height_mm = 1000 * result.soles[:, :, 2].max(axis=1)
    assert sole_height_mm[double].max() < 2.5


def test_a_rolled_torso_does_not_press_a_knee_onto_its_bound(real_takes_dir, nao):
    """bending_down: the person's pelvis rolls while bending. The base-height cap accounts for
    the lower hip, so no stance knee is held at ``knee_min_rad`` and the legs' plan is smooth
    (the hips alternated between their velocity limits every tick before)."""
    from nao_imitation_env.control.offline import retarget_offline
    from nao_imitation_env.robot.constants import JOINT_NAMES

    result = retarget_offline(read_mvnx(real_takes_dir / "bending_down.mvnx"), nao_model=nao)
    legs = [JOINT_NAMES.index(f"{s}{j}") for s in "LR" for j in ("HipPitch", "KneePitch")]
    second_difference = np.abs(np.diff(result.q_joints[:, legs], 2, axis=0))
    assert np.percentile(second_difference, 95) < 0.03  # rad per tick^2 (it was 0.18)
    assert result.limit_violations == 0


def test_the_gravity_term_splits_the_load_by_where_the_com_stands_between_the_feet(nao):
    """Eq. (2) of ``control/servo.py``: the stance soles' static wrenches balance gravity, and
    with moments priced at a few cm the normal forces divide as the CoM stands between the sole
    centres (the lever rule); the plain minimum norm divides them about evenly."""
    import pinocchio as pin

    from nao_imitation_env.control.nao_stack import LEG_JOINTS
    from nao_imitation_env.control.servo import ServoFeedforward
    from nao_imitation_env.hqp.state import KinematicState
    from nao_imitation_env.robot.constants import JOINT_NAMES, SOLE_SITES

    soles = [nao.pin_frame_id(s) for s in SOLE_SITES.values()]
    q = nao.stand_q()
    for name, angle in (("LShoulderRoll", 1.3), ("RShoulderRoll", 0.3), ("LShoulderPitch", 0.0)):
        q[nao.pin_q_idx[JOINT_NAMES.index(name)]] = angle  # the left arm out: the CoM moves left
    state = KinematicState(nao.pin_model)
    state.update(q)
    data = nao.pin_model.createData()
    com = pin.centerOfMass(nao.pin_model, data, q)
    pin.framesForwardKinematics(nao.pin_model, data, q)
    left, right = (data.oMf[f].translation for f in soles)
    axis = (right - left)[:2] / np.linalg.norm((right - left)[:2])
    lever_right = float((com - left)[:2] @ axis) / float(np.linalg.norm((right - left)[:2]))
    assert 0.2 < lever_right < 0.45  # off the middle, towards the left foot

    shares = {}
    for length_m in (0.02, 1.0):
        servo = ServoFeedforward(
            nao.pin_model, nao.pin_v_idx, soles, LEG_JOINTS, (60.0, 21.1), 0.0, 0.02, length_m
        )
        wrench, jac, g = servo.contact_wrenches(state, (True, True))
        np.testing.assert_allclose(jac[:, :6].T @ wrench, g[:6], atol=1e-9)  # statics
        shares[length_m] = wrench[8] / (wrench[2] + wrench[8])
        one = servo.contact_wrenches(state, (True, False))[0]
        np.testing.assert_allclose(one[2], g[2], rtol=1e-9)  # one sole carries all
    assert shares[0.02] == pytest.approx(lever_right, abs=0.03)
    assert abs(shares[1.0] - 0.5) < abs(shares[0.02] - 0.5) / 3
    with pytest.raises(ValueError, match="moment_length_m"):
        ServoFeedforward(nao.pin_model, nao.pin_v_idx, soles, LEG_JOINTS, None, 0.0, 0.02, 0.0)
