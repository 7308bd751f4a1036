"""train/compare_reports.py: the model card's Metrics table of two evaluate reports."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.evaluation.metrics import EpisodeMetrics
from nao_imitation_env.evaluation.report import write_report
from nao_imitation_env.transport.mujoco_sim import MujocoTransport

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "train"))
import compare_reports  # noqa: E402


@pytest.fixture(scope="module")
def standing():
    """The metrics record of 0.4 s of real standing, as an episode's."""
    sim = MujocoTransport()
    stand = sim.nao.stand_joints_rad()
    metrics = EpisodeMetrics(sim.control_period_s, sim.time_s, q_start_cmd_rad=stand)
    for _ in range(20):
        sim.send(JointCommand(sim.time_s, stand))
        sim.wait_next_tick()
        com = sim.ground_truth().com_world_m[:2]
        metrics.add(sim.ground_truth(), q_cmd_rad=stand, com_ref_world_m=com, zmp_ref_world_m=com)
    return metrics.result()


def sweep(record, policy, falls):
    """Two takes at 1.5x and 3x, seeds 0 and 1; ``falls``: the (take, speed, seed) that fell."""
    rows = []
    for take in ("kick", "squat"):
        for speed in (1.5, 3.0):
            for seed in (0, 1):
                fell = (take, speed, seed) in falls
                rows.append(
                    record
                    | {"take": take, "speed": speed, "seed": seed, "policy": policy}
                    | {"fell": fell, "fall_time_s": 1.0 if fell else None}
                    | {"hand_error_mm": 10.0 * speed + (2.0 if policy != "none" else 0.0)}
                )
    return rows


def test_the_table_gives_falls_errors_and_which_episodes_changed(standing, tmp_path, capsys):
    base = write_report(
        tmp_path / "base", sweep(standing, "none", {("kick", 3.0, 0), ("kick", 3.0, 1)})
    )
    write_report(tmp_path / "policy", sweep(standing, "p.npz", {("squat", 1.5, 1)}))
    args = [str(tmp_path / "base" / "report.json"), str(tmp_path / "policy" / "report.json")]
    assert compare_reports.main([*args, "--save-summaries", str(tmp_path / "eval" / "held")]) == 0
    out = capsys.readouterr().out
    assert "| 1.5x | 0/4 | 1/4 | 0.00 / 0.25 | 15.0 / 17.0 |" in out
    assert "| 3x | 2/4 | 0/4 | 0.50 / 0.00 | 30.0 / 32.0 |" in out
    assert "Falls in total: analytic 2, policy 1." in out
    assert "Kept up by the policy (2): kick 3x seed 0, kick 3x seed 1." in out
    assert "New falls with the policy (1): squat 1.5x seed 1." in out
    saved = json.loads((tmp_path / "eval" / "held_baseline.json").read_text())
    assert saved == base["summary"]


def test_reports_of_different_episodes_are_refused(standing, tmp_path, capsys):
    write_report(tmp_path / "a", sweep(standing, "none", set()))
    write_report(tmp_path / "b", sweep(standing, "p.npz", set())[:-1])
    args = [str(tmp_path / "a" / "report.json"), str(tmp_path / "b" / "report.json")]
    assert compare_reports.main(args) == 1
    assert "different episodes" in capsys.readouterr().err
