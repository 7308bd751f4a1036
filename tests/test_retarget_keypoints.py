"""Keypoints of real frames: the shortcuts taken per frame give exactly the reference results."""

from __future__ import annotations

import numpy as np

from nao_imitation_env.human import rotations
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.segments import segment_index
from nao_imitation_env.retarget import HumanCalibration, human_keypoints
from nao_imitation_env.retarget.keypoints import rotation_matrices


def test_rotation_matrices_equal_to_matrix_bit_for_bit(real_takes):
    for path in real_takes:
        q = read_mvnx(path).orientations
        reference = rotations.to_matrix(q)
        batched = rotation_matrices(q)
        assert batched.shape == q.shape[:-1] + (3, 3)
        assert batched.tobytes() == reference.tobytes(), path.name
        for i in (0, len(q) // 2, len(q) - 1):  # one frame at a time, as the retargeter calls it
            one = rotation_matrices(q[i])
            assert one.flags.c_contiguous
            assert one.tobytes() == rotations.to_matrix(q[i]).tobytes(), (path.name, i)


def test_rotation_matrices_of_unnormalised_and_zero_component_quaternions():
    q = np.array(
        [
            [2.0, 0.0, 0.0, 0.0],  # identity, scaled
            [0.0, 0.0, -0.0, 3.0],  # half turn about z, scaled, a negative zero
            [0.5, -0.5, 0.5, -0.5],
            [1e-3, 0.7, 0.0, -0.7],
        ]
    )
    m = rotation_matrices(q)
    assert m.tobytes() == rotations.to_matrix(q).tobytes()
    np.testing.assert_allclose(m[0], np.eye(3), atol=0)
    np.testing.assert_allclose(m[1], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    np.testing.assert_allclose(
        m @ np.swapaxes(m, -1, -2), np.tile(np.eye(3), (4, 1, 1)), atol=1e-12
    )


def test_centres_are_the_midpoints_of_the_joint_pairs(real_takes):
    feet = [segment_index("LeftFoot"), segment_index("RightFoot")]
    for path in real_takes:
        take = read_mvnx(path)
        calib = HumanCalibration.from_take(take)
        for i in range(0, take.num_frames, max(1, take.num_frames // 10)):
            kp = human_keypoints(take.frame(i), calib)
            assert kp.hip_centre.tobytes() == kp.hip.mean(axis=0).tobytes()
            assert kp.shoulder_centre.tobytes() == kp.shoulder.mean(axis=0).tobytes()
            np.testing.assert_array_equal(kp.ankle, take.positions[i, feet])
