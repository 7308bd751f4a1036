"""Joint mapping: signs and conventions on posed figures, and NAO forward kinematics (pinocchio)
reproducing the human's segment directions on constructed poses and on the real takes."""

from __future__ import annotations

import functools
import math

import numpy as np
import pinocchio as pin
import pytest
from test_retarget_poses import Poser, points, random_suit, rx, ry, rz

from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.retarget import HumanCalibration, human_keypoints, map_joints
from nao_imitation_env.retarget.body import PELVIS, TORSO
from nao_imitation_env.robot.constants import JOINT_NAMES, MODEL_XML, Q_MAX_RAD, Q_MIN_RAD

J = {name: i for i, name in enumerate(JOINT_NAMES)}
DEG = math.pi / 180.0


def mapped(turns, suit=None, world=None, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    poser = Poser(suit)
    calib = HumanCalibration.from_frames([poser.frame(world=world, origin=origin)], points(suit))
    kp = human_keypoints(poser.frame(turns, world=world, origin=origin), calib)
    return map_joints(kp, calib).q_unclipped_rad


def test_npose_is_arms_down_elbows_forward_legs_straight():
    q = mapped([])
    # NAO's zero pose has the arms forward, so hanging arms are ShoulderPitch = +90 deg; the
    # 8.1 deg ShoulderRoll puts NAO's offset elbow right under the shoulder.
    for side, s in (("L", 1), ("R", -1)):
        assert q[J[side + "ShoulderPitch"]] == pytest.approx(math.pi / 2, abs=1e-9)
        assert q[J[side + "ShoulderRoll"]] == pytest.approx(-s * math.atan2(15, 105), abs=1e-9)
        assert q[J[side + "ElbowYaw"]] == pytest.approx(-s * math.pi / 2, abs=1e-9)
        assert q[J[side + "ElbowRoll"]] == pytest.approx(0.0, abs=1e-9)
        assert q[J[side + "WristYaw"]] == pytest.approx(0.0, abs=1e-9)
    legs_and_head = [i for n, i in J.items() if "Shoulder" not in n and "Elbow" not in n]
    assert np.allclose(q[legs_and_head], 0.0, atol=1e-9)


@pytest.mark.parametrize(
    ("turns", "expected_deg"),
    [
        ([("LeftUpperArm", ry(-90))], {"LShoulderPitch": 0.0}),  # raised forward
        ([("LeftUpperArm", ry(-180))], {"LShoulderPitch": -90.0}),  # raised overhead
        ([("RightUpperArm", ry(-90))], {"RShoulderPitch": 0.0}),
        ([("LeftUpperArm", rx(60))], {"LShoulderRoll": 60.0 - 8.13}),  # out sideways
        ([("RightUpperArm", rx(-60))], {"RShoulderRoll": -60.0 + 8.13}),
        ([("LeftForeArm", ry(-90))], {"LElbowRoll": -90.0, "LElbowYaw": -90.0}),  # elbow bent
        ([("RightForeArm", ry(-90))], {"RElbowRoll": 90.0, "RElbowYaw": 90.0}),
        ([("Head", rz(30))], {"HeadYaw": 30.0, "HeadPitch": 0.0}),  # look left
        ([("Head", ry(20))], {"HeadPitch": 20.0, "HeadYaw": 0.0}),  # look down
        ([("LeftLowerLeg", ry(60))], {"LKneePitch": 60.0, "LAnklePitch": 0.0}),  # knee bent
        ([("RightLowerLeg", ry(45))], {"RKneePitch": 45.0, "RHipPitch": 0.0}),
        ([("LeftUpperLeg", ry(-45))], {"LHipPitch": -45.0, "LKneePitch": 0.0}),  # thigh fwd
        ([("LeftUpperLeg", rx(20))], {"LHipRoll": 20.0}),  # leg out sideways
        ([("RightUpperLeg", rx(-20))], {"RHipRoll": -20.0}),
        ([("LeftFoot", ry(-20))], {"LAnklePitch": -20.0, "LAnkleRoll": 0.0}),  # toes up
        ([("LeftFoot", rx(10))], {"LAnkleRoll": 10.0, "LAnklePitch": 0.0}),
    ],
)
def test_single_joint_poses_give_the_expected_nao_angle(turns, expected_deg):
    q = mapped(turns)
    for name, deg in expected_deg.items():
        assert q[J[name]] == pytest.approx(deg * DEG, abs=0.5 * DEG), name


def test_forearm_twist_turns_the_wrist_and_nothing_else():
    # The left forearm hangs along -z: turning it by -40 deg about z is a +40 deg turn about
    # the forearm's own axis (elbow to wrist), NAO's WristYaw axis.
    q0 = mapped([])
    q = mapped([("LeftForeArm", rz(-40))])
    assert q[J["LWristYaw"]] == pytest.approx(40 * DEG, abs=0.5 * DEG)
    others = [i for n, i in J.items() if n != "LWristYaw"]
    assert np.allclose(q[others], q0[others], atol=1e-6)


def test_thighs_turned_inward_give_positive_hip_yaw_pitch_on_both_sides():
    q = mapped([("LeftUpperLeg", rz(-20)), ("RightUpperLeg", rz(20))])
    assert q[J["LHipYawPitch"]] == q[J["RHipYawPitch"]]
    assert q[J["LHipYawPitch"]] > 10 * DEG


def test_a_suit_with_other_segment_axes_maps_the_same():
    # Calibrating on the N-pose makes the mapping independent of the suit's segment frames.
    pose = [
        ("LeftUpperArm", ry(-70) @ rx(20)),
        ("LeftForeArm", ry(-60)),
        ("RightUpperArm", rx(-30)),
        ("Head", rz(-25) @ ry(10)),
        ("LeftUpperLeg", ry(-30)),
        ("LeftLowerLeg", ry(50)),
        ("RightFoot", ry(15)),
    ]
    q_mvn = mapped(pose)
    q_suit = mapped(pose, suit=random_suit(1))
    assert np.allclose(q_suit, q_mvn, atol=1e-9)


def test_heading_and_origin_of_the_world_do_not_matter():
    pose = [("LeftUpperArm", ry(-70)), ("RightForeArm", ry(-45)), ("LeftLowerLeg", ry(30))]
    q = mapped(pose)
    q_moved = mapped(pose, world=rz(137.0), origin=(3.0, -2.0, -0.76))
    assert np.allclose(q, q_moved, atol=1e-9)


def test_angles_outside_the_limits_are_clipped_and_reported():
    poser = Poser()
    calib = HumanCalibration.from_frames([poser.frame()], points())
    # Knee bent backwards and head turned further than NAO's HeadYaw range.
    kp = human_keypoints(poser.frame([("LeftLowerLeg", ry(-40)), ("Head", rz(150))]), calib)
    m = map_joints(kp, calib)
    assert np.all(m.q_rad >= Q_MIN_RAD) and np.all(m.q_rad <= Q_MAX_RAD)
    assert m.clipped[J["LKneePitch"]] and m.q_rad[J["LKneePitch"]] == Q_MIN_RAD[J["LKneePitch"]]
    assert m.clipped[J["HeadYaw"]] and m.q_rad[J["HeadYaw"]] == Q_MAX_RAD[J["HeadYaw"]]
    assert m.q_rad[J["LHipYawPitch"]] == m.q_rad[J["RHipYawPitch"]]


# --- NAO forward kinematics -------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _model():
    model = pin.buildModelFromMJCF(str(MODEL_XML))
    q_index = np.array([model.joints[model.getJointId(n)].idx_q for n in JOINT_NAMES])
    return model, model.createData(), q_index


#: NAO link (frame a -> frame b), human segment (point a -> point b), side, human parent body.
LINKS = {
    "upper arm": (("LShoulder", "LElbow"), ("RShoulder", "RElbow"), ("shoulder", "elbow"), TORSO),
    "forearm": (("LElbow", "l_wrist"), ("RElbow", "r_wrist"), ("elbow", "wrist"), TORSO),
    "thigh": (("LThigh", "LTibia"), ("RThigh", "RTibia"), ("hip", "knee"), PELVIS),
    "shank": (("LTibia", "l_ankle"), ("RTibia", "r_ankle"), ("knee", "ankle"), PELVIS),
}


def link_errors_deg(kp, q_rad) -> dict[str, float]:
    """Angle between each NAO link (torso frame, by FK) and its human segment (in the human's
    thorax or pelvis frame), per link and side."""
    model, data, q_index = _model()
    q = pin.neutral(model)
    q[q_index] = q_rad
    pin.framesForwardKinematics(model, data, q)

    def at(name: str) -> np.ndarray:
        return data.oMf[model.getFrameId(name)].translation

    out = {}
    for link, (left, right, (a, b), parent) in LINKS.items():
        for k, (fa, fb) in enumerate((left, right)):
            nao_dir = at(fb) - at(fa)
            human = kp.aligned[parent].T @ (getattr(kp, b)[k] - getattr(kp, a)[k])
            c = nao_dir @ human / np.linalg.norm(nao_dir) / np.linalg.norm(human)
            out[f"{'LR'[k]} {link}"] = math.degrees(math.acos(min(1.0, max(-1.0, c))))
    return out


def test_fk_of_mapped_angles_follows_random_feasible_poses():
    rng = np.random.default_rng(7)
    poser = Poser()
    calib = HumanCalibration.from_frames([poser.frame()], points())
    for _ in range(30):
        u = rng.uniform
        # Elbows and knees bend as hinges (in the N-pose, before the limb is turned).
        turns = [
            ("LeftForeArm", ry(u(-80, -25))),
            ("RightForeArm", ry(u(-80, -25))),
            ("LeftLowerLeg", ry(u(0, 90))),
            ("RightLowerLeg", ry(u(0, 90))),
            ("LeftUpperArm", ry(u(-150, 20)) @ rx(u(0, 60))),
            ("RightUpperArm", ry(u(-150, 20)) @ rx(u(-60, 0))),
            ("LeftUpperLeg", ry(u(-60, 10)) @ rx(u(-10, 25))),
            ("RightUpperLeg", ry(u(-60, 10)) @ rx(u(-25, 10))),
        ]
        kp = human_keypoints(poser.frame(turns), calib)
        errors = link_errors_deg(kp, map_joints(kp, calib).q_rad)
        for name, err in errors.items():
            # NAO's forearm is matched relative to its offset elbow (8.1 deg); the shanks follow
            # the knees' planes only as far as the one HipYawPitch shared by both legs allows.
            limit = {"forearm": 9.0, "shank": 10.0}.get(name.split(" ", 1)[1], 0.5)
            assert err < limit, (name, err, errors)


@functools.cache
def _take(path):
    return read_mvnx(path)


def test_fk_of_mapped_angles_follows_the_real_takes(real_takes):
    for path in real_takes:
        take = _take(path)
        calib = HumanCalibration.from_take(take)
        errors: dict[str, list[float]] = {}
        for i in range(0, take.num_frames, 3):
            kp = human_keypoints(take.frame(i), calib)
            for name, err in link_errors_deg(kp, map_joints(kp, calib).q_rad).items():
                errors.setdefault(name, []).append(err)
        for name, errs in errors.items():
            errs = np.array(errs)
            if "forearm" in name:
                # The elbow offset (8.1 deg) and the carrying angle of a supinated straight arm
                # (no NAO joint; up to 40 deg on raised arms) are not reproduced.
                assert np.median(errs) < 15.0 and errs.max() < 50.0, (path.name, name)
            else:
                assert errs.max() < 5.0, (path.name, name, errs.max())
