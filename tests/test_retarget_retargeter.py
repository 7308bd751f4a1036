"""The retargeter end to end: real takes (what a person checks on them), synthetic single-leg
stances (the lift-off waits for the CoM), and bad or incomplete input."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from nao_imitation_env.balance import SupportPhase, SupportPolygon
from nao_imitation_env.human import synth
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.retarget import HumanCalibration, RetargetConfig, Retargeter, retarget_take
from nao_imitation_env.retarget.retargeter import STAND_COM_FORWARD_M, STAND_TORSO_HEIGHT_M
from nao_imitation_env.robot.constants import JOINT_NAMES, Q_MAX_RAD, Q_MIN_RAD

J = {name: i for i, name in enumerate(JOINT_NAMES)}


@functools.cache
def _targets(path):
    return read_mvnx(path), retarget_take(read_mvnx(path))


def _by_name(real_takes, name):
    matches = [p for p in real_takes if p.name == name]
    if not matches:
        pytest.fail(f"{name} is not among the real takes")
    return _targets(matches[0])


def _stack(targets, attr):
    return np.array([getattr(t, attr) for t in targets])


def test_every_real_take_stays_in_double_support_with_finite_targets(real_takes):
    for path in real_takes:
        take, targets = _targets(path)
        assert len(targets) == take.num_frames
        assert all(t.valid and t.support_phase == SupportPhase.DOUBLE for t in targets)
        assert all(t.human.phase == SupportPhase.DOUBLE for t in targets)
        for t in targets:
            for value in (t.hands_support_m, t.com_ref_support_m, t.base_rotation_support,
                          t.head_rotation_support, t.q_human_rad):  # fmt: skip
                assert np.all(np.isfinite(value)), path.name
            assert np.all(t.q_human_rad >= Q_MIN_RAD) and np.all(t.q_human_rad <= Q_MAX_RAD)
            assert t.q_human_rad[J["LHipYawPitch"]] == t.q_human_rad[J["RHipYawPitch"]]
            assert t.swing_foot_position_support_m is None


def test_both_hands_up_hand_targets_rise_and_fall_with_the_human(real_takes):
    _, targets = _by_name(real_takes, "both_hands_up.mvnx")
    robot = _stack(targets, "hands_support_m")[:, :, 2]
    human = np.array([t.human.hands_support_m[:, 2] for t in targets])
    for k in range(2):
        assert np.corrcoef(robot[:, k], human[:, k])[0, 1] >= 0.95
        assert robot[:, k].max() - robot[0, k] > 0.2  # up by most of NAO's arm
        assert abs(robot[-1, k] - robot[0, k]) < 0.03  # and back down


def test_left_arm_up_moves_only_the_left_arm(real_takes):
    _, targets = _by_name(real_takes, "left_arm_up.mvnx")
    hands = _stack(targets, "hands_support_m")
    left_travel = np.ptp(hands[:, 0], axis=0).max()
    right_travel = np.ptp(hands[:, 1], axis=0).max()
    # The right hand only sways with the body (7 cm for the person, 2.4 cm at NAO's scale).
    assert left_travel > 0.3 and right_travel < 0.03 and left_travel > 10 * right_travel
    q = _stack(targets, "q_human_rad")
    right_arm = [J[n] for n in ("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll")]
    assert np.ptp(q[:, right_arm], axis=0).max() < 0.2
    assert np.ptp(q[:, J["LShoulderPitch"]]) > 1.5
    # The left arm goes up and out: pitch from hanging (+90 deg) to above the horizontal.
    assert q[0, J["LShoulderPitch"]] > 1.4 and q[:, J["LShoulderPitch"]].min() < 0.0


def test_bending_down_pitches_the_base_and_flexes_the_hips(real_takes):
    _, targets = _by_name(real_takes, "bending_down.mvnx")
    pitch = _stack(targets, "base_rpy_rad")[:, 1]
    q = _stack(targets, "q_human_rad")
    top = int(np.argmax(pitch))
    assert pitch[top] > 0.4 and abs(pitch[0]) < 0.1  # forward (nose down) is +pitch
    for side in "LR":
        assert q[top, J[side + "HipPitch"]] < -0.5  # thigh forward relative to the pelvis
    # The head drops 0.4 m: the scaled head comes down and forward.
    heads = np.array([t.human.scaled.head for t in targets])
    assert heads[top, 2] < heads[0, 2] - 0.05 and heads[top, 0] > heads[0, 0] + 0.05


def test_test_mocap_upper_body_take_keeps_the_robot_standing(real_takes):
    take, targets = _by_name(real_takes, "test_mocap.mvnx")
    assert take.metadata.configuration == "UpperBody"
    assert np.allclose(_stack(targets, "base_height_m"), STAND_TORSO_HEIGHT_M)
    assert np.allclose(_stack(targets, "com_ref_support_m"), [STAND_COM_FORWARD_M, 0.0])
    assert np.allclose(_stack(targets, "base_rpy_rad"), 0.0)
    assert np.ptp(_stack(targets, "hands_support_m")[:, 0], axis=0).max() > 0.03
    # Its legs are not tracked: the hand targets hang from NAO's own hips, not from the
    # recording's static legs (pitched 17 deg back with the pelvis).
    hip_centres = np.array([t.human.scaled.hip_centre for t in targets])
    assert np.allclose(hip_centres[:, :2], 0.0)


def test_base_height_follows_a_squat_scaled_by_the_leg_ratio():
    take = synth.generate("squat")
    targets = retarget_take(take)
    pelvis = np.array([t.human.pelvis_height_m for t in targets])
    base = _stack(targets, "base_height_m")
    ratio = (0.04519 + 0.1029 + 0.1) / pelvis[0]
    expected = np.clip(STAND_TORSO_HEIGHT_M + ratio * (pelvis - pelvis[0]), 0.23, None)
    assert np.allclose(base, expected, atol=1e-9)
    assert base.min() < STAND_TORSO_HEIGHT_M - 0.06


@pytest.mark.parametrize(
    ("motion", "stance"),
    [
        ("single_leg_stance_left", SupportPhase.LEFT),
        ("single_leg_stance_right", SupportPhase.RIGHT),
    ],
)
def test_single_support_begins_only_once_the_com_is_over_the_stance_foot(motion, stance):
    take = synth.generate(motion)
    targets = retarget_take(take)
    phases = np.array([t.support_phase for t in targets])
    assert set(phases.tolist()) == {SupportPhase.DOUBLE, stance}
    single = np.flatnonzero(phases == stance)
    first, last = single[0], single[-1]
    assert np.all(np.diff(single) == 1)  # one lift, one landing
    side = "left" if stance == SupportPhase.LEFT else "right"
    sole = SupportPolygon.from_foot(side, np.zeros(3), frame="support")
    for t in targets[first : last + 1]:
        # Support frame at the stance sole: the CoM reference stays over that foot.
        assert sole.shrink(0.01).contains(t.com_ref_support_m)
    # Before the lift the human's CoM had already moved over the stance foot (offset 0 = left).
    o = targets[first].human.com_offset
    assert o < 0.2 if stance == SupportPhase.LEFT else o > 0.8
    # The lifted foot follows the human's (10 cm, NAO scale about 3 cm) and lands flat.
    heights = np.array([t.swing_foot_position_support_m[2] for t in targets[first : last + 1]])
    assert heights.min() >= 0.0 and heights.max() > 0.02
    landing = targets[last]
    assert landing.swing_foot_position_support_m[2] <= 0.002 + 1e-9
    assert np.allclose(landing.swing_foot_rotation_support, np.eye(3), atol=0.05)
    assert targets[last + 1].support_phase == SupportPhase.DOUBLE
    # The support frame jumps to the stance sole and back; seen from that sole, the hand
    # targets move on smoothly (under 2 mm per frame, as in the frames around the switches).
    k = 0 if stance == SupportPhase.LEFT else 1
    hands = np.array([t.hands_support_m - t.robot_soles_support_m[k] for t in targets])
    for i in (first, last + 1):
        assert np.linalg.norm(hands[i] - hands[i - 1], axis=1).max() < 0.002


def test_kick_swing_foot_goes_forward_and_keeps_clear_of_the_stance_foot():
    targets = retarget_take(synth.generate("kick"))
    swing = [t for t in targets if t.support_phase == SupportPhase.LEFT]
    assert swing and all(t.swing_side == "right" for t in swing)
    pos = np.array([t.swing_foot_position_support_m for t in swing])
    assert pos[:, 0].max() > 0.08 and pos[:, 2].max() > 0.05
    assert np.all(pos[:, 1] <= -0.09 + 1e-12)


def test_non_finite_frames_are_rejected_and_the_last_targets_held():
    take = synth.generate("left_arm_raise")
    r = Retargeter.for_take(take)
    frames = [take.frame(i) for i in range(0, 200, 10)]
    bad = dataclasses.replace(frames[5], positions_world_m=np.full((23, 3), np.nan))
    out = [r.step(f) for f in frames[:5]]
    held = r.step(bad)
    assert not held.valid and "rejected" in held.status and held.time_s == bad.time_s
    assert np.array_equal(held.hands_support_m, out[-1].hands_support_m)
    nxt = r.step(frames[6])
    assert nxt.valid and r.rejected_frames == 1


def test_a_stream_starting_with_garbage_gives_nothing_until_a_good_frame():
    take = synth.generate("squat")
    r = Retargeter(points=take.points)
    nan = HumanFrame(0.0, np.full((23, 3), np.nan), np.full((23, 4), np.nan))
    assert r.step(nan) is None
    t = r.step(take.frame(0))
    assert t is not None and t.valid and r.calibration is not None


def test_frames_without_com_joint_angles_or_contacts_still_retarget():
    take = synth.generate("weight_shift_left")
    calib = HumanCalibration.from_take(take)
    full, bare = Retargeter(calib), Retargeter(calib)
    for i in range(0, take.num_frames, 4):
        f = take.frame(i)
        a = full.step(f)
        b = bare.step(dataclasses.replace(f, com_world_m=None, joint_angles_rad=None,
                                          foot_contacts=None))  # fmt: skip
        assert b.human.com_from_segments and not a.human.com_from_segments
        assert np.linalg.norm(a.com_ref_support_m - b.com_ref_support_m) < 0.005
        assert np.allclose(a.hands_support_m, b.hands_support_m)
        assert a.support_phase == b.support_phase == SupportPhase.DOUBLE


def test_config_rejects_nonsense():
    with pytest.raises(ValueError, match="robot_half_foot_separation_m"):
        RetargetConfig(robot_half_foot_separation_m=-0.05)


def test_stand_height_is_the_models_stand_keyframe():
    from nao_imitation_env.robot import NaoModel

    assert NaoModel.load().stand_qpos()[2] == pytest.approx(STAND_TORSO_HEIGHT_M, abs=1e-6)


@pytest.mark.parametrize("motion", sorted(synth.MOTIONS))
def test_targets_are_continuous_on_synthetic_takes(motion):
    take = synth.generate(motion)
    targets = retarget_take(take)
    dt = np.diff(take.times)
    q = _stack(targets, "q_human_rad")
    # rad/s: no branch jumps (a person's kicking or stamping knee turns at up to about 20).
    fast = motion in ("kick_fast", "knee_raise_fast", "stamp")
    assert np.max(np.abs(np.diff(q, axis=0)) / dt[:, None]) < (25.0 if fast else 10.0)
    # Hands seen from a sole that never lifts (a point fixed on the floor in every frame).
    fixed = 1 if any(t.support_phase == SupportPhase.RIGHT for t in targets) else 0
    soles = _stack(targets, "robot_soles_support_m")[:, fixed : fixed + 1]
    hands = _stack(targets, "hands_support_m") - soles
    speed = np.linalg.norm(np.diff(hands, axis=0), axis=2) / dt[:, None]
    assert speed.max() < 2.5  # m/s, NAO scale: the arm swings reach 1.8


def test_joint_targets_have_no_branch_jumps_on_real_takes(real_takes):
    for path in real_takes:
        take, targets = _targets(path)
        if take.num_frames < 2:
            continue
        q = _stack(targets, "q_human_rad")
        rate = np.max(np.abs(np.diff(q, axis=0)) / np.diff(take.times)[:, None])
        # 31 rad/s is left_arm_up's wrist turning over 3 frames as its elbow bends out of the
        # hinge plane; a branch jump of an angle would show as 100 rad/s and more.
        assert rate < 40.0, path.name
