"""Segment-wise scaling (thesis eq. 6.6): NAO's lengths exactly, the human's directions exactly."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from test_retarget_poses import Poser, points, ry

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.human import synth
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.retarget import (
    NAO_SEGMENTS,
    HumanCalibration,
    human_keypoints,
    scale_to_robot,
)
from nao_imitation_env.retarget.support import human_support_frame, robot_soles

SG = NAO_SEGMENTS


def segments(body, human, phase):
    """(name, robot parent, robot child, human parent, human child, NAO length) of the tree."""
    out = [
        ("torso", body.hip_centre, body.shoulder_centre, human.hip_centre,
         human.shoulder_centre, SG.torso_m),
        ("neck", body.shoulder_centre, body.head, human.shoulder_centre, human.head, SG.neck_m),
    ]  # fmt: skip
    for k in range(2):
        out += [
            ("shoulder", body.shoulder_centre, body.shoulder[k], human.shoulder_centre,
             human.shoulder[k], SG.shoulder_offset_y_m),
            ("upper arm", body.shoulder[k], body.elbow[k], human.shoulder[k], human.elbow[k],
             SG.upper_arm_m),
            ("forearm+hand", body.elbow[k], body.hand[k], human.elbow[k], human.hand[k],
             SG.forearm_hand_m),
            ("foot", body.sole[k], body.ankle[k], human.sole[k], human.ankle[k],
             SG.foot_height_m),
            ("shank", body.ankle[k], body.knee[k], human.ankle[k], human.knee[k], SG.tibia_m),
            ("thigh", body.knee[k], body.hip[k], human.knee[k], human.hip[k], SG.thigh_m),
        ]  # fmt: skip
        stance = phase == SupportPhase.DOUBLE or (phase == SupportPhase.LEFT) == (k == 0)
        if not stance:
            out.append(("swing hip", body.hip_centre, body.hip[k], human.hip_centre, human.hip[k],
                        SG.hip_offset_y_m))  # fmt: skip
    return out


def check_scaled(human, phase, right_weight=0.5):
    soles = robot_soles(phase, 0.05)
    body = scale_to_robot(human, phase, soles, right_weight)
    for name, a, b, ha, hb, length in segments(body, human, phase):
        v, hv = b - a, hb - ha
        assert np.linalg.norm(v) == pytest.approx(length, abs=1e-12), name
        cos = v @ hv / np.linalg.norm(v) / np.linalg.norm(hv)
        assert cos == pytest.approx(1.0, abs=1e-12), name
    if phase != SupportPhase.DOUBLE:
        stance = 0 if phase == SupportPhase.LEFT else 1
        assert np.allclose(body.sole[stance], 0.0)
        hip_c = body.hip[stance] + SG.hip_offset_y_m * (human.hip_centre - human.hip[stance]) / (
            np.linalg.norm(human.hip_centre - human.hip[stance])
        )
        assert np.allclose(body.hip_centre, hip_c, atol=1e-12)
    else:
        assert np.allclose(body.sole, soles)
    return body


def test_npose_scales_to_nao_standing_straight():
    poser = Poser()
    calib = HumanCalibration.from_frames([poser.frame()], points())
    kp = human_keypoints(poser.frame(), calib)
    _, r, o = human_support_frame(SupportPhase.DOUBLE, kp, calib)
    body = check_scaled(kp.expressed_in(r, o), SupportPhase.DOUBLE)
    # Both legs vertical: the hip centre is NAO's straight-leg hip height above the floor, and
    # the hands hang beside the thighs, forearm + hand below the elbows.
    assert np.allclose(body.hip_centre, [0.0, 0.0, SG.leg_m], atol=1e-12)
    assert body.hand[0, 2] == pytest.approx(
        SG.leg_m + SG.torso_m - SG.upper_arm_m - SG.forearm_hand_m, abs=1e-12
    )


def test_a_raised_arm_moves_only_its_hand():
    poser = Poser()
    calib = HumanCalibration.from_frames([poser.frame()], points())
    kp = human_keypoints(poser.frame([("LeftUpperArm", ry(-180.0))]), calib)
    _, r, o = human_support_frame(SupportPhase.DOUBLE, kp, calib)
    body = check_scaled(kp.expressed_in(r, o), SupportPhase.DOUBLE)
    top = SG.leg_m + SG.torso_m
    assert body.hand[0, 2] == pytest.approx(top + SG.upper_arm_m + SG.forearm_hand_m, abs=1e-9)
    assert body.hand[1, 2] == pytest.approx(top - SG.upper_arm_m - SG.forearm_hand_m, abs=1e-9)


@functools.cache
def _take(path):
    return read_mvnx(path)


def test_real_takes_scale_to_nao_lengths_along_human_directions(real_takes):
    for path in real_takes:
        take = _take(path)
        calib = HumanCalibration.from_take(take)
        for i in range(0, take.num_frames, 7):
            kp = human_keypoints(take.frame(i), calib)
            _, r, o = human_support_frame(SupportPhase.DOUBLE, kp, calib)
            check_scaled(
                kp.expressed_in(r, o), SupportPhase.DOUBLE, right_weight=i / take.num_frames
            )


@pytest.mark.parametrize("phase", [SupportPhase.LEFT, SupportPhase.RIGHT])
def test_single_support_scales_up_the_stance_leg_and_down_the_swing_leg(phase):
    take = synth.generate("kick")
    calib = HumanCalibration.from_take(take)
    for i in range(0, take.num_frames, 25):
        kp = human_keypoints(take.frame(i), calib)
        _, r, o = human_support_frame(phase, kp, calib)
        check_scaled(kp.expressed_in(r, o), phase)
