"""The same motion recorded at another frame rate: the robot does the same.

MVN exports at 60, 120 or 240 Hz, and older systems lower; the controller samples the take at
its own 50 Hz. A motion recorded at any of these rates must give the same robot motion, no
fall and the feet put. Checked in MuJoCo on bundled motions generated at 25 to 120 Hz against
the same motion at 240 Hz: a fast single-leg kick at 3x and fast arm swings at 3x.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import play_recording

from nao_imitation_env.human import synth
from nao_imitation_env.robot.model import NaoModel


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


@pytest.mark.parametrize("name", ["kick_fast", "arm_swings_fast"])
def test_a_motion_recorded_at_another_frame_rate_gives_the_same_robot_motion(nao, name: str):
    path = Path(f"{name}.mvnx")  # names the episode only: the takes are generated here
    fine, fine_soles, fine_q = play_recording(path, synth.generate(name, rate_hz=240.0), 3.0, nao)
    for rate_hz in (120.0, 60.0, 25.0):
        take = synth.generate(name, rate_hz=rate_hz)
        record, soles, q_rad = play_recording(path, take, 3.0, nao)
        assert not record["fell"] and record["limit_violations"] == 0, rate_hz
        assert q_rad.shape == fine_q.shape, rate_hz
        # Linear interpolation of coarser frames differs a little, most at the fastest turns.
        gap_deg = np.degrees(np.abs(q_rad - fine_q))
        assert gap_deg.mean() < 0.25 and np.percentile(gap_deg, 99) < 3.0, (rate_hz, gap_deg.max())
        # At every tick one sole at least is where it started: the stance foot stayed put.
        drift_m = np.linalg.norm(soles[:, :, :2] - soles[0, :, :2], axis=2)
        assert drift_m.min(axis=1).max() < 0.005, rate_hz
        # A foot that swung lands within 5 mm of where it lands at 240 Hz.
        np.testing.assert_allclose(soles[-1], fine_soles[-1], atol=5e-3)
        assert record["hand_error_mm"] == pytest.approx(fine["hand_error_mm"], abs=1.0), rate_hz
