"""The closed loop on real takes: TakeSource -> Controller -> MujocoTransport, measured."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import PROJECT_ROOT

from nao_imitation_env.evaluation.episode import ClosedLoop, EpisodeConfig, run_episode
from nao_imitation_env.evaluation.report import EPISODE_FIELDS, check_episode, load_report
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.transport.mujoco_sim import Perturbations


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def take_named(real_takes, stem):
    matches = [p for p in real_takes if p.stem == stem]
    if not matches:
        pytest.fail(f"real take {stem}.mvnx not in the takes folder")
    return matches[0]


def _shoved(settle_s: float) -> EpisodeConfig:
    """One 70 N shove 2.6 s after the reset: after the 2 s of standing and engagement and the
    4 frames of Meri-020, so it lands in the settle time."""
    push = Perturbations(push_force_n=70.0, push_duration_s=0.1, push_interval_s=(2.6, 2.6))
    return EpisodeConfig(perturbations=push, settle_s=settle_s)


def test_a_fall_after_the_take_counts(real_takes, nao):
    take = take_named(real_takes, "Meri-020")  # 4 frames: the take ends before the shove
    alone = run_episode(take, 1.0, seed=0, nao=nao, config=_shoved(0.0))
    assert not alone["fell"] and alone["settle_s"] == 0.0
    settled = run_episode(take, 1.0, seed=0, nao=nao, config=_shoved(1.5))
    assert settled["fell"], "the shove in the settle time must topple the robot"
    assert settled["fall_time_s"] > read_mvnx(take).duration_s + 0.5
    # The errors are those of the take alone.
    assert settled["hand_error_mm"] == pytest.approx(alone["hand_error_mm"], abs=1e-9)


def test_the_settle_time_holds_the_last_frame_as_new_frames(real_takes, nao):
    take = read_mvnx(take_named(real_takes, "left_arm_up"))
    loop = ClosedLoop(take, 2.0, seed=1, nao=nao, config=EpisodeConfig(settle_s=1.0))
    loop.reset()
    samples = []
    while not loop.done:
        loop.tick()
        if loop.settling:
            samples.append((loop.frame.sample, loop.frame.time_s))
            np.testing.assert_allclose(
                loop.frame.positions_world_m, take.frame(take.num_frames - 1).positions_world_m
            )
    assert len(samples) == 50  # 1 s at 50 Hz
    assert len(set(samples)) == len(samples)  # a new frame every tick: never a stale reference
    assert loop.controller.safety.stale_ticks == 0
    assert not loop.metrics.fell


def test_real_arm_take_in_closed_loop(real_takes, nao):
    take = take_named(real_takes, "left_arm_up")
    soles, hands = [], []

    def watch(loop):
        soles.append(loop.truth.sole_world_m.copy())
        hands.append(loop.truth.hand_world_m.copy())

    record = run_episode(take, 1.0, seed=0, nao=nao, on_tick=watch)
    check_episode(record)
    assert list(record)[: len(EPISODE_FIELDS)] == list(EPISODE_FIELDS)
    assert record["take"] == "left_arm_up" and record["policy"] == "none"
    assert record["fell"] is False, record["fall_reason"]
    # The take (5.35 s) and the settle time after it, holding its last frame.
    assert record["settle_s"] == 1.5
    assert record["duration_s"] == pytest.approx(5.35 + 1.5, abs=0.03)
    # The feet stay where they stand: no sliding (xy) and no lifting in an arm take.
    soles = np.array(soles)
    slide_mm = 1000 * np.linalg.norm(soles[:, :, :2] - soles[0, :, :2], axis=2).max()
    assert slide_mm < 5.0
    assert 1000 * np.abs(soles[:, :, 2]).max() < 5.0
    # The human raises the left arm above the head: the robot's left hand goes up with it,
    # by far more than the right one.
    hands = np.array(hands)
    rise_left = hands[:, 0, 2].max() - hands[0, 0, 2]
    rise_right = hands[:, 1, 2].max() - hands[0, 1, 2]
    assert rise_left > 0.10
    assert rise_left > 3 * rise_right
    assert record["hand_error_mm"] is not None and record["hand_error_mm"] < 100.0
    # Never a command outside the joint limits (DESIGN.md: must be 0).
    assert record["limit_violations"] == 0


def test_fast_arm_swings_are_followed_by_the_physical_hands(nao):
    """+-50 deg shoulder swings at 1.5 Hz (peak 8.2 rad/s, the servo's limit): the simulated
    hands stay within 25 mm of their targets on average and the feet stay put. The servos lag
    their commands by kd / kp (51 ms): without the controller's lead the hands trailed by
    40 mm."""
    take = PROJECT_ROOT / "mocap" / "demo" / "arm_swings_fast.mvnx"
    soles = []

    def watch(loop):
        soles.append(loop.truth.sole_world_m.copy())

    record = run_episode(take, 1.0, seed=0, nao=nao, on_tick=watch)
    assert record["fell"] is False, record["fall_reason"]
    assert record["limit_violations"] == 0
    assert record["hand_error_mm"] < 25.0
    soles = np.array(soles)
    assert 1000 * np.linalg.norm(soles[:, :, :2] - soles[0, :, :2], axis=2).max() < 5.0


def _leg_sag_and_swing_clearance(nao, servo_stiffness):
    """Single-leg stance in closed loop: mean |measured - planned| over the leg joints (rad)
    and the lowest true swing-sole height while the plan holds that foot 20 mm up or more."""
    from nao_imitation_env.control.controller import Controller, ControllerConfig
    from nao_imitation_env.control.nao_stack import LEG_JOINTS
    from nao_imitation_env.evaluation.episode import ClosedLoop
    from nao_imitation_env.human.mvnx import read_mvnx
    from nao_imitation_env.robot.constants import JOINT_NAMES

    take = read_mvnx(PROJECT_ROOT / "mocap" / "demo" / "single_leg_stance_left.mvnx")
    loop = ClosedLoop(take, 1.0, seed=0, nao=nao)
    loop.controller = Controller(nao, ControllerConfig(servo_stiffness_nm_per_rad=servo_stiffness))
    loop.reset()
    legs = np.array([n in LEG_JOINTS for n in JOINT_NAMES])
    errors, lowest = [], np.inf
    state = loop.controller.solver.state
    right_sole = loop.controller._sole_ids[1]
    while not loop.done:
        truth = loop.tick()
        info = loop.controller.last
        errors.append(np.abs(truth.q_rad - info.q_plan_rad)[legs].mean())
        state.update(info.q_plan)
        if state.frame_placement(right_sole).translation[2] >= 0.02:
            lowest = min(lowest, truth.sole_world_m[1, 2])
    assert not loop.metrics.fell
    return float(np.mean(errors)), float(lowest)


def test_gravity_offsets_hold_the_legs_on_their_plan(nao):
    """The position servos give way under the body's weight; the controller's gravity term
    (``servo_stiffness_nm_per_rad``) commands that much further, so the legs sit on their plan
    and the lifted foot stays up where the plan has it."""
    sag_on, lowest_on = _leg_sag_and_swing_clearance(nao, (60.0, 21.1))
    sag_off, lowest_off = _leg_sag_and_swing_clearance(nao, None)
    assert sag_on < 0.6 * sag_off
    assert lowest_on > 0.015  # the foot planned >= 20 mm up is really >= 15 mm up
    assert lowest_on > lowest_off


def test_same_seed_same_episode_different_seed_different_start(real_takes, nao):
    take = take_named(real_takes, "test_mocap")
    timing = ("step_ms_median", "step_ms_p99")
    a, b, c = (run_episode(take, 1.5, seed=s, nao=nao) for s in (3, 3, 4))
    assert {k: v for k, v in a.items() if k not in timing} == {
        k: v for k, v in b.items() if k not in timing
    }
    assert a["com_error_mm"] != c["com_error_mm"]


def cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "nao_imitation_env.cli", *args],
        capture_output=True,
        text=True,
        cwd=PROJECT_ROOT,
        timeout=600,
        env=env,
    )


def test_run_command_prints_the_episode_record():
    result = cli("run", "--json", str(PROJECT_ROOT / "mocap/demo/weight_shift_left.mvnx"))
    record = json.loads(result.stdout)
    check_episode(record)
    assert record["take"] == "weight_shift_left" and record["speed"] == 1.0
    assert result.returncode == (1 if record["fell"] or record["limit_violations"] else 0)


def test_run_command_at_the_dcm_rate():
    result = cli(
        "run", "--json", "--rate", "100", str(PROJECT_ROOT / "mocap/demo/left_arm_raise.mvnx")
    )
    record = json.loads(result.stdout)
    check_episode(record)
    assert record["control_rate_hz"] == 100.0 and record["fell"] is False
    assert record["ticks"] == pytest.approx(100 * record["duration_s"], abs=2)
    assert record["limit_violations"] == 0 and record["hand_error_mm"] < 25.0


def test_run_command_errors_are_one_line(tmp_path):
    blocker = tmp_path / "file"  # a file where the video's folder should be
    blocker.write_text("")
    result = cli("run", "--video", str(blocker / "x.mp4"))
    assert result.returncode == 1
    (line,) = result.stderr.strip().splitlines()
    assert (
        line == f"nao-imitate run: error: cannot write a video to {blocker / 'x.mp4'}: File exists"
    )
    result = cli("run", "no/such/take.mvnx")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "nao-imitate run: error: no/such/take.mvnx: no such take file or folder"
    ]
    result = cli("run", "--rate", "70")
    assert result.returncode == 2 and "--rate: invalid choice" in result.stderr
    result = cli("run", "--speed", "5")
    assert result.returncode == 1 and "--speed 5.0: must be between 0.5 and 3" in result.stderr
    headless = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = cli("run", "--viewer", env=headless)
    assert result.returncode == 1
    assert "--viewer needs a display" in result.stderr and "--video" in result.stderr


def test_evaluate_writes_report_and_plots(real_takes, tmp_path):
    take = take_named(real_takes, "test_mocap")
    result = cli(
        "evaluate", str(take), "--speeds", "1.0,2.0", "--seeds", "2", "--jobs", "2",
        "--out", str(tmp_path),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = load_report(tmp_path / "report.json")
    assert len(report["episodes"]) == 4
    assert {(e["speed"], e["seed"]) for e in report["episodes"]} == {
        (1.0, 0), (1.0, 1), (2.0, 0), (2.0, 1)
    }  # fmt: skip
    assert [g["speed"] for g in report["summary"]["by_speed"]] == [1.0, 2.0]
    assert (tmp_path / "report.md").read_text().startswith("# nao-imitation evaluation")
    assert (tmp_path / "summary.png").stat().st_size > 10_000
    assert len(list((tmp_path / "episodes").glob("test_mocap_*x_seed*.png"))) == 4
    assert "4 episodes" in result.stdout
    bad = cli("evaluate", str(take), "--speeds", "1,9", "--out", str(tmp_path))
    assert bad.returncode == 1 and "--speeds" in bad.stderr
