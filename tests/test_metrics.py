"""Metrics on constructed cases in real MuJoCo: known falls, known errors, counted violations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_imitation_env.control.safety import SafetyLayer
from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.evaluation.metrics import METRIC_NAMES, EpisodeMetrics, fall_reason
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot.constants import JOINT_NAMES, Q_MAX_RAD, SOLE_X_M, V_MAX_RAD_S
from nao_imitation_env.transport.mujoco_sim import MujocoTransport


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def settled(nao: NaoModel, seconds: float = 0.5) -> MujocoTransport:
    sim = MujocoTransport(nao)
    for _ in range(round(seconds / sim.control_period_s)):
        sim.send(JointCommand(sim.time_s, nao.stand_joints_rad()))
        sim.wait_next_tick()
    return sim


def run(sim, metrics, seconds, command, **targets):
    """Send ``command`` (24,) every tick for ``seconds`` and feed the metrics; return the truths."""
    truths = []
    for _ in range(round(seconds / sim.control_period_s)):
        sim.send(JointCommand(sim.time_s, command))
        sim.wait_next_tick()
        truth = sim.ground_truth()
        truths.append(truth)
        metrics.add(truth, q_cmd_rad=command, **targets)
    return truths


def test_standing_still_does_not_fall_and_reports_every_metric(nao):
    sim = settled(nao)
    stand = nao.stand_joints_rad()
    metrics = EpisodeMetrics(sim.control_period_s, sim.time_s, q_start_cmd_rad=stand)
    run(sim, metrics, 1.0, stand)
    result = metrics.result()
    for name in (*METRIC_NAMES, "duration_s"):
        assert name in result
    assert result["fell"] is False and result["fall_time_s"] is None
    assert result["duration_s"] == pytest.approx(1.0)
    assert result["limit_violations"] == 0
    # No targets were given: no made-up errors.
    assert result["hand_error_mm"] is None and result["foot_error_mm"] is None
    assert result["step_ms_median"] is None


def test_a_push_over_is_a_fall_at_the_time_it_lands(nao):
    sim = settled(nao)
    stand = nao.stand_joints_rad()
    metrics = EpisodeMetrics(sim.control_period_s, sim.time_s)
    run(sim, metrics, 0.5, stand)
    assert not metrics.fell
    sim.apply_force([40.0, 0.0, 0.0])  # 40 N forward on the torso: the robot topples
    truths = run(sim, metrics, 2.5, stand)
    result = metrics.result()
    assert result["fell"] is True
    # It was standing when pushed (0.5 s) and is down on the floor well within 2.5 s.
    assert 0.5 < result["fall_time_s"] < 2.0
    # At the reported time the robot really is down (tilted, low, or lying on a body),
    # and one tick earlier it was not yet.
    fall_s = metrics.start_time_s + result["fall_time_s"]
    k = next(i for i, t in enumerate(truths) if t.time_s >= fall_s - 1e-9)
    assert fall_reason(truths[k]) is not None and fall_reason(truths[k - 1]) is None
    assert result["fall_reason"]
    # It fell forwards, and the ticks after the fall were not counted.
    assert truths[-1].torso_pos_world_m[0] > 0.1
    assert result["duration_s"] == pytest.approx(result["fall_time_s"])


def test_collapsing_the_legs_is_a_fall_by_torso_height(nao):
    sim = settled(nao)
    squat = nao.stand_joints_rad()
    for side in ("L", "R"):
        squat[JOINT_NAMES.index(f"{side}HipPitch")] = -1.5
        squat[JOINT_NAMES.index(f"{side}KneePitch")] = 2.1
        squat[JOINT_NAMES.index(f"{side}AnklePitch")] = -1.18
    metrics = EpisodeMetrics(sim.control_period_s, sim.time_s)
    # Step towards the crouch through the safety layer, so no command breaks the limits.
    safety = SafetyLayer(sim.control_period_s, nao.stand_joints_rad())
    safety.reset(sim.read_state().q_rad, sim.time_s)
    for _ in range(150):
        command = safety.filter(squat, sim.time_s)
        sim.send(command)
        sim.wait_next_tick()
        if metrics.add(sim.ground_truth(), q_cmd_rad=command.q_cmd_rad):
            break
    result = metrics.result()
    assert result["fell"] is True
    assert result["limit_violations"] == 0


def test_known_offsets_give_known_errors(nao):
    sim = settled(nao)
    stand = nao.stand_joints_rad()
    start = sim.ground_truth()
    hand_offset = np.array([0.018, -0.024, 0.0])  # 30 mm
    q_human = stand + math.radians(2.0)
    q_human[JOINT_NAMES.index("HeadYaw")] = np.nan  # a joint the human does not map
    metrics = EpisodeMetrics(sim.control_period_s, sim.time_s, q_start_cmd_rad=stand)
    run(
        sim,
        metrics,
        1.0,
        stand,
        hand_targets_world_m=start.hand_world_m + hand_offset,
        swing_foot_target_world_m=start.sole_world_m[0] + [0.0, 0.0, 0.02],
        swing_side="left",
        q_human_rad=q_human,
        com_ref_world_m=start.com_world_m[:2] + [0.0, 0.01],
        step_ms=3.0,
    )
    result = metrics.result()
    assert result["hand_error_mm"] == pytest.approx(30.0, abs=1.0)
    assert result["foot_error_mm"] == pytest.approx(20.0, abs=1.0)
    assert result["com_error_mm"] == pytest.approx(10.0, abs=1.0)
    assert result["joint_rmse_deg"] == pytest.approx(2.0, abs=0.3)  # servos sag ~0.3 deg
    assert result["step_ms_median"] == result["step_ms_p99"] == 3.0
    # Standing on both feet, the CoP is ~15 mm ahead of the ankles: its nearest support edge is
    # the heel line at SOLE_X_M[0] = -48 mm behind the ankles.
    cop_x = start.cop_world_m[0] - np.mean(start.foot_pose_world[:, 0])
    expected_mm = 1000.0 * (cop_x - SOLE_X_M[0])
    assert result["zmp_margin_min_mm"] == pytest.approx(expected_mm, abs=2.0)
    assert 50.0 < result["zmp_margin_min_mm"] < 75.0


def test_commands_outside_limits_are_counted(nao):
    sim = settled(nao, 0.1)
    stand = nao.stand_joints_rad()
    metrics = EpisodeMetrics(sim.control_period_s, sim.time_s, q_start_cmd_rad=stand)
    elbow = JOINT_NAMES.index("LElbowRoll")
    over = stand.copy()
    over[elbow] = Q_MAX_RAD[elbow] + 0.01  # past the mechanical stop
    jump = stand.copy()
    jump[0] += 2.0 * V_MAX_RAD_S[0] * sim.control_period_s  # twice the velocity limit
    truth = sim.ground_truth()
    metrics.add(truth, q_cmd_rad=stand)
    metrics.add(truth, q_cmd_rad=jump)
    metrics.add(truth, q_cmd_rad=jump)  # holding it is fine
    metrics.add(truth, q_cmd_rad=over)  # position violation (and a jump back on HeadYaw)
    assert metrics.result()["limit_violations"] == 2


def test_step_time_percentiles(nao):
    truth = settled(nao, 0.1).ground_truth()
    metrics = EpisodeMetrics(0.02, truth.time_s)
    for ms in range(1, 101):
        metrics.add(truth, step_ms=float(ms))
    result = metrics.result()
    assert result["step_ms_median"] == pytest.approx(50.5)
    assert result["step_ms_p99"] == pytest.approx(99.01)
