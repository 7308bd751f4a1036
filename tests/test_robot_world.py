"""The robot-like world: deterministic under the seed, and every drawn effect really present."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from conftest import PROJECT_ROOT

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)
from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.evaluation.episode import EpisodeConfig, run_episode
from nao_imitation_env.evaluation.report import build_report
from nao_imitation_env.evaluation.takes import bundled_takes
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot.constants import JOINT_NAMES
from nao_imitation_env.transport.mujoco_sim import MujocoTransport, Perturbations
from nao_imitation_env.transport.robot_world import (
    MotorHeat,
    RobotWorldRanges,
    UnknownWorldError,
    play,
)

QUIET = RobotWorldRanges(push_force_n=(0.0, 0.0), backlash_rad=(0.0, 0.0))


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def trajectory(nao, seed, world=None, ticks=60):
    """Encoders, IMU and FSRs of a scripted arm swing, tick by tick, concatenated."""
    world = world or RobotWorldRanges()
    sim = MujocoTransport(nao, seed=seed, perturbations=Perturbations.evaluation(), world=world)
    state = sim.reset(seed=seed)
    q = nao.stand_joints_rad()
    arm = JOINT_NAMES.index("LShoulderPitch")
    rows = []
    for k in range(ticks):
        cmd = q.copy()
        cmd[arm] += 0.5 * math.sin(0.1 * k)
        sim.send(JointCommand(state.time_s, cmd))
        sim.wait_next_tick()
        state = sim.read_state()
        rows.append(
            np.concatenate(
                [state.q_rad, state.torso_quat_wxyz, state.gyro_torso_rad_s]
                + [state.accel_torso_m_s2, state.fsr_left_n, state.fsr_right_n]
            )
        )
    return np.array(rows), sim


def test_same_seed_same_trajectory_bit_for_bit_and_different_seeds_differ(nao):
    a, sim_a = trajectory(nao, 7)
    b, sim_b = trajectory(nao, 7)
    c, sim_c = trajectory(nao, 8)
    assert np.array_equal(a, b)
    assert sim_a.world.latency_s == sim_b.world.latency_s
    assert not np.allclose(a, c)
    assert sim_a.world.friction != sim_c.world.friction


def test_the_nominal_world_is_the_model_and_the_start_offsets_are_shared(nao):
    nominal = MujocoTransport(nao, seed=3, perturbations=Perturbations.evaluation())
    robot = MujocoTransport(nao, seed=3, perturbations=Perturbations.evaluation(), world=QUIET)
    assert nominal.world is None and robot.world is not None
    # The robot world draws from its own stream: the start pose is the nominal one.
    np.testing.assert_array_equal(nominal.data.qpos[7:], robot.data.qpos[7:])
    np.testing.assert_array_equal(nominal.model.body_mass, nao.mj_model.body_mass)
    # Ticking the nominal world edits none of the parameters the robot world draws, and a robot
    # world ticking beside it leaves the loaded model (the controller's) alone.
    trajectory(nao, 3, ticks=20)
    fresh = NaoModel.load().mj_model
    for _ in range(20):
        nominal.send(JointCommand(nominal.time_s, nao.stand_joints_rad()))
        nominal.wait_next_tick()
    for name in (
        "actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "dof_damping",
        "body_mass", "body_inertia", "body_ipos", "geom_friction", "geom_size", "geom_pos",
        "geom_solref", "geom_priority", "site_size", "site_pos",
    ):  # fmt: skip
        np.testing.assert_array_equal(getattr(nominal.model, name), getattr(fresh, name))
        np.testing.assert_array_equal(getattr(nao.mj_model, name), getattr(fresh, name))


@pytest.mark.parametrize("latency_s", [0.02, 0.04])
def test_latency_delays_the_measured_response_by_the_drawn_ticks(nao, latency_s):
    world = RobotWorldRanges(
        latency_s=(latency_s, latency_s), push_force_n=(0.0, 0.0), backlash_rad=(0.0, 0.0)
    )
    sim = MujocoTransport(nao, seed=0, world=world)
    q = nao.stand_joints_rad()
    for _ in range(10):  # settle with the held pose (already delayed)
        sim.send(JointCommand(sim.time_s, q))
        sim.wait_next_tick()
    arm = JOINT_NAMES.index("LShoulderPitch")
    start = sim.read_state().q_rad[arm]
    step = q.copy()
    step[arm] -= 0.6
    moved = []
    for _ in range(4):
        sim.send(JointCommand(sim.time_s, step))
        sim.wait_next_tick()
        moved.append(abs(sim.read_state().q_rad[arm] - start))
    late_ticks = round(latency_s / sim.control_period_s)
    assert all(m < 1e-3 for m in moved[:late_ticks]), moved
    assert moved[late_ticks] > 0.02, moved


def test_servos_masses_and_friction_are_changed_in_the_mujoco_model(nao):
    sim = MujocoTransport(nao, seed=11, world=RobotWorldRanges(motor_start_c=(25.0, 80.0)))
    m, w, nominal = sim.model, sim.world, nao.mj_model
    derating = MotorHeat(w.motor_start_c, nominal.actuator_forcerange[:, 1]).derating()
    np.testing.assert_allclose(
        m.actuator_gainprm[:, 0], nominal.actuator_gainprm[:, 0] * w.stiffness_scale * derating
    )
    assert 0.7 * 0.35 <= w.stiffness_scale.min() and w.stiffness_scale.max() <= 1.3
    # The leg servos are drawn between HULKs' identified gain (21.1) and the model's 60.
    legs = sim._leg_servos
    cool = derating == 1.0
    assert legs.sum() == 11  # one servo for the coupled HipYawPitch
    kp_legs = m.actuator_gainprm[legs & cool, 0]
    assert kp_legs.min() >= 21.1 * 0.7 - 1e-9 and kp_legs.max() <= 60.0 * 1.3 + 1e-9
    assert np.all(m.actuator_gainprm[~legs & cool, 0] >= 21.1 * 0.7 - 1e-9)
    # The legs' gain is one draw for the robot: without the per-joint spread every leg servo
    # has the same factor, and it differs between robots.
    even = RobotWorldRanges(stiffness_scale=(1.0, 1.0))
    factors = []
    for seed in range(4):
        leg_factor = MujocoTransport(nao, seed=seed, world=even).world.stiffness_scale[legs]
        assert np.all(leg_factor == leg_factor[0]) and 21.1 / 60.0 <= leg_factor[0] <= 1.0
        factors.append(leg_factor[0])
    assert len(set(factors)) == 4
    # Hot motors (over 60 C at the start) lose stiffness and torque; the battery scales all.
    hot = w.motor_start_c > 60.0
    assert hot.any() and np.all(derating[hot] < 1.0) and np.all(derating >= 0.7)
    assert 21.6 / 25.2 <= w.battery_scale <= 1.0
    np.testing.assert_allclose(
        m.actuator_forcerange,
        nominal.actuator_forcerange * (w.battery_scale * derating)[:, None],
    )
    assert np.all(m.actuator_forcerange[hot, 1] < nominal.actuator_forcerange[hot, 1])
    np.testing.assert_allclose(m.body_mass, nominal.body_mass * w.mass_scale)
    assert not np.allclose(m.body_mass, nominal.body_mass)
    assert abs(m.body_mass.sum() / nominal.body_mass.sum() - 1.0) < 0.05
    assert np.abs(m.body_ipos - nominal.body_ipos).max() <= 0.003 + 1e-12
    floor = sim._floor_geom
    assert m.geom_friction[floor, 0] == w.friction and 0.4 <= w.friction <= 1.0
    # The loaded NaoModel (the controller's model) is untouched; a new seed draws anew.
    assert nominal.body_mass[1] == NaoModel.load().mj_model.body_mass[1]
    sim.reset(seed=12)
    assert sim.world.friction != w.friction
    np.testing.assert_allclose(sim.model.body_mass, nominal.body_mass * sim.world.mass_scale)


def test_a_slippery_floor_slides_where_a_carpet_holds(nao):
    """A horizontal shove on the standing robot: the feet slide further on the low friction."""

    def slide(mu):
        world = RobotWorldRanges(friction=(mu, mu), push_force_n=(0.0, 0.0))
        sim = MujocoTransport(nao, seed=0, world=world)
        start = sim.ground_truth().sole_world_m.copy()
        sim.apply_force(np.array([25.0, 0.0, 0.0]))
        for _ in range(10):
            sim.send(JointCommand(sim.time_s, nao.stand_joints_rad()))
            sim.wait_next_tick()
        return float(np.abs(sim.ground_truth().sole_world_m - start)[:, 0].max())

    assert slide(0.1) > 5 * slide(1.0) + 1e-3


def test_fsr_dropouts_read_zero_and_gains_change_the_weight(nao):
    world = RobotWorldRanges(fsr_dropout=(0.5, 0.5), push_force_n=(0.0, 0.0))
    sim = MujocoTransport(nao, seed=1, world=world)
    readings = []
    for _ in range(20):
        sim.send(JointCommand(sim.time_s, nao.stand_joints_rad()))
        sim.wait_next_tick()
        s = sim.read_state()
        readings.append(np.concatenate([s.fsr_left_n, s.fsr_right_n]))
    readings = np.array(readings)
    zero = readings == 0.0
    assert 0.3 < zero.mean() < 0.7  # standing, every cell carries load: zeros are dropouts
    clean = MujocoTransport(nao, seed=1, world=RobotWorldRanges(fsr_noise_n=0.0))
    truth = clean.ground_truth().foot_force_n.sum()
    measured = clean.read_state()
    total = measured.fsr_left_n.sum() + measured.fsr_right_n.sum()
    assert abs(total - truth) > 0.05  # gains and offsets: the total weight is off


def test_imu_reports_the_drawn_attitude_bias(nao):
    sim = MujocoTransport(nao, seed=5, world=QUIET)
    w, x, y, z = sim.read_state().torso_quat_wxyz
    true_tilt = sim.ground_truth().torso_tilt_rad
    # Gravity seen through the biased attitude (third row of R).
    measured_tilt = math.acos(1 - 2 * (x * x + y * y))
    bias = float(np.linalg.norm(sim.world.imu_tilt_bias_rad))
    assert abs(measured_tilt - true_tilt) == pytest.approx(bias, abs=0.3 * bias + 1e-4)


def test_backlash_play_holds_until_the_band_is_left():
    width = np.array([0.01])
    assert play(np.array([0.0]), np.array([0.004]), width)[0] == 0.0
    assert play(np.array([0.0]), np.array([0.02]), width)[0] == pytest.approx(0.015)
    assert play(np.array([0.015]), np.array([0.012]), width)[0] == pytest.approx(0.015)


def test_world_is_recorded_by_the_environment_and_refused_when_unknown():
    with pytest.raises(UnknownWorldError, match="martian"):
        EpisodeConfig(world="martian")
    record = run_episode(
        PROJECT_ROOT / "mocap" / "demo" / "weight_shift_left.mvnx",
        seed=2,
        config=EpisodeConfig(world="robot"),
    )
    assert record["world"] == "robot" and not record["fell"]
    drawn = record["robot_world"]
    assert 20.0 <= drawn["latency_ms"] <= 40.0 and 0.4 <= drawn["friction"] <= 1.0
    assert build_report([record])["summary"]["world"] == "robot"
    take = next(p for p in bundled_takes() if p.stem == "both_arms_raise")
    env = gym.make("NaoImitation-v0", takes=[take], world="robot")
    try:
        _, info = env.reset(seed=0)
        assert info["world"] == "robot"
        assert env.unwrapped.loop.sim.world is not None
        for _ in range(5):
            _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        assert info["world"] == "robot" and not terminated
    finally:
        env.close()
