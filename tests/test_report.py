"""report.json follows the documented schema, report.md has the tables, plots are written."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.image import imread

from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.evaluation.metrics import EpisodeMetrics
from nao_imitation_env.evaluation.plots import plot_episode, plot_summary
from nao_imitation_env.evaluation.report import (
    EPISODE_FIELDS,
    ReportError,
    load_report,
    write_report,
)
from nao_imitation_env.transport.mujoco_sim import MujocoTransport


@pytest.fixture(scope="module")
def standing_episode():
    """Metrics and trace of 1 s of real standing, with a CoM reference 10 mm to the left."""
    sim = MujocoTransport()
    stand = sim.nao.stand_joints_rad()
    for _ in range(10):
        sim.send(JointCommand(sim.time_s, stand))
        sim.wait_next_tick()
    com_ref = sim.ground_truth().com_world_m[:2] + [0.0, 0.01]
    metrics = EpisodeMetrics(sim.control_period_s, sim.time_s, q_start_cmd_rad=stand)
    for _ in range(50):
        sim.send(JointCommand(sim.time_s, stand))
        sim.wait_next_tick()
        metrics.add(
            sim.ground_truth(), q_cmd_rad=stand, com_ref_world_m=com_ref, zmp_ref_world_m=com_ref
        )
    return metrics


def episode(metrics, **fields):
    record = {"take": "both_arms_raise", "speed": 1.0, "seed": 0, "policy": "none"}
    record |= metrics.result()
    record |= fields
    return record


def test_report_json_has_every_field_and_a_per_speed_summary(standing_episode, tmp_path):
    m = standing_episode
    episodes = [
        episode(m, seed=0),
        episode(m, seed=1, hand_error_mm=20.0),
        episode(m, seed=0, speed=2.0, fell=True, fall_time_s=1.25, hand_error_mm=40.0),
        episode(m, seed=1, speed=2.0, hand_error_mm=None),
        episode(m, take="squat", seed=0, speed=2.0, hand_error_mm=60.0, com_error_mm=float("nan")),
    ]
    report = write_report(tmp_path, episodes)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert set(on_disk) == {"episodes", "summary"}
    assert on_disk == load_report(tmp_path / "report.json")
    assert len(on_disk["episodes"]) == 5
    for e in on_disk["episodes"]:
        assert list(e)[: len(EPISODE_FIELDS)] == list(EPISODE_FIELDS)
    # NaN is not JSON: it is written as null.
    squat = next(e for e in on_disk["episodes"] if e["take"] == "squat")
    assert squat["com_error_mm"] is None
    summary = on_disk["summary"]
    assert summary["episodes"] == 5 and summary["falls"] == 1
    assert summary["fall_rate"] == pytest.approx(0.2)
    assert summary["takes"] == ["both_arms_raise", "squat"]
    slow, fast = summary["by_speed"]
    assert (slow["speed"], slow["episodes"], slow["falls"], slow["fall_rate"]) == (1.0, 2, 0, 0.0)
    assert (fast["speed"], fast["episodes"], fast["falls"]) == (2.0, 3, 1)
    assert fast["fall_rate"] == pytest.approx(1 / 3)
    # Means over the episodes that have the metric (None is left out, not counted as 0).
    assert fast["hand_error_mm"] == pytest.approx(50.0)
    assert slow["com_error_mm"] == pytest.approx(10.0, abs=1.0)
    assert summary["limit_violations"] == 0
    assert report["summary"] == summary


def test_report_markdown_has_readable_tables(standing_episode, tmp_path):
    episodes = [episode(standing_episode, seed=s, speed=v) for s in (0, 1) for v in (1.0, 1.5)]
    episodes[3] |= {"fell": True, "fall_time_s": 2.5, "fall_reason": "Head touching the floor"}
    write_report(tmp_path, episodes, plots=["summary.png"])
    text = (tmp_path / "report.md").read_text()
    assert text.startswith("# nao-imitation evaluation")
    assert "## By playback speed" in text and "## Episodes" in text
    rows = [line for line in text.splitlines() if line.startswith("| both_arms_raise")]
    assert len(rows) == 4
    assert sum("no fall" in row for row in rows) == 3
    speed_rows = [line for line in text.splitlines() if line.startswith("| 1.5x |")]
    assert len(speed_rows) == 1 and "| 0.50 |" in speed_rows[0]  # fall rate 1 of 2
    assert "Head touching the floor" in text
    assert "![summary](summary.png)" in text
    # Every table row has as many cells as its header.
    for block in text.split("\n\n"):
        lines = [line for line in block.splitlines() if line.startswith("|")]
        if lines:
            assert len({line.count("|") for line in lines}) == 1, block


def test_bad_episode_records_are_refused_with_the_field_named(standing_episode, tmp_path):
    good = episode(standing_episode)
    missing = {k: v for k, v in good.items() if k != "zmp_margin_min_mm"}
    with pytest.raises(ReportError, match="zmp_margin_min_mm"):
        write_report(tmp_path, [missing])
    with pytest.raises(ReportError, match="fall_time_s"):
        write_report(tmp_path, [good | {"fell": True}])
    with pytest.raises(ReportError, match="seed"):
        write_report(tmp_path, [good | {"seed": "zero"}])
    assert not (tmp_path / "report.json").exists()  # nothing half-written
    (tmp_path / "broken.json").write_text('{"episodes": [')
    with pytest.raises(ReportError, match="broken.json"):
        load_report(tmp_path / "broken.json")


def test_plots_are_written(standing_episode, tmp_path):
    trace = standing_episode.trace.arrays()
    assert trace["time_s"].shape == (50,) and trace["com_xy_m"].shape == (50, 2)
    assert all(len(v) >= 4 for v in trace["support_vertices"])
    path = plot_episode(trace, tmp_path / "episode.png", title="standing", fall_time_s=0.5)
    image = imread(path)
    assert image.shape[0] > 400 and image.shape[1] > 800
    assert np.std(image[..., :3]) > 0.05  # not a blank canvas
    report = write_report(
        tmp_path,
        [episode(standing_episode, speed=v, fell=v > 1.5, fall_time_s=1.0 if v > 1.5 else None)
         for v in (1.0, 1.5, 2.0)],
    )  # fmt: skip
    summary = imread(plot_summary(report, tmp_path / "summary.png"))
    assert summary.shape[1] > 800 and np.std(summary[..., :3]) > 0.05


def test_the_report_records_the_settle_time_and_what_the_guard_gave_up(standing_episode, tmp_path):
    guard = {"settle_s": 1.5, "swing_limited_s": 0.0, "guard_events": 0}
    episodes = [episode(standing_episode, seed=s, **guard) for s in (0, 1, 2)]
    episodes[1] |= {"take": "kick_fast", "swing_limited_s": 0.72, "guard_events": 2}
    report = write_report(tmp_path, episodes)
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["summary"]["settle_s"] == 1.5
    (group,) = saved["summary"]["by_speed"]
    assert group["swing_limited_s"] == pytest.approx(0.72) and group["guard_events"] == 2
    assert [e["settle_s"] for e in saved["episodes"]] == [1.5] * 3
    load_report(tmp_path / "report.json")  # still a valid report
    text = (tmp_path / "report.md").read_text()
    assert "holds its last frame for 1.5 s" in text
    assert "## Feasibility guard" in text and "acted in 1 of 3 episodes" in text
    guard_rows = [line for line in text.splitlines() if line.startswith("| kick_fast | 1x")]
    assert guard_rows and any("| 0.72 | 2 |" in row for row in guard_rows)
    assert report["summary"] == saved["summary"]
