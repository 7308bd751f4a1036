"""A session of a minute: the feet stay put and the tracking does not wear.

A live session lasts minutes, not the seconds of a recorded take. Whatever accumulates from
tick to tick (the plan's soles, re-anchoring, the leg-gain estimate, the balance filter's
state) must not carry the robot away or wear its tracking down. Checked in MuJoCo on a real take
played eight times in a row (:func:`~nao_imitation_env.human.transforms.repeated`, 59 s of
arm raises): no fall, the soles within 1 cm of where they started, and the hands following in
the last repetition nearly as well as in the first. Nearly: MuJoCo's friction has no static
regime, so while the arms move the soles creep (about 5 mm in this minute; 0.6 mm at most standing
still), and the whole robot with them, away from the targets (README, "Status and known
limits").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from conftest import without_derivatives

from nao_imitation_env.evaluation.episode import run_episode
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.transforms import repeated
from nao_imitation_env.robot.model import NaoModel

REPEATS = 8


def test_a_minute_of_arm_raises_keeps_the_feet_put_and_the_hands_following(real_takes_dir: Path):
    path = real_takes_dir / "both_hands_up.mvnx"
    take = repeated(without_derivatives(read_mvnx(path)), REPEATS)
    assert take.duration_s > 55.0
    soles, hand_mm, time_s = [], [], []

    def on_tick(loop):
        soles.append(loop.truth.sole_world_m)
        hand_mm.append(loop.metrics.tick["hand_error_mm"])
        time_s.append(loop.source.take_time(loop.sim.time_s) if loop.source else -1.0)

    record = run_episode(path, 1.0, seed=1, nao=NaoModel.load(), take=take, on_tick=on_tick)
    assert not record["fell"] and record["limit_violations"] == 0
    soles = np.array(soles)
    drift_m = np.linalg.norm(soles[:, :, :2] - soles[0, :, :2], axis=2)
    assert drift_m.max() < 0.010, drift_m.max()
    # The hands follow in the last repetition within the soles' creep of the first.
    span_s = take.duration_s / REPEATS
    time_s, hand_mm = np.array(time_s), np.array(hand_mm, dtype=float)
    first = hand_mm[(time_s >= 0.0) & (time_s < span_s)]
    last = hand_mm[(time_s >= take.duration_s - span_s) & (time_s <= take.duration_s)]
    assert len(first) > 300 and len(last) > 300
    assert np.nanmean(last) < np.nanmean(first) + 1000.0 * drift_m.max(), (
        np.nanmean(first),
        np.nanmean(last),
    )
