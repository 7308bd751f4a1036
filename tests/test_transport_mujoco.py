"""The MuJoCo transport keeps the Transport contract: NAO-shaped sensors, commands that move
joints, the coupled hip, seeded start offsets and pushes, and a ground truth for metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_imitation_env.control.safety import SafetyLayer, command_within_limits
from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot.constants import JOINT_NAMES, TOTAL_MASS_KG
from nao_imitation_env.transport.base import Transport
from nao_imitation_env.transport.mujoco_sim import (
    MujocoTransport,
    Perturbations,
    SensorNoise,
    SimCommandError,
)

G = 9.81
WEIGHT_N = TOTAL_MASS_KG * G  # 52.0 N


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def hold(sim: MujocoTransport, q_rad: np.ndarray, seconds: float) -> None:
    for _ in range(round(seconds / sim.control_period_s)):
        sim.send(JointCommand(sim.time_s, q_rad))
        sim.wait_next_tick()


def test_state_is_shaped_like_nao_sensors_and_agrees_with_the_physics(nao):
    sim = MujocoTransport(nao)
    for member in ("control_period_s", "read_state", "send", "wait_next_tick", "close"):
        assert hasattr(Transport, member) or member in Transport.__annotations__
        assert hasattr(sim, member), member
    hold(sim, nao.stand_joints_rad(), 1.0)
    state = sim.read_state()
    assert state.time_s == pytest.approx(1.0)
    assert state.q_rad.shape == (24,)
    assert state.torso_quat_wxyz.shape == (4,)
    assert state.gyro_torso_rad_s.shape == state.accel_torso_m_s2.shape == (3,)
    assert state.fsr_left_n.shape == state.fsr_right_n.shape == (4,)
    assert state.dq_rad_s is None  # NAO does not measure joint velocities
    # Encoders read the joint angles of the simulated state, in JOINT_NAMES order.
    np.testing.assert_allclose(state.q_rad, sim.data.qpos[nao.mj_qpos_idx], atol=1e-12)
    np.testing.assert_allclose(state.q_rad, nao.stand_joints_rad(), atol=0.01)
    # Standing still: upright torso, the accelerometer reads +g up, the gyro nothing.
    assert abs(state.torso_quat_wxyz[0]) > math.cos(math.radians(1.0) / 2)
    assert state.accel_torso_m_s2[2] == pytest.approx(G, abs=0.05)
    assert np.linalg.norm(state.accel_torso_m_s2[:2]) < 0.1
    assert np.linalg.norm(state.gyro_torso_rad_s) < 0.01
    # The FSRs carry the robot's weight, about half on each foot, every cell loaded.
    left, right = state.fsr_left_n.sum(), state.fsr_right_n.sum()
    assert left + right == pytest.approx(WEIGHT_N, rel=0.01)
    assert 0.4 < left / (left + right) < 0.6
    assert np.all(state.fsr_left_n > 1.0) and np.all(state.fsr_right_n > 1.0)


def test_joint_commands_move_the_joints_and_the_hip_pair_moves_together(nao):
    sim = MujocoTransport(nao)
    target = nao.stand_joints_rad()
    head_yaw, l_pitch, r_elbow = (
        JOINT_NAMES.index(n) for n in ("HeadYaw", "LShoulderPitch", "RElbowRoll")
    )
    l_hyp, r_hyp = JOINT_NAMES.index("LHipYawPitch"), JOINT_NAMES.index("RHipYawPitch")
    target[head_yaw] = 0.6
    target[l_pitch] = 0.2
    target[r_elbow] = 1.2
    target[l_hyp] = -0.15
    target[r_hyp] = 0.4  # ignored: one motor, the left target wins
    hold(sim, target, 1.5)
    q = sim.read_state().q_rad
    assert q[head_yaw] == pytest.approx(0.6, abs=0.01)
    assert q[l_pitch] == pytest.approx(0.2, abs=0.03)
    assert q[r_elbow] == pytest.approx(1.2, abs=0.03)
    assert q[l_hyp] == pytest.approx(-0.15, abs=0.02)
    assert q[r_hyp] == pytest.approx(q[l_hyp], abs=0.002)


def test_control_period_is_whole_physics_steps(nao):
    sim = MujocoTransport(nao, control_rate_hz=100)
    assert sim.substeps == 5 and sim.control_period_s == pytest.approx(0.01)
    t0 = sim.time_s
    assert sim.wait_next_tick() == pytest.approx(t0 + 0.01)
    assert MujocoTransport(nao).substeps == 10
    with pytest.raises(ValueError, match="does not divide"):
        MujocoTransport(nao, control_rate_hz=30)


def test_bad_commands_are_refused_and_the_servos_keep_their_targets(nao):
    sim = MujocoTransport(nao)
    ctrl = sim.data.ctrl.copy()
    bad = nao.stand_joints_rad()
    bad[JOINT_NAMES.index("LKneePitch")] = math.nan
    with pytest.raises(SimCommandError, match="LKneePitch"):
        sim.send(JointCommand(0.0, bad))
    with pytest.raises(SimCommandError, match="shape"):
        sim.send(JointCommand(0.0, np.zeros(23)))
    with pytest.raises(SimCommandError, match="stiffness"):
        sim.send(JointCommand(0.0, nao.stand_joints_rad(), stiffness=1.5))
    np.testing.assert_array_equal(sim.data.ctrl, ctrl)
    sim.close()
    with pytest.raises(RuntimeError, match="closed"):
        sim.read_state()


def test_ground_truth_of_a_standing_robot(nao):
    sim = MujocoTransport(nao)
    hold(sim, nao.stand_joints_rad(), 1.0)
    truth = sim.ground_truth()
    assert truth.torso_height_m == pytest.approx(0.333, abs=0.006)
    assert math.degrees(truth.torso_tilt_rad) < 1.0
    assert not truth.non_foot_contact
    assert truth.feet_loaded == (True, True)
    assert truth.foot_force_n.sum() == pytest.approx(WEIGHT_N, rel=0.01)
    # Soles on the floor, left foot on the left; hands in front of the torso, at either side.
    assert np.all(np.abs(truth.sole_world_m[:, 2]) < 0.002)
    assert truth.sole_world_m[0, 1] > 0.03 > -0.03 > truth.sole_world_m[1, 1]
    assert truth.hand_world_m[0, 1] > 0.05 > -0.05 > truth.hand_world_m[1, 1]
    # Standing still, the centre of pressure is under the CoM (within a few mm).
    assert np.linalg.norm(truth.cop_world_m - truth.com_world_m[:2]) < 0.003
    # And it sits between the feet.
    assert truth.sole_world_m[1, 1] < truth.cop_world_m[1] < truth.sole_world_m[0, 1]


def test_limp_robot_falls_and_touches_the_floor_with_more_than_its_feet(nao):
    sim = MujocoTransport(nao)
    hold(sim, nao.stand_joints_rad(), 0.2)
    sim.send(JointCommand(sim.time_s, nao.stand_joints_rad(), stiffness=0.0))
    for _ in range(150):
        sim.wait_next_tick()
    truth = sim.ground_truth()
    assert truth.torso_height_m < 0.2
    assert truth.non_foot_contact
    assert any(name not in ("l_ankle", "r_ankle") for name in truth.floor_contact_bodies)


def test_seeded_start_offsets_are_reproducible_and_differ_between_seeds(nao):
    perturb = Perturbations.evaluation()
    a = MujocoTransport(nao, seed=7, perturbations=perturb, noise=SensorNoise.small())
    b = MujocoTransport(nao, seed=7, perturbations=perturb, noise=SensorNoise.small())
    c = MujocoTransport(nao, seed=8, perturbations=perturb, noise=SensorNoise.small())
    for sim in (a, b, c):
        hold(sim, nao.stand_joints_rad(), 0.5)
    sa, sb, sc = a.read_state(), b.read_state(), c.read_state()
    assert not np.array_equal(sa.q_rad, sc.q_rad)
    np.testing.assert_array_equal(sa.q_rad, sb.q_rad)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    assert not np.allclose(a.data.qpos[:3], c.data.qpos[:3])
    # Offsets are small: the robot still stands on both feet.
    for sim in (a, c):
        truth = sim.ground_truth()
        assert truth.feet_loaded == (True, True) and not truth.non_foot_contact
        assert math.degrees(truth.torso_tilt_rad) < 3.0
    # reset(seed) restarts the same random stream.
    first = a.reset(seed=11).q_rad
    np.testing.assert_array_equal(first, a.reset(seed=11).q_rad)


def test_sensor_noise_is_small_and_zero_mean(nao):
    sim = MujocoTransport(nao, seed=1, noise=SensorNoise.small())
    hold(sim, nao.stand_joints_rad(), 0.5)
    errors = []
    for _ in range(100):
        sim.wait_next_tick()
        errors.append(sim.read_state().q_rad - sim.ground_truth().q_rad)
    errors = np.array(errors)
    assert 0.0 < np.std(errors) < 0.003
    assert abs(np.mean(errors)) < 0.0005


def test_seeded_pushes_move_the_robot(nao):
    quiet = MujocoTransport(nao, seed=3)
    pushed = MujocoTransport(
        nao,
        seed=3,
        perturbations=Perturbations(push_force_n=15.0, push_interval_s=(0.3, 0.3)),
    )
    com_gap = []
    for sim in (quiet, pushed):
        hold(sim, nao.stand_joints_rad(), 0.4)  # the push acts from 0.3 s to 0.4 s
        com_gap.append(sim.ground_truth().com_world_m)
    # 15 N for 0.1 s on a 5.3 kg robot: about 0.28 m/s of CoM velocity, several mm in 0.1 s.
    assert np.linalg.norm(com_gap[1][:2] - com_gap[0][:2]) > 0.003


def test_safety_layer_drives_the_simulator_within_limits(nao):
    sim = MujocoTransport(nao)
    state = sim.reset()
    safety = SafetyLayer(sim.control_period_s, nao.stand_joints_rad())
    safety.reset(state.q_rad, state.time_s)
    # Ask for every arm joint's upper limit at once (an arm-flinging target), for 1 s.
    wild = nao.stand_joints_rad()
    wild[2:12] = 10.0
    prev = safety.last_command_rad
    for _ in range(50):
        command = safety.filter(wild, sim.time_s)
        assert command_within_limits(command.q_cmd_rad, prev, sim.control_period_s)
        prev = command.q_cmd_rad
        sim.send(command)
        sim.wait_next_tick()
    assert safety.limit_violations == 0 and safety.clamped_count == 50
    q = sim.read_state().q_rad
    assert np.all(q[2:12] <= safety.q_hi_rad[2:12] + 0.02)
