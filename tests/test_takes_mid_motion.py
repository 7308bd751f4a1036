"""Takes that start mid-motion: the person is already squatting, or already has a foot up.

A recording or a live stream may begin anywhere, not in the N-pose the calibration asks for.
The calibration then stands the bent trunk or legs up as in an ideal N-pose and puts the floor
under the standing foot (``retarget/calibration.py``). Checked in MuJoCo, as a person would:
the robot does not fall, keeps its feet where they are and its joints within their limits,
and ends the take in the pose it ends in when the take is played from its N-pose.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import play_recording

from nao_imitation_env.evaluation.takes import DEMO_TAKES_DIR
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.segments import SEGMENT_NAMES
from nao_imitation_env.human.take import Take
from nao_imitation_env.human.transforms import excerpt
from nao_imitation_env.robot.constants import HIP_OFFSET_Y_M
from nao_imitation_env.robot.model import NaoModel

_RIGHT_TOE = SEGMENT_NAMES.index("RightToe")


def _into(fraction: float):
    return lambda take: take.times[0] + fraction * take.duration_s


def _right_foot_highest(take: Take) -> float:
    return float(take.times[int(np.argmax(take.positions[:, _RIGHT_TOE, 2]))])


#: (take, start, the trunk and legs at the start are off the vertical by more than the
#: calibration's tolerance). At 30 % of the squat the knees are bent 60 deg and the trunk leans
#: 17 deg, under the tolerance: that lean is taken as the person's upright stance.
CASES = [
    pytest.param("squat", _into(0.3), False, id="squat-from-30%"),
    pytest.param("squat", _into(0.5), True, id="squat-from-50%"),
    pytest.param("kick", _right_foot_highest, True, id="kick-from-foot-highest"),
]


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


@pytest.mark.parametrize(("name", "start", "off_upright"), CASES)
def test_a_take_that_starts_mid_motion_is_imitated_standing(nao, name, start, off_upright):
    path = DEMO_TAKES_DIR / f"{name}.mvnx"
    take = read_mvnx(path)
    cut = excerpt(take, start(take))
    assert cut.times[0] > take.times[0] + 1.0
    record, soles, q_rad = play_recording(path, cut, 1.0, nao)

    assert not record["fell"], record["fall_reason"]
    assert record["limit_violations"] == 0
    # A foot that starts on the floor stays put: no sole slides more than 5 mm.
    grounded = soles[0, :, 2] < 0.002
    assert grounded.any()
    drift_m = np.linalg.norm(soles[:, grounded, :2] - soles[0, grounded, :2], axis=2)
    assert drift_m.max() < 0.005
    # Both feet end flat on the floor, side by side at the robot's stance width (the raised
    # foot of a take that starts on one leg comes down there).
    left, right = soles[-1]
    assert max(left[2], right[2]) < 0.002
    assert abs(left[0] - right[0]) < 0.02
    assert left[1] - right[1] == pytest.approx(2 * HIP_OFFSET_Y_M, abs=0.01)
    if off_upright:
        # The take ends in its N-pose; so does the robot, as when it plays the whole take (a
        # trunk or leg calibrated bent would read the upright one as bent the other way).
        _, _, q_whole_rad = play_recording(path, take, 1.0, nao)
        assert np.degrees(np.abs(q_rad[-1] - q_whole_rad[-1])).mean() < 2.0
