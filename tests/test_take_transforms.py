"""Mirrored copies of takes for held-out evaluation: written as MVNX, read back the same, and
mirroring twice gives the take back. Excerpts: the take from a later time on, as recorded.
Resized copies: every length scaled, every angle kept. Repeated takes: one longer session."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import numpy as np
import pytest
from conftest import PROJECT_ROOT, file_size_limit

from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.transforms import excerpt, mirrored, repeated, resized

KICK = PROJECT_ROOT / "mocap" / "demo" / "kick.mvnx"


def test_mirror_script_writes_the_mirrored_take(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "mirror_takes", PROJECT_ROOT / "train" / "mirror_takes.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main([str(KICK), "--out", str(tmp_path)]) == 0
    take = read_mvnx(KICK)
    copy = read_mvnx(tmp_path / "kick_mirrored.mvnx")
    expected = mirrored(take)
    np.testing.assert_allclose(copy.positions, expected.positions, atol=1e-6)
    np.testing.assert_allclose(copy.orientations, expected.orientations, atol=1e-6)
    # The kicking foot changes side: the right foot's contacts are now the left foot's.
    np.testing.assert_array_equal(copy.foot_contacts[:, [2, 3, 0, 1]], take.foot_contacts)
    twice = mirrored(mirrored(take))
    np.testing.assert_array_equal(twice.positions, take.positions)
    np.testing.assert_array_equal(twice.orientations, take.orientations)
    assert script.main([str(tmp_path / "absent.mvnx"), "--out", str(tmp_path)]) == 1


def test_mirror_script_names_the_copy_it_cannot_write_and_keeps_the_others(tmp_path):
    # A file-size limit makes the second, larger copy's write fail as on a full disk.
    small, large = PROJECT_ROOT / "mocap" / "demo" / "knee_raise_fast.mvnx", KICK
    done = subprocess.run(
        [sys.executable, "train/mirror_takes.py", str(small), str(large), "--out", str(tmp_path)],
        cwd=PROJECT_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=file_size_limit(400_000),
    )
    assert done.returncode == 1
    failed = tmp_path / "kick_mirrored.mvnx"
    assert done.stderr.strip().splitlines() == [
        f"mirror_takes: cannot write {failed}: File too large"
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["knee_raise_fast_mirrored.mvnx"]
    copy = read_mvnx(tmp_path / "knee_raise_fast_mirrored.mvnx")
    assert copy.num_frames == read_mvnx(small).num_frames


def test_an_excerpt_is_the_take_from_its_start_on_as_recorded():
    take = read_mvnx(KICK)
    cut = excerpt(take, 2.0)
    first = int(np.searchsorted(take.times, 2.0))
    assert cut.start_s == pytest.approx(2.0, abs=1.0 / take.frame_rate)
    assert cut.num_frames == take.num_frames - first
    np.testing.assert_array_equal(cut.times, take.times[first:])
    np.testing.assert_array_equal(cut.frame_indices, take.frame_indices[first:])
    for name in ("positions", "orientations", "joint_angles", "com", "foot_contacts"):
        np.testing.assert_array_equal(getattr(cut, name), getattr(take, name)[first:], name)
    assert cut.points == take.points and cut.frame_rate == take.frame_rate
    np.testing.assert_array_equal(take.times[:first], read_mvnx(KICK).times[:first])  # intact
    with pytest.raises(ValueError, match="after the take's last frame"):
        excerpt(take, take.times[-1] + 0.1)


def test_a_resized_take_scales_every_length_and_keeps_every_angle():
    take = read_mvnx(KICK)
    big = resized(take, 1.25)
    assert big.positions[0, :, 2].max() == pytest.approx(1.25 * take.positions[0, :, 2].max())
    for name in ("positions", "com", "velocities", "accelerations"):
        if getattr(take, name) is not None:
            np.testing.assert_allclose(getattr(big, name), 1.25 * getattr(take, name), err_msg=name)
    for pose in take.calibration:
        np.testing.assert_allclose(
            big.calibration[pose].positions, 1.25 * take.calibration[pose].positions
        )
    for segment, labels in take.points.items():
        for label, offset in labels.items():
            np.testing.assert_allclose(big.points[segment][label], 1.25 * np.asarray(offset))
    for name in ("orientations", "joint_angles", "angular_velocities", "foot_contacts", "times"):
        if getattr(take, name) is not None:
            np.testing.assert_array_equal(getattr(big, name), getattr(take, name), name)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="factor must be"):
            resized(take, bad)


def test_a_repeated_take_plays_its_frames_again_one_frame_period_after_its_end():
    take = read_mvnx(KICK)
    twice = repeated(take, 3)
    n = take.num_frames
    assert twice.num_frames == 3 * n
    period_s = 1.0 / take.frame_rate
    assert twice.times[n] == pytest.approx(take.times[-1] + period_s)
    assert np.all(np.diff(twice.times) > 0.0)
    np.testing.assert_array_equal(twice.frame_indices, np.arange(3 * n))
    for name in ("positions", "orientations", "joint_angles", "com", "foot_contacts"):
        np.testing.assert_array_equal(getattr(twice, name)[2 * n :], getattr(take, name), name)
    assert twice.duration_s == pytest.approx(3 * take.duration_s + 2 * period_s)
    assert repeated(take, 1).num_frames == n
    with pytest.raises(ValueError, match="at least 1"):
        repeated(take, 0)
