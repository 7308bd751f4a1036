"""A smaller or a larger performer: the robot does the same.

Real takes come from people of every size. NAO imitates the body scaled by the performer's own
calibrated proportions (segment lengths, pelvis height, feet), so the same motion performed by
a person 0.7 or 1.3 times as large must give the same robot motion: the same joint angles tick
by tick, the feet put, no fall, the same hand and CoM errors. Checked in MuJoCo on a real
whole-body take and a fast single-leg one, each played as recorded and resized
(:func:`~nao_imitation_env.human.transforms.resized`). The derivatives are dropped from every
play, as in the other invariance tests, so the plays differ in the lengths alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import PROJECT_ROOT, play_recording, without_derivatives

from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.transforms import resized
from nao_imitation_env.robot.model import NaoModel

DEMO = PROJECT_ROOT / "mocap" / "demo"


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


@pytest.mark.parametrize(
    ("where", "name", "speed"), [("real", "bending_down", 2.0), ("demo", "kick_fast", 3.0)]
)
def test_a_smaller_or_larger_performer_gives_the_same_robot_motion(
    real_takes_dir: Path, nao, where: str, name: str, speed: float
):
    path = (real_takes_dir if where == "real" else DEMO) / f"{name}.mvnx"
    take = without_derivatives(read_mvnx(path))
    plain, plain_soles, plain_q = play_recording(path, take, speed, nao)
    for factor in (0.7, 1.3):
        record, soles, q_rad = play_recording(path, resized(take, factor), speed, nao)
        assert not record["fell"] and record["limit_violations"] == 0, factor
        assert q_rad.shape == plain_q.shape, factor
        # The same joint angles at every tick, and so the same feet.
        gap_deg = np.degrees(np.abs(q_rad - plain_q))
        assert gap_deg.mean() < 0.01 and gap_deg.max() < 0.1, (factor, gap_deg.max())
        np.testing.assert_allclose(soles, plain_soles, atol=1e-4)
        # The stance foot stayed put (the kick's swing foot moves, the other one not).
        drift_m = np.linalg.norm(soles[:, :, :2] - soles[0, :, :2], axis=2)
        assert drift_m.min(axis=1).max() < 0.005, factor
        assert record["hand_error_mm"] == pytest.approx(plain["hand_error_mm"], abs=0.1)
        assert record["com_error_mm"] == pytest.approx(plain["com_error_mm"], abs=0.1)
