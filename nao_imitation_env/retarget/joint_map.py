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
#: Their angle-free Rodrigues terms, stacked (left, right).
_HYP_CROSS = np.array([r.cross for r in _HIP_YAW_PITCH_ROTATIONS])
_HYP_OUTER = np.array([r.outer for r in _HIP_YAW_PITCH_ROTATIONS])
_EYE = np.eye(3)
#: Angle of NAO's shoulder->elbow line from the upper-arm (LBicep) x axis, left arm.
ELBOW_OFFSET_ANGLE_RAD = math.atan2(nao.ELBOW_OFFSET_Y_M, nao.UPPER_ARM_LENGTH_M)

#: Elbow bends (rad) over which the bend plane takes over from the hinge reading (see above).
ELBOW_BEND_PLANE_RAD = (math.radians(20.0), math.radians(40.0))
#: ... and over which cosines of the plane angle (1: NAO's own bend direction, -1: hyperextension).
ELBOW_PLANE_COS = (-0.6, -0.2)

#: NAO's upper-arm frames (after ElbowYaw) in the human N-pose, left and right.
_N_UA = tuple(geo.rot_y(math.pi / 2.0) @ geo.rot_x(-s * math.pi / 2.0) for s in (1.0, -1.0))
_N_UA_STACK = np.array(_N_UA)
_UPPER_ARMS = np.array([m.upper_arm for m in LIMBS])
_FOREARMS = np.array([m.forearm for m in LIMBS])
_THIGHS = np.array([m.thigh for m in LIMBS])
_FEET = np.array([m.foot for m in LIMBS])
#: Frames of :func:`_limb_products`' directions, and the segments of its first products.
_DIRECTION_FRAMES = np.array([TORSO, TORSO, PELVIS, PELVIS, PELVIS, PELVIS])
_FIRST_PRODUCTS = np.concatenate((_FOREARMS, _THIGHS))

_INDEX = {name: i for i, name in enumerate(nao.JOINT_NAMES)}
#: Indices in ``q`` of the values :func:`_arms` and :func:`_legs` return, left and right.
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


def _elbow_correction(reference_dir: np.ndarray) -> np.ndarray:
    """Smallest rotation taking ``reference_dir`` (unit) to (0, 0, -1)."""
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(reference_dir, down)
    n = float(np.linalg.norm(axis))
    if n < 1e-9:
        return np.eye(3)
    return geo.rot_axis(axis / n, math.atan2(n, float(reference_dir @ down)))


@functools.lru_cache(maxsize=16)
def _elbow_corrections(calib: HumanCalibration) -> np.ndarray:
    """(2, 3, 3) :func:`_elbow_correction` of both arms of ``calib`` (identity-keyed: a
    calibration is immutable; read-only result)."""
    c = np.array([_elbow_correction(np.array(v)) for v in calib.forearm_in_upper_arm])
    c.setflags(write=False)
    return c


def _units(v: np.ndarray) -> np.ndarray:
    """:func:`geo.unit` of each row of ``v`` (k, 3): the squared norms as the same BLAS dot
    products, row by row, in one stacked product."""
    n = np.sqrt(np.matmul(v[:, None, :], v[:, :, None])[:, :, 0])
    return v / np.where(n > 0.0, n, 1.0)


def _rotations(axis: str, angles_rad: list[float]) -> np.ndarray:
    """(2, 3, 3) ``geo.rot_<axis>`` of two angles."""
    a0, a1 = angles_rad
    c0, s0, c1, s1 = math.cos(a0), math.sin(a0), math.cos(a1), math.sin(a1)
    if axis == "x":
        flat = [1.0, 0.0, 0.0, 0.0, c0, -s0, 0.0, s0, c0, 1.0, 0.0, 0.0, 0.0, c1, -s1, 0.0, s1, c1]
    elif axis == "y":
        flat = [c0, 0.0, s0, 0.0, 1.0, 0.0, -s0, 0.0, c0, c1, 0.0, s1, 0.0, 1.0, 0.0, -s1, 0.0, c1]
    else:
        flat = [c0, -s0, 0.0, s0, c0, 0.0, 0.0, 0.0, 1.0, c1, -s1, 0.0, s1, c1, 0.0, 0.0, 0.0, 1.0]
    return np.array(flat).reshape(2, 3, 3)


def _column(v: np.ndarray) -> np.ndarray:
    """(k, 3, 1) the rows of ``v`` (k, 3) as columns, for stacked matrix-vector products."""
    return v[:, :, None]


def _limb_products(kp: HumanKeypoints) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`_arms` and :func:`_legs` start from, in two stacked products: (8, 3) unit
    directions (rows: upper arms in the T8 frame, thighs and shanks in the pelvis frame,
    forearms in the world, each left then right) and (4, 3, 3) ``F_T8^T F_ForeArm`` and
    ``F_P^T F_thigh`` (left, right each)."""
    mm = np.matmul
    frames_t = kp.aligned[_DIRECTION_FRAMES].transpose(0, 2, 1)
    segments = np.concatenate((kp.elbow - kp.shoulder, kp.knee - kp.hip, kp.ankle - kp.knee))
    in_parent = mm(frames_t, _column(segments))[..., 0]
    units = _units(np.concatenate((in_parent, kp.wrist - kp.elbow)))
    return units, mm(frames_t[:4], kp.aligned[_FIRST_PRODUCTS])


def _arms(
    t: np.ndarray,
    kp: HumanKeypoints,
    calib: HumanCalibration,
    wrist_npose: np.ndarray,
    limbs: tuple[np.ndarray, np.ndarray],
) -> list[tuple[float, float, float, float, float]]:
    """ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll, WristYaw of the left and right arm;
    ``wrist_npose`` is ``R_x(wrist_yaw_npose_rad)``, ``limbs`` :func:`_limb_products`. The
    products of both arms are stacked (each matrix of a stack is multiplied by the same BLAS
    call as alone)."""
    t_t = t.T
    mm = np.matmul
    units, first = limbs
    d = units[0:2].tolist()
    line_roll = [math.asin(max(-1.0, min(1.0, dk[1]))) for dk in d]
    pitch = [math.atan2(-dk[2], dk[0]) for dk in d]
    r_d = mm(_rotations("y", pitch), _rotations("z", line_roll))
    f_ua = kp.aligned[_UPPER_ARMS]
    twist = mm(mm(mm(r_d.transpose(0, 2, 1), t_t), f_ua), _N_UA_STACK)
    yaw_twist = [geo.best_angle_about_x(m) for m in twist]
    e_h = mm(mm(_elbow_corrections(calib), f_ua.transpose(0, 2, 1)), _column(units[6:8]))
    e = mm(_N_UA_STACK.transpose(0, 2, 1), e_h)[..., 0].tolist()
    out, elbow_yaw, elbow_roll = [], [], []
    for k, (e0, e1, e2) in enumerate(e):
        s = 1.0 if k == 0 else -1.0
        bend = math.acos(max(-1.0, min(1.0, e0)))
        plane = math.atan2(-s * e2, -s * e1)
        w = geo.smoothstep(bend, *ELBOW_BEND_PLANE_RAD) * geo.smoothstep(
            math.cos(plane), *ELBOW_PLANE_COS
        )
        elbow_roll.append((1.0 - w) * math.atan2(e1, e0) - w * s * bend)
        elbow_yaw.append(geo.wrap_angle(yaw_twist[k] + w * plane))
    r_e = mm(mm(r_d, _rotations("x", elbow_yaw)), _rotations("z", elbow_roll))
    b_fa = mm(mm(first[0:2], _N_UA_STACK), wrist_npose)
    wrist = mm(r_e.transpose(0, 2, 1), b_fa)
    for k in range(2):
        s = 1.0 if k == 0 else -1.0
        roll = line_roll[k] - s * ELBOW_OFFSET_ANGLE_RAD
        wrist_yaw = geo.best_angle_about_x(wrist[k])
        out.append((pitch[k], roll, elbow_yaw[k], elbow_roll[k], wrist_yaw))
    return out


def _legs(
    p: np.ndarray, kp: HumanKeypoints, limbs: tuple[np.ndarray, np.ndarray]
) -> tuple[float, list[tuple[float, ...]]]:
    """HipYawPitch (the mean of both legs' readings, before clipping) and HipRoll, HipPitch,
    KneePitch, AnklePitch, AnkleRoll of the left and right leg (with HipYawPitch clipped to its
    limits); ``limbs`` :func:`_limb_products`. The products of both legs are stacked, as in
    :func:`_arms`."""
    mm = np.matmul
    p_t = p.T
    units, first = limbs
    thighs = kp.aligned[_THIGHS]
    (g0, g1, g2), (h0, h1, h2) = first[2:4, :, 1].tolist()
    hyp = 0.5 * (math.atan2(_SQRT2 * g0, g1 + g2) + math.atan2(-_SQRT2 * h0, h1 - h2))
    # np.clip on one float, without its call overhead (a NaN stays NaN, as with np.clip).
    hyp_clipped = (
        _HYP_MIN_RAD if hyp < _HYP_MIN_RAD else _HYP_MAX_RAD if hyp > _HYP_MAX_RAD else hyp
    )
    c, s = math.cos(hyp_clipped), math.sin(hyp_clipped)
    r_a = c * _EYE + s * _HYP_CROSS + (1.0 - c) * _HYP_OUTER  # geo.AxisRotation's terms
    r_a_t = r_a.transpose(0, 2, 1)
    d = mm(r_a_t, _column(units[2:4]))[..., 0]
    hinge = mm(mm(r_a_t, p_t), thighs[:, :, 1:2])[..., 0].tolist()
    hip_roll = []
    for (_, d1, d2), (_, g1, g2) in zip(d.tolist(), hinge, strict=True):
        roll_dir = math.atan2(d1, -d2)
        if abs(roll_dir) > math.pi / 2.0:  # the other solution, with the thigh flexed past 90 deg
            roll_dir = geo.wrap_angle(roll_dir + math.pi)
        roll_hinge = math.atan2(g2, g1)
        w = geo.smoothstep(math.hypot(d1, d2), *_THIGH_HORIZONTAL_BLEND)
        hip_roll.append(roll_hinge + w * geo.wrap_angle(roll_dir - roll_hinge))
    r_roll = _rotations("x", hip_roll)
    in_plane = mm(r_roll.transpose(0, 2, 1), _column(d))[..., 0].tolist()
    hip_pitch = [math.atan2(-d0, -d2) for d0, _, d2 in in_plane]
    r_t = mm(mm(r_a, r_roll), _rotations("y", hip_pitch))
    u = mm(r_t.transpose(0, 2, 1), _column(units[4:6]))[..., 0].tolist()
    knee = [math.atan2(-u0, -u2) for u0, _, u2 in u]
    m = mm(mm(mm(r_t, _rotations("y", knee)).transpose(0, 2, 1), p_t), kp.aligned[_FEET])
    ankle_pitch = [math.atan2(-fx2, fx0) for fx0, _, fx2 in m[:, :, 0].tolist()]
    ankle = mm(_rotations("y", ankle_pitch).transpose(0, 2, 1), m)
    legs = [
        (hip_roll[k], hip_pitch[k], knee[k], ankle_pitch[k], geo.best_angle_about_x(ankle[k]))
        for k in range(2)
    ]
    return hyp, legs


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
    limbs = _limb_products(kp)
    for k, angles in enumerate(_arms(t, kp, calib, wrist_npose, limbs)):
        for i, v in zip(_ARM_INDEX[k], angles, strict=True):
            q[i] = v
    hyp, legs = _legs(p, kp, limbs)
    for k, side in enumerate("LR"):
        q[_INDEX[side + "HipYawPitch"]] = hyp
        for i, v in zip(_LEG_INDEX[k], legs[k], strict=True):
            q[i] = v
    q = np.array(q)
    if previous_q_rad is not None:
        prev = np.asarray(previous_q_rad, dtype=float)[_WRAPPING]
        q[_WRAPPING] = prev + geo.wrap_angle_array(q[_WRAPPING] - prev)
    # np.clip's arithmetic (no limit is zero, so no signed-zero tie) without its wrapper.
    clipped = np.minimum(np.maximum(q, nao.Q_MIN_RAD), nao.Q_MAX_RAD)
    return JointMapping(q_rad=clipped, q_unclipped_rad=q)
