"""Human pose -> NAO's 24 joint angles (``robot.constants.JOINT_NAMES`` order), clipped to limits.

Inputs are the MVN segment positions (joint centres) and orientations of one frame, through the
aligned frames of :mod:`.keypoints` (``F_s = R_s A_s``: every segment equals the body heading in
the subject's calibration N-pose). MVN's own joint angles are not used: they follow ISB
conventions per joint (and are absent from some streams), while positions and orientations are
always there and need no per-joint convention.

Conventions (NAO, Aldebaran): all joint frames are parallel to the torso frame (x forward, y left,
z up) in the zero pose: legs straight, arms pointing **forward**. ``R_x, R_y, R_z`` are right-handed
rotations. A human limb is mapped relative to its parent body: the arms and the head relative to
the thorax (MVN T8, NAO's torso link), the legs relative to the pelvis. ``s = +1`` left, ``-1``
right.

Head: ``F_T8^T F_Head = R_z(yaw) R_y(pitch)`` read off the head's forward axis ``f``:
``HeadYaw = atan2(f_y, f_x)`` (looking left > 0), ``HeadPitch = asin(-f_z)`` (looking down > 0).

Shoulder: upper-arm direction ``d`` (shoulder -> elbow, thorax frame) and NAO's
``d = R_y(p) R_z(r) (cos b, sin b, 0)``, where ``b = s atan2(ElbowOffsetY, UpperArmLength)``
(8.1 deg: NAO's elbow sits 15 mm outboard of the upper-arm axis), so
``ShoulderPitch p = atan2(-d_z, d_x)`` (arm forward = 0, hanging = +pi/2, raised overhead = -pi/2)
and ``ShoulderRoll r = asin(d_y) - b`` (arm out sideways: > 0 left, < 0 right). The shoulder->elbow
line of NAO then points exactly along the human's.

Elbow, as a hinge, relative to the subject's own N-pose. ``e_h = C F_UpperArm^T u`` is the
forearm direction ``u`` (elbow -> wrist) in the aligned upper-arm frame, turned by ``C``, the
smallest rotation taking its calibration value (``HumanCalibration.forearm_in_upper_arm``) to
``(0, 0, -1)``. In NAO's upper-arm frame at the N-pose, ``N_ua = R_y(pi/2) R_x(-s pi/2)`` (arm
hanging, ElbowYaw -pi/2 left / +pi/2 right, so that the elbow bends forward, about the lateral
axis), it is ``e = N_ua^T e_h``, and NAO's forearm is ``R_z(roll) x``: ``ElbowRoll =
atan2(e_y, e_x)`` (bent: < 0 left, > 0 right). The part of ``e`` out of the hinge plane (``e_z``:
the elbow's carrying angle, which grows when the forearm supinates, and soft-tissue error) has no
NAO joint and is dropped, so a nearly straight human arm gives a nearly straight NAO arm.
When the suit's upper-arm twist is wrong (seen on a real take with the humerus turned inward)
a clear flexion shows up out of the hinge plane, at the plane angle ``c = atan2(-s e_z, -s e_y)``
from NAO's bend direction. Then NAO follows the bend itself, ``ElbowRoll = -s acos(e_x)`` and
ElbowYaw gains ``c``, with the weight ``w = S(bend; 20, 40 deg) S(cos c; -0.6, -0.2)`` (``S`` a
smoothstep): a bend towards the hyperextension side (``cos c < -0.6``, the carrying angle of a
supinated straight arm) keeps the hinge reading, whatever its size.
``ElbowYaw`` is the upper arm's twist: the rotation about x that best matches
``R_d^T F_T8^T F_UpperArm N_ua``, with ``R_d = R_y(p) R_z(r + b)`` (x along the upper-arm line).

Wrist: ``WristYaw`` = the twist about the forearm axis that best matches
``(R_d R_x(ElbowYaw) R_z(ElbowRoll))^T F_T8^T F_ForeArm N_ua R_x(w0)`` (MVN's forearm segment
carries the pronation), with ``w0 = wrist_yaw_npose_rad`` NAO's wrist yaw for the N-pose palm
(default 0).

Hip: NAO's first leg joint turns about ``a_L = (0, 1, -1)/sqrt2`` (left) or
``a_R = (0, 1, 1)/sqrt2`` (right), one motor for both. Per leg, the angle ``h`` for which
``R_a(h)^T F_P^T F_thigh`` has no x-y coupling (element [0, 1] = 0, so the rest is
``R_x(roll) R_y(pitch)``) is, with ``g`` the thigh's aligned y axis in the pelvis frame,
``h_L = atan2(sqrt2 g_x, g_y + g_z)`` and ``h_R = atan2(-sqrt2 g_x, g_y - g_z)`` (internal
rotation of the thigh > 0 on both sides). The two are averaged (``HipYawPitch`` is coupled).
Then, per leg, the thigh direction ``d' = R_a(h)^T d = (-sin pitch, cos pitch sin roll,
-cos pitch cos roll)`` gives ``HipRoll = atan2(d'_y, -d'_z)`` (leg out: > 0 left, < 0 right; of
the two solutions the one with ``|roll| <= 90 deg``, so a hip flexed past 90 deg in a deep squat
keeps a small roll) and, in that plane, ``d'' = R_x(roll)^T d' = (-sin pitch, 0, -cos pitch)``,
``HipPitch = atan2(-d''_x, -d''_z)`` (thigh forward < 0, full circle): the thigh direction is
matched exactly. Where the thigh points along the roll axis (``|cos pitch| < sin 30 deg``,
vanishing at ``sin 10 deg``) the roll is ill-defined from the direction and blends to the roll of
the thigh's lateral (knee hinge) axis, ``R_a(h)^T g = (., cos roll, sin roll)``.

Knee: shank direction ``u`` in the thigh frame ``R_t = R_a(h) R_x(roll) R_y(pitch)``:
``KneePitch = atan2(-u_x, -u_z)`` (bent > 0). Ankle: ``M = (R_t R_y(knee))^T F_P^T F_Foot``,
``AnklePitch = atan2(-(M x)_z, (M x)_x)`` (toes up < 0), ``AnkleRoll`` = the best remaining
rotation about the foot's x axis.

Every angle is finally clipped to ``[Q_MIN_RAD, Q_MAX_RAD]`` (``JointMapping.q_rad``; the value
before clipping is kept in ``q_unclipped_rad``), with both HipYawPitch equal.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.retarget import geometry as geo
from nao_imitation_env.retarget.body import HEAD, LIMBS, PELVIS, TORSO
from nao_imitation_env.retarget.calibration import HumanCalibration
from nao_imitation_env.retarget.keypoints import HumanKeypoints
from nao_imitation_env.robot import constants as nao

_SQRT2 = math.sqrt(2.0)
#: HipYawPitch axes, left and right (Aldebaran).
HIP_YAW_PITCH_AXES = (np.array([0.0, 1.0, -1.0]) / _SQRT2, np.array([0.0, 1.0, 1.0]) / _SQRT2)
_HIP_YAW_PITCH_ROTATIONS = tuple(geo.AxisRotation(a) for a in HIP_YAW_PITCH_AXES)
#: Angle of NAO's shoulder->elbow line from the upper-arm (LBicep) x axis, left arm.
ELBOW_OFFSET_ANGLE_RAD = math.atan2(nao.ELBOW_OFFSET_Y_M, nao.UPPER_ARM_LENGTH_M)

#: Elbow bends (rad) over which the bend plane takes over from the hinge reading (see above).
ELBOW_BEND_PLANE_RAD = (math.radians(20.0), math.radians(40.0))
#: ... and over which cosines of the plane angle (1: NAO's own bend direction, -1: hyperextension).
ELBOW_PLANE_COS = (-0.6, -0.2)

#: NAO's upper-arm frames (after ElbowYaw) in the human N-pose, left and right.
_N_UA = tuple(geo.rot_y(math.pi / 2.0) @ geo.rot_x(-s * math.pi / 2.0) for s in (1.0, -1.0))
_N_UA_T = tuple(n.T for n in _N_UA)

_INDEX = {name: i for i, name in enumerate(nao.JOINT_NAMES)}
#: Indices in ``q`` of the values :func:`_arm` and :func:`_leg` return, left and right.
_ARM_INDEX = tuple(
    tuple(
        _INDEX[side + n]
        for n in ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")
    )
    for side in "LR"
)
_LEG_INDEX = tuple(
    tuple(_INDEX[side + n] for n in ("HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll"))
    for side in "LR"
)
_HYP_MIN_RAD = float(nao.Q_MIN_RAD[_INDEX["LHipYawPitch"]])
_HYP_MAX_RAD = float(nao.Q_MAX_RAD[_INDEX["LHipYawPitch"]])
#: |cos HipPitch| between which the hip roll blends from the thigh's hinge axis to its direction.
_THIGH_HORIZONTAL_BLEND = (math.sin(math.radians(10.0)), math.sin(math.radians(30.0)))
#: Joints whose mapped angle is a twist read modulo 2 pi.
_WRAPPING = np.array(
    [i for n, i in _INDEX.items() if n.endswith(("HeadYaw", "ElbowYaw", "WristYaw", "YawPitch"))]
)


@dataclass(frozen=True, eq=False)
class JointMapping:
    """NAO joint angles for one human frame, JOINT_NAMES order, rad.

    Attributes:
        q_rad: (24,) clipped to the joint limits; both HipYawPitch equal.
        q_unclipped_rad: (24,) the same before clipping.
    """

    q_rad: np.ndarray
    q_unclipped_rad: np.ndarray

    @property
    def clipped(self) -> np.ndarray:
        """(24,) bool: joints whose mapped angle was outside the limits."""
        return self.q_rad != self.q_unclipped_rad


def _head(t: np.ndarray, head: np.ndarray) -> tuple[float, float]:
    f0, f1, f2 = (t.T @ head)[:, 0].tolist()
    return math.atan2(f1, f0), math.atan2(-f2, math.hypot(f0, f1))


@functools.lru_cache(maxsize=64)
def _elbow_correction_cached(reference_dir: tuple[float, float, float]) -> np.ndarray:
    """:func:`_elbow_correction`, once per calibration direction (read-only result)."""
    c = _elbow_correction(np.array(reference_dir))
    c.setflags(write=False)
    return c


def _elbow_correction(reference_dir: np.ndarray) -> np.ndarray:
    """Smallest rotation taking ``reference_dir`` (unit) to (0, 0, -1)."""
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(reference_dir, down)
    n = float(np.linalg.norm(axis))
    if n < 1e-9:
        return np.eye(3)
    return geo.rot_axis(axis / n, math.atan2(n, float(reference_dir @ down)))


@functools.lru_cache(maxsize=16)
def _elbow_corrections(calib: HumanCalibration) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_elbow_correction` of both arms of ``calib`` (identity-keyed: a calibration is
    immutable)."""
    return tuple(_elbow_correction_cached(tuple(v)) for v in calib.forearm_in_upper_arm)


def _unit(v: np.ndarray) -> np.ndarray:
    """:func:`geo.unit` of a float (3,) array (the same arithmetic, without its conversions)."""
    n = math.sqrt(float(v @ v))
    return v / n if n > 0.0 else v


def _arm(
    t: np.ndarray, kp: HumanKeypoints, calib: HumanCalibration, k: int, wrist_npose: np.ndarray
) -> tuple[float, float, float, float, float]:
    """ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll, WristYaw of arm ``k``; ``wrist_npose``
    is ``R_x(wrist_yaw_npose_rad)``."""
    s = 1.0 if k == 0 else -1.0
    limbs = LIMBS[k]
    t_t = t.T
    d0, d1, d2 = _unit(t_t @ (kp.elbow[k] - kp.shoulder[k])).tolist()
    line_roll = math.asin(max(-1.0, min(1.0, d1)))
    pitch = math.atan2(-d2, d0)
    roll = line_roll - s * ELBOW_OFFSET_ANGLE_RAD
    r_d = geo.rot_y(pitch) @ geo.rot_z(line_roll)
    n_ua = _N_UA[k]
    f_ua = kp.aligned[limbs.upper_arm]
    yaw_twist = geo.best_angle_about_x(r_d.T @ t_t @ f_ua @ n_ua)
    e_h = _elbow_corrections(calib)[k] @ f_ua.T @ _unit(kp.wrist[k] - kp.elbow[k])
    e0, e1, e2 = (_N_UA_T[k] @ e_h).tolist()
    bend = math.acos(max(-1.0, min(1.0, e0)))
    plane = math.atan2(-s * e2, -s * e1)
    w = geo.smoothstep(bend, *ELBOW_BEND_PLANE_RAD) * geo.smoothstep(
        math.cos(plane), *ELBOW_PLANE_COS
    )
    elbow_roll = (1.0 - w) * math.atan2(e1, e0) - w * s * bend
    elbow_yaw = geo.wrap_angle(yaw_twist + w * plane)
    r_e = r_d @ geo.rot_x(elbow_yaw) @ geo.rot_z(elbow_roll)
    b_fa = t_t @ kp.aligned[limbs.forearm] @ n_ua @ wrist_npose
    wrist_yaw = geo.best_angle_about_x(r_e.T @ b_fa)
    return pitch, roll, elbow_yaw, elbow_roll, wrist_yaw


def _hip_yaw_pitch(p: np.ndarray, thigh: np.ndarray, k: int) -> float:
    g0, g1, g2 = (p.T @ thigh)[:, 1].tolist()
    if k == 0:
        return math.atan2(_SQRT2 * g0, g1 + g2)
    return math.atan2(-_SQRT2 * g0, g1 - g2)


def _leg(p: np.ndarray, kp: HumanKeypoints, k: int, hyp: float) -> tuple[float, ...]:
    limbs = LIMBS[k]
    r_a = _HIP_YAW_PITCH_ROTATIONS[k](hyp)
    r_a_t, p_t = r_a.T, p.T
    d = r_a_t @ _unit(p_t @ (kp.knee[k] - kp.hip[k]))
    _, d1, d2 = d.tolist()
    roll_dir = math.atan2(d1, -d2)
    if abs(roll_dir) > math.pi / 2.0:  # the other solution, with the thigh flexed past 90 deg
        roll_dir = geo.wrap_angle(roll_dir + math.pi)
    _, g1, g2 = (r_a_t @ p_t @ kp.aligned[limbs.thigh][:, 1]).tolist()
    roll_hinge = math.atan2(g2, g1)
    w = geo.smoothstep(math.hypot(d1, d2), *_THIGH_HORIZONTAL_BLEND)
    hip_roll = roll_hinge + w * geo.wrap_angle(roll_dir - roll_hinge)
    r_roll = geo.rot_x(hip_roll)
    d0, _, d2 = (r_roll.T @ d).tolist()
    hip_pitch = math.atan2(-d0, -d2)
    r_t = r_a @ r_roll @ geo.rot_y(hip_pitch)
    u0, _, u2 = (r_t.T @ _unit(p_t @ (kp.ankle[k] - kp.knee[k]))).tolist()
    knee = math.atan2(-u0, -u2)
    m = (r_t @ geo.rot_y(knee)).T @ p_t @ kp.aligned[limbs.foot]
    fx0, _, fx2 = m[:, 0].tolist()
    ankle_pitch = math.atan2(-fx2, fx0)
    ankle_roll = geo.best_angle_about_x(geo.rot_y(ankle_pitch).T @ m)
    return hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll


def map_joints(
    kp: HumanKeypoints,
    calib: HumanCalibration,
    wrist_yaw_npose_rad: float = 0.0,
    previous_q_rad: np.ndarray | None = None,
) -> JointMapping:
    """NAO joint angles (24,) for the human keypoints ``kp`` (any common frame) of the subject
    calibrated by ``calib``.

    ``previous_q_rad``: the previous frame's ``q_unclipped_rad``; if given, the angles that can
    wrap (twists: HeadYaw, ElbowYaw, WristYaw, HipYawPitch) are taken nearest to it, so an angle
    crossing +-180 deg (beyond every limit) stays clipped at the limit it came from instead of
    jumping to the other one.
    """
    t = kp.aligned[TORSO]
    p = kp.aligned[PELVIS]
    q = [0.0] * nao.N_JOINTS  # filled as floats, made an array once
    q[_INDEX["HeadYaw"]], q[_INDEX["HeadPitch"]] = _head(t, kp.aligned[HEAD])
    wrist_npose = geo.rot_x(wrist_yaw_npose_rad)
    for k in range(2):
        for i, v in zip(_ARM_INDEX[k], _arm(t, kp, calib, k, wrist_npose), strict=True):
            q[i] = v
    hyp_each = [_hip_yaw_pitch(p, kp.aligned[LIMBS[k].thigh], k) for k in range(2)]
    hyp = 0.5 * (hyp_each[0] + hyp_each[1])
    # np.clip on one float, without its call overhead (a NaN stays NaN, as with np.clip).
    hyp_clipped = (
        _HYP_MIN_RAD if hyp < _HYP_MIN_RAD else _HYP_MAX_RAD if hyp > _HYP_MAX_RAD else hyp
    )
    for k, side in enumerate("LR"):
        q[_INDEX[side + "HipYawPitch"]] = hyp
        for i, v in zip(_LEG_INDEX[k], _leg(p, kp, k, hyp_clipped), strict=True):
            q[i] = v
    q = np.array(q)
    if previous_q_rad is not None:
        prev = np.asarray(previous_q_rad, dtype=float)[_WRAPPING]
        q[_WRAPPING] = prev + geo.wrap_angle_array(q[_WRAPPING] - prev)
    # np.clip's arithmetic (no limit is zero, so no signed-zero tie) without its wrapper.
    clipped = np.minimum(np.maximum(q, nao.Q_MIN_RAD), nao.Q_MAX_RAD)
    return JointMapping(q_rad=clipped, q_unclipped_rad=q)
