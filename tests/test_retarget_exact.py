"""The per-frame retargeting math, bit for bit against a reference written one arm, one leg and
one matrix at a time (the formulas of :mod:`nao_imitation_env.retarget.joint_map`'s docstring),
on real takes: the stacked products and float shortcuts of the fast code change no result."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_imitation_env.balance.support_phase import FOOT_POINT_SEGMENTS, SupportPhaseDetector
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.retarget import HumanCalibration, human_keypoints
from nao_imitation_env.retarget import geometry as geo
from nao_imitation_env.retarget.body import HEAD, LIMBS, PELVIS, TORSO
from nao_imitation_env.retarget.joint_map import (
    ELBOW_BEND_PLANE_RAD,
    ELBOW_OFFSET_ANGLE_RAD,
    ELBOW_PLANE_COS,
    HIP_YAW_PITCH_AXES,
    _elbow_correction,  # unchanged by the stacking: the reference uses it as it is
    map_joints,
)
from nao_imitation_env.robot import constants as nao

_N_UA = [geo.rot_y(math.pi / 2.0) @ geo.rot_x(-s * math.pi / 2.0) for s in (1.0, -1.0)]
_INDEX = {name: i for i, name in enumerate(nao.JOINT_NAMES)}
_BLEND = (math.sin(math.radians(10.0)), math.sin(math.radians(30.0)))


def _arm(t, kp, calib, k, wrist_npose):
    s = 1.0 if k == 0 else -1.0
    d = geo.unit(t.T @ (kp.elbow[k] - kp.shoulder[k]))
    line_roll = math.asin(max(-1.0, min(1.0, float(d[1]))))
    pitch = math.atan2(-d[2], d[0])
    r_d = geo.rot_y(pitch) @ geo.rot_z(line_roll)
    f_ua = kp.aligned[LIMBS[k].upper_arm]
    yaw_twist = geo.best_angle_about_x(r_d.T @ t.T @ f_ua @ _N_UA[k])
    correction = _elbow_correction(np.array(calib.forearm_in_upper_arm[k]))
    e = _N_UA[k].T @ (correction @ f_ua.T @ geo.unit(kp.wrist[k] - kp.elbow[k]))
    bend = math.acos(max(-1.0, min(1.0, float(e[0]))))
    plane = math.atan2(-s * e[2], -s * e[1])
    w = geo.smoothstep(bend, *ELBOW_BEND_PLANE_RAD) * geo.smoothstep(
        math.cos(plane), *ELBOW_PLANE_COS
    )
    elbow_roll = (1.0 - w) * math.atan2(float(e[1]), float(e[0])) - w * s * bend
    elbow_yaw = geo.wrap_angle(yaw_twist + w * plane)
    r_e = r_d @ geo.rot_x(elbow_yaw) @ geo.rot_z(elbow_roll)
    b_fa = t.T @ kp.aligned[LIMBS[k].forearm] @ _N_UA[k] @ wrist_npose
    wrist_yaw = geo.best_angle_about_x(r_e.T @ b_fa)
    return pitch, line_roll - s * ELBOW_OFFSET_ANGLE_RAD, elbow_yaw, elbow_roll, wrist_yaw


def _leg(p, kp, k, hyp):
    r_a = geo.AxisRotation(HIP_YAW_PITCH_AXES[k])(hyp)
    d = r_a.T @ geo.unit(p.T @ (kp.knee[k] - kp.hip[k]))
    roll_dir = math.atan2(d[1], -d[2])
    if abs(roll_dir) > math.pi / 2.0:
        roll_dir = geo.wrap_angle(roll_dir + math.pi)
    g = r_a.T @ p.T @ kp.aligned[LIMBS[k].thigh][:, 1]
    roll_hinge = math.atan2(g[2], g[1])
    w = geo.smoothstep(math.hypot(d[1], d[2]), *_BLEND)
    hip_roll = roll_hinge + w * geo.wrap_angle(roll_dir - roll_hinge)
    r_roll = geo.rot_x(hip_roll)
    d = r_roll.T @ d
    hip_pitch = math.atan2(-d[0], -d[2])
    r_t = r_a @ r_roll @ geo.rot_y(hip_pitch)
    u = r_t.T @ geo.unit(p.T @ (kp.ankle[k] - kp.knee[k]))
    knee = math.atan2(-u[0], -u[2])
    m = (r_t @ geo.rot_y(knee)).T @ p.T @ kp.aligned[LIMBS[k].foot]
    ankle_pitch = math.atan2(-m[2, 0], m[0, 0])
    ankle_roll = geo.best_angle_about_x(geo.rot_y(ankle_pitch).T @ m)
    return hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll


def reference_q(kp, calib, wrist_yaw_npose_rad=0.0) -> np.ndarray:
    """(24,) unclipped joint angles, one arm, one leg and one product at a time."""
    t, p = kp.aligned[TORSO], kp.aligned[PELVIS]
    q = np.zeros(nao.N_JOINTS)
    f = (t.T @ kp.aligned[HEAD])[:, 0]
    q[_INDEX["HeadYaw"]] = math.atan2(f[1], f[0])
    q[_INDEX["HeadPitch"]] = math.atan2(-f[2], math.hypot(f[0], f[1]))
    names = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")
    for k, side in enumerate("LR"):
        angles = _arm(t, kp, calib, k, geo.rot_x(wrist_yaw_npose_rad))
        q[[_INDEX[side + n] for n in names]] = angles
    g = [(p.T @ kp.aligned[LIMBS[k].thigh])[:, 1] for k in range(2)]
    hyp = 0.5 * (
        math.atan2(math.sqrt(2.0) * g[0][0], g[0][1] + g[0][2])
        + math.atan2(-math.sqrt(2.0) * g[1][0], g[1][1] - g[1][2])
    )
    i = _INDEX["LHipYawPitch"]
    hyp_clipped = float(np.clip(hyp, nao.Q_MIN_RAD[i], nao.Q_MAX_RAD[i]))
    names = ("HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")
    for k, side in enumerate("LR"):
        q[_INDEX[side + "HipYawPitch"]] = hyp
        q[[_INDEX[side + n] for n in names]] = _leg(p, kp, k, hyp_clipped)
    return q


@pytest.fixture(scope="module")
def frames_and_calibrations(real_takes):
    out = []
    for path in real_takes:
        take = read_mvnx(path)
        calib = HumanCalibration.from_take(take)
        step = max(1, take.num_frames // 150)  # ~150 frames spread over each take
        out.append((path.name, calib, [take.frame(i) for i in range(0, take.num_frames, step)]))
    return out


def test_joint_map_equals_the_one_at_a_time_reference_bit_for_bit(frames_and_calibrations):
    checked = 0
    for name, calib, frames in frames_and_calibrations:
        for wrist_npose in (0.0, 0.3):
            for frame in frames:
                kp = human_keypoints(frame, calib)
                mapping = map_joints(kp, calib, wrist_npose)
                reference = reference_q(kp, calib, wrist_npose)
                assert mapping.q_unclipped_rad.tobytes() == reference.tobytes(), name
                clipped = np.clip(reference, nao.Q_MIN_RAD, nao.Q_MAX_RAD)
                assert mapping.q_rad.tobytes() == clipped.tobytes(), name
                checked += 1
    assert checked > 500


def test_support_phase_detector_speeds_equal_the_numpy_means_bit_for_bit(real_takes):
    """The least-squares slope of the window with ``mean`` as numpy computes it."""
    checked = 0
    for path in real_takes:
        take = read_mvnx(path)
        detector = SupportPhaseDetector()
        window = detector.config.speed_window_s
        history = []
        for i in range(take.num_frames):
            frame = take.frame(i)
            detector.update(frame.time_s, frame.positions_world_m, frame.foot_contacts)
            if detector.rejected:
                continue
            z = frame.positions_world_m[list(FOOT_POINT_SEGMENTS), 2]
            history = [(t, h) for t, h in history if t >= frame.time_s - window - 1e-9]
            history.append((frame.time_s, z))
            if len(history) < 2:
                continue
            times = np.array([t for t, _ in history])
            heights = np.array([h for _, h in history])
            centred = times - times.mean()
            speed = centred @ (heights - heights.mean(axis=0)) / float(centred @ centred)
            assert detector._speed.tobytes() == speed.tobytes(), (path.name, i)
            checked += 1
    assert checked > 1000


def test_rotation_helpers_equal_the_direct_formulas_bit_for_bit(frames_and_calibrations):
    """``matrix_from_rpy`` as ``R_z @ R_y @ R_x`` of three rotation arrays, ``rpy_from_matrix``
    and ``yaw_of`` as numpy-indexed formulas, on the segment frames of the real takes."""
    for _, calib, frames in frames_and_calibrations:
        for frame in frames[::5]:
            for r in human_keypoints(frame, calib).aligned:
                rpy = geo.rpy_from_matrix(r)
                expected = np.array(
                    [
                        math.atan2(float(r[2, 1]), float(r[2, 2])),
                        math.asin(max(-1.0, min(1.0, -float(r[2, 0])))),
                        math.atan2(float(r[1, 0]), float(r[0, 0])),
                    ]
                )
                assert rpy.tobytes() == expected.tobytes()
                direct = geo.rot_z(rpy[2]) @ geo.rot_y(rpy[1]) @ geo.rot_x(rpy[0])
                assert geo.matrix_from_rpy(rpy).tobytes() == direct.tobytes()
                assert geo.yaw_of(r) == math.atan2(r[1, 0], r[0, 0])


def test_nominal_robot_soles_are_shared_read_only():
    from nao_imitation_env.balance.phase import SupportPhase
    from nao_imitation_env.retarget.support import robot_soles

    a = 0.05
    expected = {
        SupportPhase.DOUBLE: [[0.0, a, 0.0], [0.0, -a, 0.0]],
        SupportPhase.LEFT: [[0.0, 0.0, 0.0], [0.0, -2 * a, 0.0]],
        SupportPhase.RIGHT: [[0.0, 2 * a, 0.0], [0.0, 0.0, 0.0]],
    }
    for phase, soles in expected.items():
        got = robot_soles(phase, a)
        assert got.tolist() == soles
        with pytest.raises(ValueError):
            got[0, 0] = 1.0  # shared by every frame: nobody may change it
