"""The on-line estimate of the leg servos' stiffness: eq. (1) of control/stiffness.py on a servo
law, then the closed loop on simulated robots whose legs are softer or stiffer than the model."""

from __future__ import annotations

import numpy as np
import pytest

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.control.controller import ControllerConfig
from nao_imitation_env.control.nao_stack import LEG_JOINTS
from nao_imitation_env.control.stiffness import LegStiffnessEstimate, StiffnessEstimateConfig
from nao_imitation_env.evaluation.episode import ClosedLoop, EpisodeConfig
from nao_imitation_env.evaluation.takes import bundled_takes
from nao_imitation_env.robot.constants import HIP_YAW_PITCH_PAIR, JOINT_NAMES
from nao_imitation_env.robot.model import NaoModel
from nao_imitation_env.transport.robot_world import RobotWorldRanges

DT_S = 0.02
LEGS = np.array([n in LEG_JOINTS for n in JOINT_NAMES])
COUNTED = LEGS & np.array([n not in HIP_YAW_PITCH_PAIR for n in JOINT_NAMES])


def servo_ticks(estimate, kp_true, ticks, rng, q_cmd=None, torque=None, noise_rad=0.0):
    """Drive ``estimate`` with a servo that settles at ``q_cmd - tau / kp_true`` at once."""
    q_cmd = np.zeros(24) if q_cmd is None else q_cmd
    torque = np.where(LEGS, rng.uniform(-3.0, 3.0, 24), 0.0) if torque is None else torque
    for _ in range(ticks):
        q = q_cmd - torque / kp_true + noise_rad * rng.standard_normal(24)
        estimate.measured(q)
        estimate.sent(q_cmd, torque)
    return estimate.kp_nm_per_rad


@pytest.mark.parametrize("kp_true", [21.1, 60.0, 78.0])
def test_a_still_loaded_servo_gives_its_gain(kp_true):
    estimate = LegStiffnessEstimate(LEG_JOINTS, 60.0, DT_S)
    rng = np.random.default_rng(0)
    kp = servo_ticks(estimate, kp_true, 150, rng, noise_rad=0.001)
    assert kp == pytest.approx(kp_true, rel=0.03)


def test_it_starts_at_the_prior_and_stays_within_its_bounds():
    estimate = LegStiffnessEstimate(LEG_JOINTS, 60.0, DT_S)
    assert estimate.kp_nm_per_rad == pytest.approx(60.0)
    rng = np.random.default_rng(1)
    assert servo_ticks(estimate, 3.0, 200, rng) == pytest.approx(10.0)  # the lower bound
    estimate.reset()
    assert estimate.kp_nm_per_rad == pytest.approx(60.0)
    assert servo_ticks(estimate, 1e4, 200, rng) == pytest.approx(100.0)  # the upper bound


def test_moving_unloaded_and_unmeasured_joints_do_not_count():
    estimate = LegStiffnessEstimate(LEG_JOINTS, 60.0, DT_S)
    rng = np.random.default_rng(2)
    torque = np.where(LEGS, 2.0, 0.0)
    for k in range(100):  # every command moves by 0.02 rad a tick: a moving servo trails
        q_cmd = np.full(24, 0.02 * k)
        estimate.measured(q_cmd - 0.2)
        estimate.sent(q_cmd, torque)
    assert estimate.kp_nm_per_rad == pytest.approx(60.0)
    servo_ticks(estimate, 20.0, 100, rng, torque=np.where(LEGS, 0.1, 0.0))  # under min torque
    assert estimate.kp_nm_per_rad == pytest.approx(60.0)
    for _ in range(50):  # a NaN reading leaves the estimate as it was
        estimate.measured(np.full(24, np.nan))
        estimate.sent(np.zeros(24), torque)
    assert estimate.kp_nm_per_rad == pytest.approx(60.0)


def test_only_the_legs_count_and_the_hip_yaw_pitch_pair_is_left_out():
    estimate = LegStiffnessEstimate(LEG_JOINTS, 60.0, DT_S)
    torque = np.where(LEGS, 2.0, 0.0)
    q_cmd = np.zeros(24)
    for _ in range(150):  # arms and the HipYawPitch pair give way a lot, the rest at kp 30
        q = q_cmd - torque / 30.0
        q[~COUNTED] -= 0.5
        estimate.measured(q)
        estimate.sent(q_cmd, torque)
    assert estimate.kp_nm_per_rad == pytest.approx(30.0, rel=1e-3)  # the prior's weight left


def test_misuse_is_refused():
    with pytest.raises(ValueError, match="bounds"):
        LegStiffnessEstimate(LEG_JOINTS, 200.0, DT_S)
    with pytest.raises(ValueError, match="dt_s"):
        LegStiffnessEstimate(LEG_JOINTS, 60.0, 0.0)
    with pytest.raises(ValueError, match="time_constant_s"):
        StiffnessEstimateConfig(time_constant_s=0.0)
    with pytest.raises(ValueError, match="lag_ticks"):
        StiffnessEstimateConfig(lag_ticks=0)


# -- the closed loop ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


@pytest.fixture(scope="module")
def single_leg_take():
    from nao_imitation_env.human.mvnx import read_mvnx

    return read_mvnx(next(p for p in bundled_takes() if p.stem == "single_leg_stance_left"))


def single_leg_stance(nao, take, leg_scale, estimate):
    """The take on a robot-like world with one leg gain (``leg_scale`` of the model's), no
    spread between joints, cold motors and no backlash; returns the loop (closed), its record
    and each counted leg joint's median gap between plan and true angle in single support,
    rad."""
    loop = ClosedLoop(take, 1.0, 0, nao=nao, config=EpisodeConfig(world="robot"))
    loop.sim.world_ranges = RobotWorldRanges(
        leg_stiffness_scale=(leg_scale, leg_scale),
        stiffness_scale=(1.0, 1.0),
        motor_start_c=(25.0, 25.0),
        backlash_rad=(0.0, 0.0),
    )
    if not estimate:
        loop.controller = type(loop.controller)(
            nao,
            config=ControllerConfig(
                control_rate_hz=loop.config.control_rate_hz,
                safety=loop.config.safety,
                leg_stiffness_estimate=None,
            ),
        )
    try:
        loop.reset()
        gaps = []
        while not loop.done:
            loop.tick()
            if loop.controller.contact.phase != SupportPhase.DOUBLE:
                gaps.append(np.abs(loop.controller.last.q_plan_rad - loop.truth.q_rad)[COUNTED])
        return loop, loop.result("single_leg_stance_left", "none"), np.median(gaps, axis=0)
    finally:
        loop.close()


@pytest.mark.parametrize("leg_scale", [0.35, 1.3])
def test_on_one_leg_the_estimate_finds_the_robots_gain_and_the_legs_follow_the_plan(
    nao, single_leg_take, leg_scale
):
    loop, record, gap_estimated = single_leg_stance(nao, single_leg_take, leg_scale, True)
    _, record_fixed, gap_fixed = single_leg_stance(nao, single_leg_take, leg_scale, False)
    assert loop.controller.stiffness.kp_nm_per_rad == pytest.approx(60.0 * leg_scale, rel=0.15)
    assert not record["fell"] and not record_fixed["fell"]
    assert record["limit_violations"] == 0
    # What a person sees: the stance leg no longer sags (or over-extends) off the plan, and the
    # swing foot is where the plan puts it.
    assert gap_estimated.max() < 0.5 * gap_fixed.max()
    assert gap_estimated.max() < 0.015
    assert record["foot_error_mm"] < 0.8 * record_fixed["foot_error_mm"]
