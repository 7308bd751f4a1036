"""CoM retargeting by the normalised offset between the feet (eq. 3.10-3.13), base height
by the pelvis ratio (eq. 3.14-3.16)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_imitation_env.balance import (
    NAO_FOOT_EXTENT,
    BalanceInputError,
    FootExtent,
    SupportPhase,
    SupportPolygon,
    base_height_ratio,
    human_foot_extent,
    normalized_offset,
    retarget_base_height,
    retarget_com,
)
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.segments import segment_index

# A person facing +x, ankles 20 cm apart; NAO facing +x, ankles 10 cm apart (support frame).
L_H, R_H = np.array([0.0, 0.1]), np.array([0.0, -0.1])
L_R, R_R = np.array([0.0, 0.05]), np.array([0.0, -0.05])
# A human foot range with NAO's proportions (so "over the ankle line" maps to "over it").
SCALE = 1.6
HUMAN = FootExtent(
    back_m=SCALE * NAO_FOOT_EXTENT.back_m, forward_m=SCALE * NAO_FOOT_EXTENT.forward_m
)


def robot_com(com_h, left_h=L_H, right_h=R_H, left_r=L_R, right_r=R_R, extent=HUMAN, **kw):
    return retarget_com(com_h, left_h, right_h, left_r, right_r, human_extent=extent, **kw)


def test_midway_maps_to_midway_and_over_a_foot_to_over_that_foot():
    mid = robot_com(np.array([0.0, 0.0]))
    assert float(mid.offset) == pytest.approx(0.5)
    np.testing.assert_allclose(mid.com_robot_m, [0.0, 0.0], atol=1e-15)
    left = robot_com(L_H)
    assert float(left.offset) == pytest.approx(0.0)
    np.testing.assert_allclose(left.com_robot_m, L_R, atol=1e-15)
    right = robot_com(np.array([0.0, -0.1]))
    np.testing.assert_allclose(right.com_robot_m, R_R, atol=1e-15)
    # A quarter of the way from left to right stays a quarter of the way.
    quarter = robot_com(np.array([0.0, 0.05])).com_robot_m
    np.testing.assert_allclose(quarter, [0.0, 0.025], atol=1e-15)


def test_forward_offset_maps_the_foot_ranges():
    # Human CoM at the front of its range -> robot CoM at the front of its soles (eq. 3.12-3.13).
    front = robot_com(np.array([HUMAN.forward_m, 0.0]))
    assert float(front.forward_offset) == pytest.approx(1.0)
    np.testing.assert_allclose(front.com_robot_m, [NAO_FOOT_EXTENT.forward_m, 0.0])
    back = robot_com(np.array([-HUMAN.back_m, 0.03]))
    np.testing.assert_allclose(back.com_robot_m, [-NAO_FOOT_EXTENT.back_m, 0.015])
    # Halfway up the human range is halfway up the robot's: o' = 0.5.
    half = robot_com(np.array([(HUMAN.forward_m - HUMAN.back_m) / 2, 0.0]))
    expected = 0.5 * (NAO_FOOT_EXTENT.forward_m + NAO_FOOT_EXTENT.back_m) - NAO_FOOT_EXTENT.back_m
    assert float(half.forward_robot_m) == pytest.approx(expected)
    # With other proportions the ankle line maps affinely (the thesis's formula, not a scaling).
    other = FootExtent(back_m=0.05, forward_m=0.15)
    d = float(robot_com(np.zeros(2), extent=other).forward_robot_m)
    assert d == pytest.approx(0.05 / 0.2 * 0.162 - 0.048)


def test_clipped_beyond_the_feet_unless_asked_not_to():
    far = robot_com(np.array([1.0, -0.5]))
    assert float(far.offset) == 1.0 and float(far.forward_offset) == 1.0
    np.testing.assert_allclose(far.com_robot_m, R_R + [NAO_FOOT_EXTENT.forward_m, 0.0])
    raw = robot_com(np.array([0.0, -0.3]), clip=False)
    assert float(raw.offset) == pytest.approx(2.0)
    np.testing.assert_allclose(raw.com_robot_m, [0.0, -0.15], atol=1e-15)


def test_invariant_to_the_human_world_frame_and_follows_the_robot_frame():
    rng = np.random.default_rng(11)
    com_h = rng.uniform(-0.05, 0.05, (20, 2))
    base = robot_com(com_h)
    yaw, shift = 0.8, np.array([3.0, -1.0])
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    moved = robot_com(com_h @ rot.T + shift, L_H @ rot.T + shift, R_H @ rot.T + shift)
    np.testing.assert_allclose(moved.com_robot_m, base.com_robot_m, atol=1e-12)
    # Robot feet given in a rotated frame: the result is the same point in that frame.
    in_frame = robot_com(com_h, left_r=L_R @ rot.T + shift, right_r=R_R @ rot.T + shift)
    np.testing.assert_allclose(in_frame.com_robot_m, base.com_robot_m @ rot.T + shift, atol=1e-12)


def test_staggered_feet_use_the_line_between_them():
    left, right = np.array([0.1, 0.1]), np.array([-0.1, -0.1])  # left foot ahead
    com = np.array([0.0, 0.0])
    assert float(normalized_offset(com, left, right)) == pytest.approx(0.5)
    # 3D points are accepted (z ignored).
    assert float(normalized_offset([0.05, 0.05, 0.9], [*left, 0.1], [*right, 0.1])) == 0.25


def test_coincident_feet_are_flagged_not_nan():
    out = robot_com(np.array([0.02, 0.0]), left_h=np.zeros(2), right_h=np.zeros(2))
    assert bool(out.degenerate)
    assert float(out.offset) == 0.5
    np.testing.assert_allclose(out.com_robot_m, [0.0, 0.0])
    with pytest.raises(BalanceInputError):
        FootExtent(back_m=0.0, forward_m=0.0)
    with pytest.raises(BalanceInputError):
        robot_com(np.zeros(4))


def test_human_foot_extent():
    extent = human_foot_extent(np.array([0.0, 0.1, 0.18]), np.array([0.12, 0.19, 0.12]))
    assert extent.forward_m == pytest.approx(0.15)
    assert extent.back_m == pytest.approx(0.33 * 0.15)
    with pytest.raises(BalanceInputError):
        human_foot_extent(np.zeros(3), np.zeros(3))


def test_base_height_follows_the_pelvis_by_the_height_ratio():
    # Eq. 3.15 the right way up: the robot moves by h_R / h_H of the human's pelvis motion.
    ratio = base_height_ratio(robot_base_height_m=0.333, human_pelvis_height_m=0.95)
    assert ratio == pytest.approx(0.333 / 0.95)
    pelvis = np.array([0.95, 0.85, 0.75, 0.95])
    base = retarget_base_height(pelvis, pelvis_z0_human_m=0.95, base_z0_robot_m=0.333, ratio=ratio)
    np.testing.assert_allclose(base, [0.333, 0.333 - 0.1 * ratio, 0.333 - 0.2 * ratio, 0.333])
    with pytest.raises(BalanceInputError):
        base_height_ratio(0.333, 0.0)


def test_real_take_com_maps_between_the_robot_feet(real_takes_dir):
    # bending_down: the performer stands with both feet flat and bends forward at the hips.
    take = read_mvnx(real_takes_dir / "bending_down.mvnx")
    pos = take.positions
    la, lb = segment_index("LeftFoot"), segment_index("LeftToe")
    ra = segment_index("RightFoot")
    extent = human_foot_extent(pos[0, la], pos[0, lb])
    out = retarget_com(take.com, pos[:, la], pos[:, ra], L_R, R_R, human_extent=extent)
    # Weight on both feet (shifting toward the right one as they bend, o from 0.52 to 0.72):
    # the offset stays strictly between the feet, and every target is on the robot's soles.
    assert np.all((out.offset > 0.2) & (out.offset < 0.8))
    assert np.ptp(out.offset) > 0.1
    double = SupportPolygon.from_feet(SupportPhase.DOUBLE, [*L_R, 0.0], [*R_R, 0.0])
    assert np.all(double.contains(out.com_robot_m))
    assert not np.any(out.degenerate)
    # Bending forward at the hips moves the hips back: the CoM target moves, it is not frozen.
    assert np.ptp(out.forward_robot_m) > 0.005


def test_one_frame_and_batch_agree():
    # Single frames take a float path, batches a numpy path: same numbers.
    rng = np.random.default_rng(5)
    n = 200
    com = rng.uniform(-0.3, 0.3, (n, 2))
    left, right = rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-0.2, 0.2, (n, 2))
    left_r, right_r = rng.uniform(-0.1, 0.1, (n, 2)), rng.uniform(-0.1, 0.1, (n, 2))
    right[:5] = left[:5]  # some coincident human feet
    for clip in (True, False):
        batch = retarget_com(com, left, right, left_r, right_r, human_extent=HUMAN, clip=clip)
        for k in range(n):
            one = retarget_com(
                com[k], left[k], right[k], left_r[k], right_r[k], human_extent=HUMAN, clip=clip
            )
            np.testing.assert_allclose(one.com_robot_m, batch.com_robot_m[k], atol=1e-12)
            assert float(one.offset) == pytest.approx(float(batch.offset[k]), abs=1e-12)
            assert float(one.forward_offset) == pytest.approx(float(batch.forward_offset[k]))
            assert bool(one.degenerate) == bool(batch.degenerate[k])
