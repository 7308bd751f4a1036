"""A performer who turns and walks while gesturing: the robot imitates the gesture, not the walk.

Real takes not in the shared folder may have the performer turn round or drift across the
room during a take. NAO imitates the body relative to the human's feet (the support frame), so
the turn and the drift must change nothing the robot does: it keeps its feet where they are,
stays up, and its hands follow as they do for the same gesture without the turn. Checked in
MuJoCo on real takes, each played as recorded and as if its performer had turned half round
and walked about a metre over its length: every segment and the CoM rotated and moved frame
by frame, from the first frame on, which stays as recorded (so does the calibration). The
derivatives are dropped from both plays, as they would no longer match.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import play_recording, without_derivatives

from nao_imitation_env.human import rotations
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.take import Take
from nao_imitation_env.robot.model import NaoModel


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def turning_and_walking(take: Take, yaw_rad: float, walk_m: np.ndarray) -> Take:
    """``take`` as if its performer turned by ``yaw_rad`` about the vertical through the
    first frame's feet and walked ``walk_m`` (x, y) over the take, both smoothly from the
    first frame (unchanged) to the last."""
    u = np.linspace(0.0, 1.0, take.num_frames)
    u = u * u * (3.0 - 2.0 * u)  # smoothstep: starts and ends at rest
    yaw = yaw_rad * u
    c, s = np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros_like(u), np.ones_like(u)
    rot = np.stack([c, -s, zero, s, c, zero, zero, zero, one], axis=1).reshape(-1, 3, 3)
    pivot = np.append(take.positions[0, :, :2].mean(axis=0), 0.0)
    shift = u[:, None] * np.append(walk_m, 0.0)
    positions = np.einsum("tij,tsj->tsi", rot, take.positions - pivot) + pivot + shift[:, None]
    q_yaw = np.stack([np.cos(yaw / 2), zero, zero, np.sin(yaw / 2)], axis=1)
    orientations = rotations.multiply(
        np.broadcast_to(q_yaw[:, None], take.orientations.shape), take.orientations
    )
    com = None
    if take.com is not None:
        com = np.einsum("tij,tj->ti", rot, take.com - pivot) + pivot + shift
    return without_derivatives(
        dataclasses.replace(take, positions=positions, orientations=orientations, com=com)
    )


@pytest.mark.parametrize(("name", "speed"), [("left_arm_up", 1.0), ("bending_down", 2.0)])
def test_a_performer_turning_half_round_and_walking_changes_nothing_the_robot_does(
    real_takes_dir: Path, nao, name: str, speed: float
):
    path = real_takes_dir / f"{name}.mvnx"
    take = read_mvnx(path)
    plain, plain_soles, _ = play_recording(path, without_derivatives(take), speed, nao)
    moved = turning_and_walking(take, np.pi, np.array([0.8, -0.5]))
    # The performer really turned and walked: the last frame's pelvis is far from the first's.
    assert np.linalg.norm(moved.positions[-1, 0, :2] - take.positions[-1, 0, :2]) > 0.5
    record, soles, _ = play_recording(path, moved, speed, nao)

    assert not record["fell"] and record["limit_violations"] == 0
    # The feet stayed put: no sole moved more than 5 mm over the episode.
    drift_m = np.linalg.norm(soles[:, :, :2] - soles[0, :, :2], axis=2)
    assert drift_m.max() < 0.005
    np.testing.assert_allclose(soles, plain_soles, atol=1e-3)
    # The hands followed the gesture as they do without the turn.
    assert record["hand_error_mm"] == pytest.approx(plain["hand_error_mm"], abs=1.0)
    assert record["com_error_mm"] == pytest.approx(plain["com_error_mm"], abs=1.0)
