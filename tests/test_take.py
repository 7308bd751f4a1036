"""Take: frames, interpolation (linear and slerp), and TakeSource playback at speed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nao_imitation_env.human import HumanSource, Take, TakeSource, rotations
from nao_imitation_env.human.mvnx import read_mvnx


@pytest.fixture(scope="module")
def take(real_takes) -> Take:
    """The longest real take."""
    return read_mvnx(max(real_takes, key=lambda p: p.stat().st_size))


def angle_between(q0, q1) -> np.ndarray:
    """Rotation angle from q0 to q1, 2 atan2(|v|, |w|) of q0^-1 q1 (accurate for small angles)."""
    d = rotations.multiply(rotations.conjugate(rotations.normalize(q0)), rotations.normalize(q1))
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


def tiny_take(joint_z_deg=(0.0, 90.0), contacts=((1, 1, 1, 1), (0, 0, 1, 1))) -> Take:
    """Two frames 0.1 s apart: everything moves by known amounts."""
    positions = np.zeros((2, 23, 3))
    positions[1] = 1.0
    q0 = np.tile([1.0, 0.0, 0.0, 0.0], (23, 1))
    half = math.radians(90.0) / 2
    q1 = np.tile([math.cos(half), 0.0, 0.0, math.sin(half)], (23, 1))  # 90 deg about z
    joints = np.zeros((2, 22, 3))
    joints[:, :, 2] = np.deg2rad(np.array(joint_z_deg))[:, None]
    return Take(
        frame_rate=10.0,
        times=np.array([0.5, 0.6]),
        positions=positions,
        orientations=np.stack([q0, q1]),
        joint_angles=joints,
        com=np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 1.0]]),
        foot_contacts=np.array(contacts, dtype=bool),
    )


def test_frame_returns_the_arrays_of_that_frame(take):
    for i in (0, take.num_frames // 3, -1):
        frame = take.frame(i)
        np.testing.assert_array_equal(frame.positions_world_m, take.positions[i])
        np.testing.assert_array_equal(frame.orientations_wxyz, take.orientations[i])
        np.testing.assert_array_equal(frame.joint_angles_rad, take.joint_angles[i])
        assert frame.time_s == take.times[i]
        assert frame.sample == i % take.num_frames
    with pytest.raises(IndexError):
        take.frame(take.num_frames)
    assert take.duration_s == pytest.approx(take.times[-1] - take.times[0])


def test_frame_at_recorded_times_is_the_recorded_frame(take):
    for i in (0, 1, take.num_frames // 2, take.num_frames - 1):
        a, b = take.frame_at(float(take.times[i])), take.frame(i)
        np.testing.assert_array_equal(a.positions_world_m, b.positions_world_m)
        np.testing.assert_allclose(a.orientations_wxyz, b.orientations_wxyz, atol=1e-12)


def test_frame_at_is_clamped_at_both_ends(take):
    before, after = take.frame_at(take.times[0] - 5.0), take.frame_at(take.times[-1] + 5.0)
    np.testing.assert_array_equal(before.positions_world_m, take.positions[0])
    np.testing.assert_array_equal(after.positions_world_m, take.positions[-1])
    assert after.time_s == take.times[-1]


def test_interpolation_between_two_frames():
    t = tiny_take()
    mid = t.frame_at(0.55)
    np.testing.assert_allclose(mid.positions_world_m, 0.5)
    np.testing.assert_allclose(mid.com_world_m, [0.1, 0.0, 1.0])
    np.testing.assert_allclose(mid.joint_angles_rad[:, 2], math.radians(45.0))
    half = math.radians(45.0) / 2
    np.testing.assert_allclose(mid.orientations_wxyz[0], [math.cos(half), 0, 0, math.sin(half)])
    np.testing.assert_array_equal(mid.foot_contacts, [True, True, True, True])  # earlier frame
    quarter = t.frame_at(0.525)
    assert angle_between(quarter.orientations_wxyz[0], t.orientations[0, 0]) == pytest.approx(
        math.radians(22.5)
    )
    assert t.frame_at(0.6).foot_contacts.tolist() == [False, False, True, True]


def test_frame_at_rejects_a_non_finite_time():
    with pytest.raises(ValueError, match="finite"):
        tiny_take().frame_at(float("nan"))


def test_joint_angles_interpolate_the_short_way_across_180_degrees():
    mid = tiny_take(joint_z_deg=(170.0, -170.0)).frame_at(0.55)
    assert abs(abs(math.degrees(mid.joint_angles_rad[0, 2])) - 180.0) < 1e-9


def test_interpolated_real_frames_lie_between_their_neighbours(take):
    i = take.num_frames // 2
    t0, t1 = take.times[i], take.times[i + 1]
    frame = take.frame_at(t0 + 0.3 * (t1 - t0))
    expected = 0.7 * take.positions[i] + 0.3 * take.positions[i + 1]
    np.testing.assert_allclose(frame.positions_world_m, expected, atol=1e-12)
    q0, q1 = take.orientations[i], take.orientations[i + 1]
    np.testing.assert_allclose(np.linalg.norm(frame.orientations_wxyz, axis=1), 1.0, atol=1e-12)
    total = angle_between(q0, q1)
    np.testing.assert_allclose(angle_between(q0, frame.orientations_wxyz), 0.3 * total, atol=1e-6)
    assert frame.sample == i


unit = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 0.1
)


@settings(max_examples=80, deadline=None)
@given(unit, unit, st.floats(0.0, 1.0))
def test_slerp_moves_along_the_short_arc_at_constant_speed(a, b, u):
    q0, q1 = rotations.normalize(np.array(a)), rotations.normalize(np.array(b))
    q = rotations.slerp(q0, q1, u)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    total = angle_between(q0, q1)
    assert angle_between(q0, q) == pytest.approx(u * total, abs=1e-6)
    assert angle_between(q, q1) == pytest.approx((1 - u) * total, abs=1e-6)
    flipped = rotations.slerp(q0, -q1, u)
    assert angle_between(q, flipped) == pytest.approx(0.0, abs=1e-6)


def test_take_source_plays_at_speed(take):
    assert isinstance(TakeSource(take), HumanSource)
    source = TakeSource(take, speed=2.0, start_s=10.0)
    assert source.latest(9.99) is None
    for now in (10.0, 10.3, 10.0 + take.duration_s / 4):
        expected = take.frame_at(take.start_s + (now - 10.0) * 2.0)
        np.testing.assert_array_equal(
            source.latest(now).positions_world_m, expected.positions_world_m
        )
    assert not source.finished(10.0 + take.duration_s / 2 - 0.01)
    assert source.finished(10.0 + take.duration_s / 2)
    np.testing.assert_array_equal(source.latest(1e6).positions_world_m, take.positions[-1])
    slow = TakeSource(take, speed=0.5)
    np.testing.assert_array_equal(
        slow.latest(1.0).positions_world_m, take.frame_at(take.start_s + 0.5).positions_world_m
    )


def test_take_source_loops(take):
    source = TakeSource(take, speed=1.0, loop=True)
    later = source.latest(take.duration_s + 0.25)
    np.testing.assert_allclose(
        later.positions_world_m, take.frame_at(take.start_s + 0.25).positions_world_m
    )
    assert not source.finished(1e9)


@pytest.mark.parametrize("speed", [0.0, 0.49, 3.01, float("nan"), -1.0])
def test_take_source_rejects_unsupported_speeds(take, speed):
    with pytest.raises(ValueError, match="speed"):
        TakeSource(take, speed=speed)


def test_take_checks_shapes_and_times():
    good = tiny_take()
    with pytest.raises(ValueError, match="positions"):
        Take(
            frame_rate=10.0,
            times=good.times,
            positions=np.zeros((3, 23, 3)),
            orientations=good.orientations,
        )
    with pytest.raises(ValueError, match="strictly increasing"):
        Take(
            frame_rate=10.0,
            times=np.array([0.6, 0.5]),
            positions=good.positions,
            orientations=good.orientations,
        )
    with pytest.raises(ValueError, match="foot_contacts"):
        Take(
            frame_rate=10.0,
            times=good.times,
            positions=good.positions,
            orientations=good.orientations,
            foot_contacts=np.zeros((2, 3), bool),
        )
