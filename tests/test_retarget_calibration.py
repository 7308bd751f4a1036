"""Human calibration on posed figures (known answers), on every real take and on synthetic takes."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from test_retarget_poses import ANKLE_HEIGHT_M, Poser, points, random_suit, rx, ry, rz

from nao_imitation_env.human import synth
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.segments import SEGMENT_NAMES
from nao_imitation_env.human.transforms import excerpt
from nao_imitation_env.retarget import CalibrationError, HumanCalibration
from nao_imitation_env.retarget.geometry import yaw_of
from nao_imitation_env.retarget.human_com import segment_com_world


@functools.cache
def _take(path):
    return read_mvnx(path)


def test_posed_figure_anywhere_in_the_world():
    # Turned by 50 deg and standing on a floor 0.76 m below the origin.
    frame = Poser(random_suit(3)).frame(world=rz(50.0), origin=(2.0, 1.0, -0.76))
    calib = HumanCalibration.from_frames([frame], points(random_suit(3)))
    assert np.allclose(calib.floor_z_world_m, -0.76, atol=1e-9)
    assert calib.pelvis_height_m == pytest.approx(0.91, abs=1e-9)
    assert np.allclose(calib.ankle_height_m, ANKLE_HEIGHT_M, atol=1e-9)
    assert math.degrees(yaw_of(calib.heading_world)) == pytest.approx(50.0, abs=1e-9)
    expected = {
        "hip_width": 0.18, "torso": 0.43 + 0.09, "shoulder_width": 0.36,
        "upper_arm": 0.30, "forearm": 0.25, "thigh": 0.42, "shank": 0.40, "hand": 0.095,
    }  # fmt: skip
    for name, value in expected.items():
        assert np.allclose(calib.lengths_m[name], value, atol=1e-9), name
    assert calib.foot_separation_m == pytest.approx(0.18, abs=1e-9)
    assert np.allclose(calib.heel_extent_m, 0.05) and np.allclose(calib.toe_extent_m, 0.23)
    assert calib.fallback_segments == ()
    # Every aligned frame is the body heading in the N-pose, whatever the suit's axes.
    rots = np.array([calib.reference_rotations[s] @ calib.alignment[s] for s in range(23)])
    assert np.allclose(rots, calib.heading_world, atol=1e-9)


def test_without_points_the_floor_is_estimated_below_the_ball_of_the_foot():
    calib = HumanCalibration.from_frames([Poser().frame(origin=(0, 0, 0.3))])
    assert not calib.has_points
    # 0.12 of the ankle-ball distance (0.188 m) below the ball joint at 0.31 m.
    assert np.allclose(calib.floor_z_world_m, 0.31 - 0.12 * math.hypot(0.17, 0.08), atol=1e-9)


def test_an_arm_that_does_not_hang_falls_back_to_the_ideal_npose():
    frame = Poser().frame([("LeftUpperArm", ry(-90.0))])
    calib = HumanCalibration.from_frames([frame], points())
    assert set(calib.fallback_segments) == {"LeftUpperArm", "LeftForeArm", "LeftHand"}
    # The ideal N-pose of MVN's axes: the left arm turned down by R_x(-90 deg).
    assert np.allclose(calib.reference_rotations[12], rx(-90.0), atol=1e-12)


def test_non_finite_frames_are_skipped_and_none_left_is_an_error():
    good = Poser().frame()
    bad = HumanFrame(0.0, np.full((23, 3), np.nan), good.orientations_wxyz)
    calib = HumanCalibration.from_frames([bad, good, bad], points())
    assert calib.num_frames == 1
    with pytest.raises(CalibrationError, match="none of the 2"):
        HumanCalibration.from_frames([bad, bad])


def test_a_body_lying_on_the_floor_is_rejected():
    frame = Poser().frame(world=ry(90.0), origin=(0.0, 0.0, 0.2))
    with pytest.raises(CalibrationError):
        HumanCalibration.from_frames([frame], points())


def test_every_real_take_calibrates(real_takes):
    assert {p.name for p in real_takes} >= {"both_hands_up.mvnx", "test_mocap.mvnx"}
    for path in real_takes:
        take = _take(path)
        calib = HumanCalibration.from_take(take)
        where = path.name
        assert 0.75 < calib.pelvis_height_m < 1.0, where
        assert np.all((0.06 < calib.ankle_height_m) & (calib.ankle_height_m < 0.12)), where
        for name, low, high in (
            ("thigh", 0.35, 0.5), ("shank", 0.35, 0.5), ("upper_arm", 0.25, 0.35),
            ("forearm", 0.2, 0.3), ("torso", 0.35, 0.6), ("shoulder_width", 0.25, 0.4),
        ):  # fmt: skip
            assert np.all((low < calib.lengths_m[name]) & (calib.lengths_m[name] < high)), name
        # Segment lengths from the joint centres agree with the file's own joint points.
        elbow = take.points["LeftUpperArm"]["jLeftElbow"]
        assert calib.lengths_m["upper_arm"][0] == pytest.approx(np.linalg.norm(elbow), abs=2e-3)
        knee = take.points["RightUpperLeg"]["jRightKnee"]
        assert calib.lengths_m["thigh"][1] == pytest.approx(np.linalg.norm(knee), abs=2e-3)
        # The floor lies under the ankles by about the ankle height of the take's foot model.
        ankle_to_heel = -take.points["LeftFoot"]["pLeftHeelFoot"][2]
        assert calib.ankle_height_m[0] == pytest.approx(ankle_to_heel, abs=0.02), where
        # Every real take starts standing: its trunk and legs are measured, not assumed.
        assert not {"Pelvis", "T8", "LeftUpperLeg", "RightUpperLeg", "LeftFoot", "RightFoot"} & set(
            calib.fallback_segments
        ), where


def test_real_takes_have_their_floor_where_their_world_puts_it(real_takes):
    by_name = {p.name: HumanCalibration.from_take(_take(p)) for p in real_takes}
    for name in ("both_hands_up.mvnx", "left_arm_up.mvnx", "bending_down.mvnx"):
        assert np.all(np.abs(by_name[name].floor_z_world_m) < 0.01), name
    # test_mocap: upper body only, pelvis pinned at the origin, feet at z = -0.76 m.
    mocap = by_name["test_mocap.mvnx"]
    assert np.all(mocap.floor_z_world_m < -0.8)
    assert 0.8 < mocap.pelvis_height_m < 0.95
    # It starts mid-gesture: its arms do not hang, so the ideal N-pose stands in for them.
    assert "LeftUpperArm" in mocap.fallback_segments


def test_segment_mass_com_matches_the_mvn_com_of_real_takes(real_takes):
    for path in real_takes:
        take = _take(path)
        calib = HumanCalibration.from_take(take)
        for i in range(0, take.num_frames, 10):
            com = segment_com_world(take.frame(i), calib)
            assert np.linalg.norm(com[:2] - take.com[i, :2]) < 0.015, (path.name, i)
            assert abs(com[2] - take.com[i, 2]) < 0.03, (path.name, i)


@pytest.mark.parametrize("motion", ["single_leg_stance_left", "squat"])
def test_synthetic_takes_calibrate_to_their_body(motion):
    take = synth.generate(motion)
    calib = HumanCalibration.from_take(take)
    assert calib.fallback_segments == ()
    assert np.allclose(calib.floor_z_world_m, 0.0, atol=2e-3)
    knee = take.points["LeftUpperLeg"]["jLeftKnee"]
    assert calib.lengths_m["thigh"][0] == pytest.approx(np.linalg.norm(knee), abs=1e-6)
    assert calib.pelvis_height_m == pytest.approx(take.positions[0, 0, 2], abs=0.01)


def _npose_and_excerpt(motion: str, frame_of):
    take = synth.generate(motion)
    start = take.times[frame_of(take)]
    return HumanCalibration.from_take(take), HumanCalibration.from_take(excerpt(take, start))


def test_a_take_that_starts_in_a_squat_calibrates_as_if_standing():
    pelvis_z = synth.generate("squat").positions[:, 0, 2]
    assert pelvis_z.min() < pelvis_z[0] - 0.2  # a deep squat
    npose, crouched = _npose_and_excerpt("squat", lambda take: int(np.argmin(pelvis_z)))
    # Knees bent and trunk leaning far over: both legs and the trunk stand in as in an N-pose.
    for group in (
        ("Pelvis", "T8", "Head"),
        *(f"{s}UpperLeg {s}Foot".split() for s in "Left Right".split()),
    ):
        assert set(group) <= set(crouched.fallback_segments)
    assert crouched.pelvis_height_m == pytest.approx(npose.pelvis_height_m, abs=5e-3)
    assert np.allclose(crouched.floor_z_world_m, npose.floor_z_world_m, atol=5e-3)
    assert np.allclose(crouched.ankle_height_m, npose.ankle_height_m, atol=5e-3)
    # The upright references stand in for the bent ones: a leg aligned in the crouch reads as
    # straight, in the N-pose as it should.
    thigh = SEGMENT_NAMES.index("LeftUpperLeg")
    assert np.allclose(
        crouched.reference_rotations[thigh], npose.reference_rotations[thigh], atol=0.02
    )


def test_a_take_that_starts_with_a_foot_up_puts_the_floor_under_the_standing_foot():
    right_toe = SEGMENT_NAMES.index("RightToe")

    def highest_foot(take):
        return int(np.argmax(take.positions[:, right_toe, 2]))

    take = synth.generate("kick")
    assert take.positions[highest_foot(take), right_toe, 2] > take.positions[0, right_toe, 2] + 0.1
    npose, kicking = _npose_and_excerpt("kick", highest_foot)
    assert "RightUpperLeg" in kicking.fallback_segments
    assert "LeftUpperLeg" not in kicking.fallback_segments
    assert np.allclose(kicking.floor_z_world_m, npose.floor_z_world_m, atol=5e-3)
    assert np.allclose(kicking.ankle_height_m, npose.ankle_height_m, atol=5e-3)
    assert np.allclose(kicking.foot_point_z_world_m, npose.foot_point_z_world_m, atol=5e-3)
    assert kicking.pelvis_height_m == pytest.approx(npose.pelvis_height_m, abs=5e-3)
