"""Synthetic MVN takes: parametric motions of one consistent 23-segment human.

The body is a 1.75 m, 75 kg adult in MVN segment conventions. Segment lengths are fractions of
body height from Winter's anthropometric table (D. A. Winter, *Biomechanics and Motor Control of
Human Movement*, 4th ed., 2009, fig. 4.1); segment mass fractions and centre-of-mass positions
along the segment are de Leva's adjusted Zatsiorsky-Seluyanov values for males (P. de Leva,
"Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters", J. Biomech. 29(9), 1996,
table 4). de Leva's trunk, head and foot are split over MVN's finer segments (our split, below).

Every frame is built the same way, so the arrays agree with each other exactly:

1. Upper body by forward kinematics from MVN joint angles
   (:func:`~nao_imitation_env.human.joint_angles.child_rotation`) below a pelvis that may pitch.
2. Legs by analytic two-link inverse kinematics from the hips to ankle targets (planted feet stay
   where they are, flat on the floor at z = 0; swing feet follow a trajectory), knees bending
   forward. Positions are always chained from the segment lengths, so lengths never change.
3. The pelvis is placed horizontally so that the whole-body CoM (segment masses) lies on a
   target: the N-pose CoM, or above a foot when the weight is shifted (a fixed point iteration,
   solved to 1e-9 m). Its height is the highest the planted legs reach, minus the squat depth.
4. Segment orientations -> MVN joint angles by the MVN rule
   (:func:`~nao_imitation_env.human.joint_angles.joint_angles_from_orientations`); foot contacts
   from the heel and toe heights.

So in single stance the CoM is over the stance foot before the other foot leaves the floor,
because the weight shift ends before the lift starts. Every motion starts and ends standing
still for 1 s in the rest pose (legs straight, arms down), which doubles as calibration.
Generation is deterministic: no random numbers, only arithmetic on the time grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human import rotations
from nao_imitation_env.human.joint_angles import (
    ISB_OFFSETS_WXYZ,
    child_rotation,
    joint_angles_from_orientations,
)
from nao_imitation_env.human.segments import (
    JOINT_NAMES,
    JOINTS,
    NUM_JOINTS,
    NUM_SEGMENTS,
    SEGMENT_NAMES,
    segment_index,
)
from nao_imitation_env.human.take import CalibrationPose, Take, TakeMetadata

BODY_HEIGHT_M = 1.75
BODY_MASS_KG = 75.0
DEFAULT_RATE_HZ = 60.0
#: MVN records at 60 to 240 Hz; anything in this range makes sense for a synthetic take.
MIN_RATE_HZ, MAX_RATE_HZ = 10.0, 1000.0

#: Decimals written per MVNX element: 0.1 mm, 1e-4 quaternion units (~0.01 deg), 0.01 deg.
DEMO_DECIMALS = {"orientation": 4, "position": 4, "jointAngle": 2, "centerOfMass": 4}

_H = BODY_HEIGHT_M
#: Winter (2009) fractions of height: thigh 0.245, shank 0.246, upper arm 0.186, forearm 0.146,
#: hand 0.108, ankle height 0.039 (plus ~1 cm of shoe sole), foot length 0.152.
THIGH_M = round(0.245 * _H, 3)
SHANK_M = round(0.246 * _H, 3)
ANKLE_HEIGHT_M = 0.078
UPPER_ARM_M = round(0.186 * _H, 3)
FOREARM_M = round(0.146 * _H, 3)
HAND_M = round(0.108 * _H, 3)
HIP_HALF_WIDTH_M = 0.085
#: Ball of the foot and toe tip relative to the ankle (foot length heel to tip 0.152 H).
HEEL_X_M = -0.05
BALL_X_M = 0.16
TOE_TIP_X_M = round(HEEL_X_M + 0.152 * _H, 3)
FOOT_HALF_WIDTH_M = 0.045
#: A heel or toe point lower than this is in contact with the floor.
CONTACT_HEIGHT_M = 0.001

# de Leva (1996) male mass fractions in percent, split over MVN segments:
# lower trunk 11.17 -> Pelvis; middle trunk 16.33 -> L5, L3; upper trunk 15.96 -> T12 4.0,
# T8 9.96, shoulders 1.0 each; head+neck 6.94 -> Neck 1.0, Head 5.94; foot 1.37 -> Foot 1.10,
# Toe 0.27. Limbs as in the table.
_MASS_PERCENT = {
    "Pelvis": 11.17, "L5": 8.165, "L3": 8.165, "T12": 4.0, "T8": 9.96, "Neck": 1.0,
    "Head": 5.94, "Shoulder": 1.0, "UpperArm": 2.71, "ForeArm": 1.62, "Hand": 0.61,
    "UpperLeg": 14.16, "LowerLeg": 4.33, "Foot": 1.10, "Toe": 0.27,
}  # fmt: skip


@dataclass(frozen=True, eq=False)
class Body:
    """Geometry and mass distribution of the synthetic subject, in the MVN identity pose.

    In the identity pose every segment frame is aligned with the world (x forward, y left,
    z up), legs straight, arms horizontal (a T-pose). Each array is indexed like SEGMENT_NAMES.

    Attributes:
        joint_offsets_m: (23, 3) origin of each segment in its parent's frame (the joint);
            the Pelvis row is the pelvis origin above the floor midway between the ankles.
        points: segment -> point label -> (3,) offset in the segment frame, metres.
        com_local_m: (23, 3) segment centre of mass in the segment frame, metres.
        mass_kg: (23,) segment masses.
    """

    joint_offsets_m: np.ndarray
    points: dict[str, dict[str, np.ndarray]]
    com_local_m: np.ndarray
    mass_kg: np.ndarray

    @property
    def leg_length_m(self) -> float:
        return THIGH_M + SHANK_M


def _side(name: str) -> tuple[str, float]:
    for side, sign in (("Right", -1.0), ("Left", 1.0)):
        if name.startswith(side):
            return side, sign
    return "", 0.0


def make_body() -> Body:
    """The synthetic 1.75 m adult (see the module docstring for sources)."""
    hip_height = ANKLE_HEIGHT_M + SHANK_M + THIGH_M
    spine = {"L5": 0.10, "L3": 0.11, "T12": 0.11, "T8": 0.10}  # jL5S1 .. jT9T8 heights
    offsets: dict[str, tuple[float, float, float]] = {"Pelvis": (0.0, 0.0, hip_height)}
    points: dict[str, dict[str, tuple[float, float, float]]] = {}
    com: dict[str, tuple[float, float, float]] = {}
    chain = ["L5", "L3", "T12", "T8"]
    above = {"Pelvis": spine["L5"], "L5": spine["L3"], "L3": spine["T12"], "T12": spine["T8"]}
    joint_of = {"L5": "jL5S1", "L3": "jL4L3", "T12": "jL1T12", "T8": "jT9T8"}
    points["Pelvis"] = {
        "pHipOrigin": (0, 0, 0),
        "jL5S1": (0, 0, above["Pelvis"]),
        "jRightHip": (0, -HIP_HALF_WIDTH_M, 0),
        "jLeftHip": (0, HIP_HALF_WIDTH_M, 0),
    }
    com["Pelvis"] = (0.0, 0.0, 0.05)
    for parent, name in zip(["Pelvis", *chain[:-1]], chain, strict=True):
        offsets[name] = (0.0, 0.0, above[parent])
    for name, nxt in zip(chain[:-1], chain[1:], strict=True):
        points[name] = {joint_of[name]: (0, 0, 0), joint_of[nxt]: (0, 0, above[name])}
        com[name] = (0.0, 0.0, above[name] / 2)
    t8_c7, t8_shoulder = 0.16, 0.10
    points["T8"] = {
        "jT9T8": (0, 0, 0),
        "jT1C7": (0, 0, t8_c7),
        "jRightT4Shoulder": (0, -0.03, t8_shoulder),
        "jLeftT4Shoulder": (0, 0.03, t8_shoulder),
    }
    com["T8"] = (0.0, 0.0, 0.08)
    offsets["Neck"] = (0.0, 0.0, t8_c7)
    points["Neck"] = {"jT1C7": (0, 0, 0), "jC1Head": (0, 0, 0.095)}
    com["Neck"] = (0.0, 0.0, 0.05)
    offsets["Head"] = (0.0, 0.0, 0.095)
    head_top = _H - (hip_height + sum(above.values()) + t8_c7 + 0.095)
    points["Head"] = {"jC1Head": (0, 0, 0), "pTopOfHead": (0, 0, round(head_top, 3))}
    com["Head"] = (0.0, 0.0, 0.03)
    for side, s in (("Right", -1.0), ("Left", 1.0)):
        offsets[f"{side}Shoulder"] = (0.0, 0.03 * s, t8_shoulder)
        points[f"{side}Shoulder"] = {
            f"j{side}T4Shoulder": (0, 0, 0),
            f"j{side}Shoulder": (0, 0.15 * s, 0),
        }
        com[f"{side}Shoulder"] = (0.0, 0.075 * s, 0.0)
        offsets[f"{side}UpperArm"] = (0.0, 0.15 * s, 0.0)
        points[f"{side}UpperArm"] = {
            f"j{side}Shoulder": (0, 0, 0),
            f"j{side}Elbow": (0, UPPER_ARM_M * s, 0),
        }
        com[f"{side}UpperArm"] = (0.0, 0.5772 * UPPER_ARM_M * s, 0.0)
        offsets[f"{side}ForeArm"] = (0.0, UPPER_ARM_M * s, 0.0)
        points[f"{side}ForeArm"] = {
            f"j{side}Elbow": (0, 0, 0),
            f"j{side}Wrist": (0, FOREARM_M * s, 0),
        }
        com[f"{side}ForeArm"] = (0.0, 0.4574 * FOREARM_M * s, 0.0)
        offsets[f"{side}Hand"] = (0.0, FOREARM_M * s, 0.0)
        points[f"{side}Hand"] = {
            f"j{side}Wrist": (0, 0, 0),
            f"p{side}TopOfHand": (0, HAND_M * s, 0),
        }
        # de Leva: 79 % of wrist -> third metacarpale (about 0.46 of the hand length).
        com[f"{side}Hand"] = (0.0, 0.79 * 0.46 * HAND_M * s, 0.0)
        offsets[f"{side}UpperLeg"] = (0.0, HIP_HALF_WIDTH_M * s, 0.0)
        points[f"{side}UpperLeg"] = {f"j{side}Hip": (0, 0, 0), f"j{side}Knee": (0, 0, -THIGH_M)}
        com[f"{side}UpperLeg"] = (0.0, 0.0, -0.4095 * THIGH_M)
        offsets[f"{side}LowerLeg"] = (0.0, 0.0, -THIGH_M)
        points[f"{side}LowerLeg"] = {f"j{side}Knee": (0, 0, 0), f"j{side}Ankle": (0, 0, -SHANK_M)}
        com[f"{side}LowerLeg"] = (0.0, 0.0, -0.4459 * SHANK_M)
        offsets[f"{side}Foot"] = (0.0, 0.0, -SHANK_M)
        sole = -ANKLE_HEIGHT_M
        ball_z = -ANKLE_HEIGHT_M + 0.02
        points[f"{side}Foot"] = {
            f"j{side}Ankle": (0, 0, 0),
            f"j{side}BallFoot": (BALL_X_M, 0, ball_z),
            f"p{side}HeelFoot": (HEEL_X_M, 0, sole),
            f"p{side}HeelCenter": (0, 0, sole),
            f"p{side}FirstMetatarsal": (BALL_X_M - 0.03, -FOOT_HALF_WIDTH_M * s, sole),
            f"p{side}FifthMetatarsal": (BALL_X_M - 0.03, FOOT_HALF_WIDTH_M * s, sole),
        }
        com[f"{side}Foot"] = (HEEL_X_M + 0.4415 * (TOE_TIP_X_M - HEEL_X_M), 0.0, -0.04)
        offsets[f"{side}Toe"] = (BALL_X_M, 0.0, ball_z)
        points[f"{side}Toe"] = {
            f"j{side}BallFoot": (0, 0, 0),
            f"p{side}Toe": (TOE_TIP_X_M - BALL_X_M, 0, -0.02),
        }
        com[f"{side}Toe"] = ((TOE_TIP_X_M - BALL_X_M) / 2, 0.0, -0.01)
    mass = []
    for name in SEGMENT_NAMES:
        side, _ = _side(name)
        mass.append(_MASS_PERCENT[name[len(side) :]] / 100.0 * BODY_MASS_KG)
    return Body(
        joint_offsets_m=np.array([offsets[name] for name in SEGMENT_NAMES], dtype=float),
        points={
            name: {label: np.array(xyz, dtype=float) for label, xyz in points[name].items()}
            for name in SEGMENT_NAMES
        },
        com_local_m=np.array([com[name] for name in SEGMENT_NAMES], dtype=float),
        mass_kg=np.array(mass),
    )


class UnknownMotionError(NaoImitationError, KeyError):
    """A synthetic motion name that :data:`MOTIONS` does not have."""

    def __str__(self) -> str:  # KeyError would print the message in quotes
        return str(self.args[0])


class SynthRateError(NaoImitationError, ValueError):
    """A synthetic take frame rate outside MIN_RATE_HZ..MAX_RATE_HZ."""


# --- motion programs ----------------------------------------------------------------------

_J = {name: i for i, name in enumerate(JOINT_NAMES)}
_LEFT, _RIGHT = 0, 1  # leg index in the (T, 2) leg arrays
_REST_ANGLES_DEG = np.zeros((NUM_JOINTS, 3))
# Rest: arms hang with 6 degrees abduction, forearms pronated so the palms face the thighs (as
# in the N-pose of the real recordings).
for _side_name in ("Right", "Left"):
    _REST_ANGLES_DEG[_J[f"j{_side_name}Shoulder"], 0] = 6.0
    _REST_ANGLES_DEG[_J[f"j{_side_name}Elbow"], 1] = 80.0


@dataclass
class Program:
    """What a motion prescribes at each of T frames. Angles in degrees, lengths in metres.

    Attributes:
        joint_angles_deg: (T, 22, 3) MVN joint angles of the spine, neck, head and arm joints
            (leg joint rows are ignored: legs come from inverse kinematics).
        pelvis_pitch_deg: (T,) pelvis rotation about the world y axis, forward positive.
        squat_m: (T,) how far the pelvis is below the highest point the planted legs reach.
        weight: (T,) CoM target: 0 the rest CoM, +1 over the left foot, -1 over the right foot.
        swing_m: (T, 2, 3) ankle displacement of the left and right foot from its rest position;
            a foot with zero displacement is planted.
        foot_follows_shank: (T, 2) 0 keeps the foot level, 1 turns it with the shank (kick).
    """

    joint_angles_deg: np.ndarray
    pelvis_pitch_deg: np.ndarray
    squat_m: np.ndarray
    weight: np.ndarray
    swing_m: np.ndarray
    foot_follows_shank: np.ndarray

    @classmethod
    def rest(cls, n: int) -> Program:
        return cls(
            joint_angles_deg=np.tile(_REST_ANGLES_DEG, (n, 1, 1)),
            pelvis_pitch_deg=np.zeros(n),
            squat_m=np.zeros(n),
            weight=np.zeros(n),
            swing_m=np.zeros((n, 2, 3)),
            foot_follows_shank=np.zeros((n, 2)),
        )


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """``10u^3 - 15u^4 + 6u^5`` on [0, 1] (clamped): zero velocity and acceleration at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def keyframes(t: np.ndarray, keys: Sequence[tuple[float, float | Sequence[float]]]) -> np.ndarray:
    """A channel through ``(time_s, value)`` keys, minimum-jerk between successive keys.

    Constant before the first key and after the last. Values may be scalars or vectors; the
    result is (T,) or (T, k).
    """
    times = [k[0] for k in keys]
    values = [np.asarray(k[1], dtype=float) for k in keys]
    out = np.broadcast_to(values[0], (t.size, *values[0].shape)).copy()
    for t0, t1, v0, v1 in zip(times, times[1:], values, values[1:], strict=False):
        s = minimum_jerk((t - t0) / (t1 - t0)).reshape((t.size,) + (1,) * v0.ndim)
        inside = t >= t0
        out[inside] = (v0 + s * (v1 - v0))[inside]
    return out


@dataclass(frozen=True)
class Motion:
    """A named parametric motion: ``build(t)`` fills a :class:`Program` for frame times t."""

    name: str
    description: str
    duration_s: float
    build: Callable[[np.ndarray], Program] = field(repr=False)


def _arm_raise(sides: Sequence[str], angle_deg: float = 150.0):
    def build(t: np.ndarray) -> Program:
        p = Program.rest(t.size)
        lift = keyframes(t, [(1.0, 0.0), (2.5, 1.0), (3.5, 1.0), (5.0, 0.0)])
        for side in sides:
            shoulder, elbow = _J[f"j{side}Shoulder"], _J[f"j{side}Elbow"]
            p.joint_angles_deg[:, shoulder, 2] = angle_deg * lift
            p.joint_angles_deg[:, shoulder, 0] = 6.0 * (1.0 - lift)
            p.joint_angles_deg[:, elbow, 2] = 10.0 * lift
        return p

    return build


def _arm_swings(frequency_hz: float, amplitude_deg: float, ramp_s: float, swing_s: float):
    def build(t: np.ndarray) -> Program:
        p = Program.rest(t.size)
        t_end = 1.0 + 2 * ramp_s + swing_s
        envelope = keyframes(
            t, [(1.0, 0.0), (1.0 + ramp_s, 1.0), (t_end - ramp_s, 1.0), (t_end, 0.0)]
        )
        phase = np.sin(2.0 * math.pi * frequency_hz * (t - 1.0))
        for side, sign in (("Right", 1.0), ("Left", -1.0)):
            p.joint_angles_deg[:, _J[f"j{side}Shoulder"], 2] = (
                sign * amplitude_deg * envelope * phase
            )
            p.joint_angles_deg[:, _J[f"j{side}Elbow"], 2] = 25.0 * envelope
        return p

    return build


def _squat(t: np.ndarray) -> Program:
    p = Program.rest(t.size)
    down = keyframes(t, [(1.0, 0.0), (2.6, 1.0), (3.2, 1.0), (4.8, 0.0)])
    p.squat_m[:] = 0.27 * down  # plus ~3 cm because the hips move back: 30 cm in all
    p.pelvis_pitch_deg[:] = 30.0 * down
    p.joint_angles_deg[:, _J["jL5S1"], 2] = 8.0 * down
    p.joint_angles_deg[:, _J["jT1C7"], 2] = -15.0 * down  # keep looking ahead
    for side in ("Right", "Left"):
        p.joint_angles_deg[:, _J[f"j{side}Shoulder"], 2] = 80.0 * down
        p.joint_angles_deg[:, _J[f"j{side}Shoulder"], 0] = 6.0 * (1.0 - down)
    return p


def _bend_forward(t: np.ndarray) -> Program:
    p = Program.rest(t.size)
    bend = keyframes(t, [(1.0, 0.0), (2.8, 1.0), (3.8, 1.0), (5.6, 0.0)])
    p.pelvis_pitch_deg[:] = 45.0 * bend
    spine = {"jL5S1": 10.0, "jL4L3": 8.0, "jL1T12": 6.0, "jT9T8": 6.0, "jT1C7": 10.0}
    for joint, angle in spine.items():
        p.joint_angles_deg[:, _J[joint], 2] = angle * bend
    trunk = 45.0 + 30.0  # pelvis + lumbar/thoracic flexion: arms hang towards the floor
    for side in ("Right", "Left"):
        p.joint_angles_deg[:, _J[f"j{side}Shoulder"], 2] = 0.85 * trunk * bend
    return p


def _weight_shift(side: str):
    target = 1.0 if side == "Left" else -1.0

    def build(t: np.ndarray) -> Program:
        p = Program.rest(t.size)
        p.weight[:] = target * 0.85 * keyframes(t, [(1.0, 0.0), (2.2, 1.0), (3.2, 1.0), (4.4, 0.0)])
        return p

    return build


def _single_stance(stance: str):
    """Stand on ``stance``: shift the CoM over it, lift the other foot 10 cm, hold, put down."""
    target = 1.0 if stance == "Left" else -1.0
    swing_leg = _RIGHT if stance == "Left" else _LEFT

    def build(t: np.ndarray) -> Program:
        p = Program.rest(t.size)
        p.weight[:] = target * keyframes(t, [(1.0, 0.0), (2.2, 1.0), (5.5, 1.0), (6.7, 0.0)])
        lift = keyframes(t, [(2.5, 0.0), (3.1, 1.0), (4.6, 1.0), (5.2, 0.0)])
        p.swing_m[:, swing_leg, 2] = 0.10 * lift
        return p

    return build


def _kick(t: np.ndarray) -> Program:
    """Stand on the left foot and kick forward with the right."""
    p = Program.rest(t.size)
    p.weight[:] = keyframes(t, [(1.0, 0.0), (2.2, 1.0), (5.9, 1.0), (7.1, 0.0)])
    p.swing_m[:, _RIGHT] = keyframes(
        t,
        [
            (2.5, (0.0, 0.0, 0.0)),
            (3.0, (0.0, 0.0, 0.10)),
            (3.6, (-0.15, 0.0, 0.14)),  # wind up: heel back
            (3.9, (0.45, 0.0, 0.30)),  # kick
            (4.4, (0.45, 0.0, 0.30)),
            (5.0, (0.0, 0.0, 0.10)),
            (5.6, (0.0, 0.0, 0.0)),
        ],
    )
    p.foot_follows_shank[:, _RIGHT] = keyframes(t, [(3.0, 0.0), (3.6, 1.0), (4.6, 1.0), (5.2, 0.0)])
    p.joint_angles_deg[:, _J["jRightShoulder"], 2] = keyframes(
        t, [(3.0, 0.0), (3.6, 20.0), (3.9, -25.0), (4.6, -25.0), (5.2, 0.0)]
    )
    p.joint_angles_deg[:, _J["jLeftShoulder"], 2] = keyframes(
        t, [(3.0, 0.0), (3.6, -20.0), (3.9, 30.0), (4.6, 30.0), (5.2, 0.0)]
    )
    return p


def _fast_kick(t: np.ndarray) -> Program:
    """A person's kick: the right knee is chambered (flexed about 125 degrees, thigh 70 degrees
    up) 0.3 s after the lift starts, the leg snaps out until the ankle is at hip height 0.5 s
    after the lift, comes back to the chamber and down; the weight goes over the left foot as
    the lift starts (they overlap, as in people's kicks)."""
    p = Program.rest(t.size)
    p.weight[:] = keyframes(t, [(1.0, 0.0), (1.45, 1.0), (2.9, 1.0), (3.4, 0.0)])
    chamber, extended = (0.05, 0.0, 0.465), (0.80, 0.0, 0.88)
    p.swing_m[:, _RIGHT] = keyframes(
        t, [(1.3, (0.0, 0.0, 0.0)), (1.6, chamber), (1.8, extended), (2.05, chamber),
            (2.45, (0.0, 0.0, 0.0))],
    )  # fmt: skip
    p.foot_follows_shank[:, _RIGHT] = keyframes(
        t, [(1.3, 0.0), (1.6, 1.0), (2.05, 1.0), (2.4, 0.0)]
    )
    p.joint_angles_deg[:, _J["jRightShoulder"], 2] = keyframes(
        t, [(1.3, 0.0), (1.8, -35.0), (2.3, 0.0)]
    )
    p.joint_angles_deg[:, _J["jLeftShoulder"], 2] = keyframes(
        t, [(1.3, 0.0), (1.8, 35.0), (2.3, 0.0)]
    )
    p.pelvis_pitch_deg[:] = keyframes(t, [(1.3, 0.0), (1.8, -10.0), (2.3, 0.0)])  # leans back
    return p


def _knee_raise(t: np.ndarray) -> Program:
    """A quick knee raise on the left leg: the right thigh comes up to horizontal with the knee
    flexed about 110 degrees in 0.35 s, holds 0.35 s, goes back down in 0.35 s."""
    p = Program.rest(t.size)
    p.weight[:] = keyframes(t, [(1.0, 0.0), (1.45, 1.0), (2.5, 1.0), (3.0, 0.0)])
    up = (0.28, 0.0, 0.455)
    p.swing_m[:, _RIGHT] = keyframes(
        t, [(1.3, (0.0, 0.0, 0.0)), (1.65, up), (2.0, up), (2.35, (0.0, 0.0, 0.0))]
    )
    p.foot_follows_shank[:, _RIGHT] = keyframes(
        t, [(1.3, 0.0), (1.65, 0.5), (2.0, 0.5), (2.3, 0.0)]
    )
    return p


def _stamp(t: np.ndarray) -> Program:
    """A quick stamp: weight over the left foot, the right foot up 25 cm in 0.3 s and stamped
    down in 0.12 s (about 4 m/s at its fastest), weight back."""
    p = Program.rest(t.size)
    p.weight[:] = keyframes(t, [(1.0, 0.0), (1.4, 1.0), (1.9, 1.0), (2.4, 0.0)])
    p.swing_m[:, _RIGHT] = keyframes(
        t, [(1.3, (0.0, 0.0, 0.0)), (1.6, (0.05, 0.0, 0.25)), (1.72, (0.0, 0.0, 0.0))]
    )
    return p


def _motion(name: str, duration_s: float, build: Callable[[np.ndarray], Program], text: str):
    return name, Motion(name, text, duration_s, build)


#: The shipped motions by name. Each starts and ends with 1 s standing still in the rest pose.
MOTIONS: dict[str, Motion] = dict(
    (
        _motion(
            "left_arm_raise", 6.0, _arm_raise(["Left"]),
            "raises the left arm forward and up to 150 degrees, lowers it",
        ),
        _motion(
            "right_arm_raise", 6.0, _arm_raise(["Right"]),
            "raises the right arm forward and up to 150 degrees, lowers it",
        ),
        _motion(
            "both_arms_raise", 6.0, _arm_raise(["Right", "Left"]),
            "raises both arms forward and up to 150 degrees, lowers them",
        ),
        _motion(
            "arm_swings_slow", 8.0, _arm_swings(0.5, 35.0, 1.0, 4.0),
            "swings the arms in opposition, +-35 degrees at 0.5 Hz",
        ),
        _motion(
            "arm_swings_fast", 5.6, _arm_swings(1.5, 50.0, 0.3, 3.0),
            "swings the arms in opposition, +-50 degrees at 1.5 Hz",
        ),
        _motion(
            "squat", 5.8, _squat,
            "squats 30 cm with the trunk leaning 30 degrees and the arms forward, stands up",
        ),
        _motion(
            "bend_forward", 6.6, _bend_forward,
            "bends forward at the hips (pelvis 45 degrees) and the spine, feet flat, straightens",
        ),
        _motion(
            "weight_shift_left", 5.4, _weight_shift("Left"),
            "shifts the CoM 85 % of the way over the left foot and back, both feet down",
        ),
        _motion(
            "weight_shift_right", 5.4, _weight_shift("Right"),
            "shifts the CoM 85 % of the way over the right foot and back, both feet down",
        ),
        _motion(
            "single_leg_stance_left", 7.7, _single_stance("Left"),
            "CoM over the left foot, lifts the right foot 10 cm, holds 1.5 s, puts it down, "
            "shifts back",
        ),
        _motion(
            "single_leg_stance_right", 7.7, _single_stance("Right"),
            "CoM over the right foot, lifts the left foot 10 cm, holds 1.5 s, puts it down, "
            "shifts back",
        ),
        _motion(
            "kick", 8.1, _kick,
            "CoM over the left foot, lifts the right foot, winds up, kicks forward (ankle 45 cm "
            "ahead and 30 cm up), puts it down, shifts back",
        ),
        _motion(
            "kick_fast", 4.4, _fast_kick,
            "a person's kick on the left leg: knee chambered (125 degrees) in 0.3 s, the right "
            "ankle at hip height 0.5 s after the lift, back and down 0.65 s later",
        ),
        _motion(
            "knee_raise_fast", 4.0, _knee_raise,
            "raises the right knee to hip height (knee flexed 110 degrees) in 0.35 s, holds "
            "0.35 s, puts the foot down in 0.35 s",
        ),
        _motion(
            "stamp", 3.4, _stamp,
            "weight on the left foot, the right foot up 25 cm in 0.3 s and stamped down in "
            "0.12 s, weight back",
        ),
    )
)  # fmt: skip


# --- kinematics ---------------------------------------------------------------------------

_PELVIS = 0
_HIPS = (segment_index("LeftUpperLeg"), segment_index("RightUpperLeg"))
_LEG_SEGMENTS = tuple(
    tuple(segment_index(f"{side}{part}") for part in ("UpperLeg", "LowerLeg", "Foot", "Toe"))
    for side in ("Left", "Right")
)
_LEG_JOINT_WORDS = ("Hip", "Knee", "Ankle", "BallFoot")
#: Joints driven by the program's angles (spine, neck, head, arms); leg joints come from IK.
_UPPER_JOINTS = tuple(
    j for j, (name, _, _) in enumerate(JOINTS) if not any(w in name for w in _LEG_JOINT_WORDS)
)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _rotation_y(angle_rad: np.ndarray) -> np.ndarray:
    return rotations.euler_zxy_to_matrix(
        np.stack((np.zeros_like(angle_rad), np.zeros_like(angle_rad), angle_rad), -1)
    )


def _frame_from_z_and_forward(z_axis: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Rotation whose z column is ``z_axis`` and whose x column is ``forward`` made orthogonal."""
    x = _unit(forward - np.sum(forward * z_axis, -1, keepdims=True) * z_axis)
    y = np.cross(z_axis, x)
    return np.stack((x, y, z_axis), axis=-1)


class _Pose:
    """Whole-body pose for all T frames of a program, for a given pelvis horizontal offset."""

    def __init__(self, body: Body, program: Program):
        self.body = body
        self.program = program
        n = program.weight.size
        self.n = n
        self.rotations = np.tile(np.eye(3), (n, NUM_SEGMENTS, 1, 1))
        self.rotations[:, _PELVIS] = _rotation_y(np.deg2rad(program.pelvis_pitch_deg))
        # Upper body relative to the pelvis origin: independent of where the pelvis is.
        self.upper_offsets = np.zeros((n, NUM_SEGMENTS, 3))
        angles = np.deg2rad(program.joint_angles_deg)
        for j in _UPPER_JOINTS:
            _, parent, child = JOINTS[j]
            self.rotations[:, child] = child_rotation(self.rotations[:, parent], j, angles[:, j])
            self.upper_offsets[:, child] = self.upper_offsets[:, parent] + np.einsum(
                "tij,j->ti", self.rotations[:, parent], body.joint_offsets_m[child]
            )
        self.rest_ankles = np.array(
            [
                body.joint_offsets_m[_HIPS[leg]] * [1, 1, 0] + [0.0, 0.0, ANKLE_HEIGHT_M]
                for leg in (_LEFT, _RIGHT)
            ]
        )
        self.ankle_targets = self.rest_ankles[None] + program.swing_m  # (T, 2, 3)
        self.planted = np.all(program.swing_m == 0.0, axis=2)  # (T, 2)
        if not np.all(self.planted.any(axis=1)):
            raise ValueError("a motion must keep at least one foot planted in every frame")
        self.positions = np.zeros((n, NUM_SEGMENTS, 3))

    def place(self, pelvis_xy: np.ndarray) -> None:
        """Pelvis at (x, y) + reach height - squat; legs by inverse kinematics."""
        body, n = self.body, self.n
        hip_offsets = np.stack(
            [
                np.einsum("tij,j->ti", self.rotations[:, _PELVIS], body.joint_offsets_m[h])
                for h in _HIPS
            ],
            axis=1,
        )  # (T, 2, 3)
        hips_xy = pelvis_xy[:, None, :] + hip_offsets[..., :2]
        horizontal = np.linalg.norm(hips_xy - self.ankle_targets[..., :2], axis=2)
        leg = body.leg_length_m
        reach = self.ankle_targets[..., 2] + np.sqrt(np.maximum(leg * leg - horizontal**2, 0.0))
        reach = reach - hip_offsets[..., 2]
        pelvis_z = np.where(self.planted, reach, np.inf).min(axis=1) - self.program.squat_m
        pelvis = np.concatenate((pelvis_xy, pelvis_z[:, None]), axis=1)
        self.positions[:] = pelvis[:, None, :] + self.upper_offsets
        forward = np.broadcast_to([1.0, 0.0, 0.0], (n, 3))
        for leg_index, (thigh, shank, foot, toe) in enumerate(_LEG_SEGMENTS):
            hip = pelvis + hip_offsets[:, leg_index]
            knee, ankle, r_thigh, r_shank = _leg_ik(hip, self.ankle_targets[:, leg_index], forward)
            follow = self.program.foot_follows_shank[:, leg_index]
            level = rotations.from_matrix(np.tile(np.eye(3), (n, 1, 1)))
            r_foot = rotations.to_matrix(
                rotations.slerp(level, rotations.from_matrix(r_shank), follow)
            )
            self.rotations[:, thigh], self.rotations[:, shank] = r_thigh, r_shank
            self.rotations[:, foot] = self.rotations[:, toe] = r_foot
            self.positions[:, thigh], self.positions[:, shank] = hip, knee
            self.positions[:, foot] = ankle
            self.positions[:, toe] = ankle + np.einsum(
                "tij,j->ti", r_foot, body.joint_offsets_m[toe]
            )

    def com(self) -> np.ndarray:
        """(T, 3) whole-body centre of mass: sum m_i (p_i + R_i c_i) / sum m_i."""
        segment_com = self.positions + np.einsum(
            "tsij,sj->tsi", self.rotations, self.body.com_local_m
        )
        mass = self.body.mass_kg
        return np.einsum("tsi,s->ti", segment_com, mass) / mass.sum()


def _leg_ik(hip: np.ndarray, ankle_target: np.ndarray, forward: np.ndarray):
    """Two-link leg from hip to ankle target, knee bending towards ``forward``.

    With ``d = |target - hip|`` (clamped to the leg length), the thigh makes the angle
    ``acos((l1^2 + d^2 - l2^2) / (2 l1 d))`` with the hip-ankle line, in the plane spanned by
    that line and ``forward`` (tilted towards the vertical where the line nearly is
    ``forward``). Segment z axes point from the distal to the proximal joint and
    both share the knee axis as y, so the knee is a pure hinge.
    """
    l1, l2 = THIGH_M, SHANK_M
    d_vec = ankle_target - hip
    dist = np.linalg.norm(d_vec, axis=1, keepdims=True)
    u = d_vec / dist
    dist = np.minimum(dist, l1 + l2)
    cos_a = np.clip((l1 * l1 + dist * dist - l2 * l2) / (2.0 * l1 * dist), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    bend = forward - np.sum(forward * u, 1, keepdims=True) * u
    # A leg stretched out forward (a kick) leaves ``forward`` along the hip-ankle line: there
    # the knee bends upwards instead, blended in as ``|bend|`` falls below 0.5.
    up = np.array([0.0, 0.0, 1.0])
    weight = np.clip((0.5 - np.linalg.norm(bend, axis=1, keepdims=True)) / 0.5, 0.0, 1.0)
    bend = _unit(bend + weight * (up - np.sum(up * u, 1, keepdims=True) * u))
    knee = hip + l1 * (cos_a * u + sin_a * bend)
    ankle = knee + l2 * _unit(hip + dist * u - knee)
    r_thigh = _frame_from_z_and_forward(_unit(hip - knee), bend)
    r_shank = _frame_from_z_and_forward(_unit(knee - ankle), bend)
    return knee, ankle, r_thigh, r_shank


def _solve_pelvis(pose: _Pose, target_xy: np.ndarray, iterations: int = 60) -> None:
    """Fixed point ``x <- x + (target - com_xy(x)) / 0.8``: d com / d pelvis is about 0.75-0.9."""
    pelvis_xy = target_xy.copy()
    for _ in range(iterations):
        pose.place(pelvis_xy)
        error = target_xy - pose.com()[:, :2]
        if np.abs(error).max() < 1e-9:
            return
        pelvis_xy = pelvis_xy + error / 0.8
    raise RuntimeError(f"CoM placement did not converge (residual {np.abs(error).max():.2e} m)")


def frame_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """Frame times in seconds, rounded to whole milliseconds as MVN writes them."""
    n = int(math.floor(duration_s * rate_hz + 1e-9)) + 1
    return np.round(np.arange(n) * 1000.0 / rate_hz) / 1000.0


def _continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive frames' quaternions lie in the same hemisphere."""
    out = q.copy()
    for i in range(1, out.shape[0]):
        flip = np.sum(out[i] * out[i - 1], axis=-1) < 0.0
        out[i, flip] *= -1.0
    return out


def _calibration(body: Body) -> dict[str, CalibrationPose]:
    """identity (= our T-pose, all frames aligned with the world) and its ISB frames."""
    positions = np.zeros((NUM_SEGMENTS, 3))
    for s, offset in enumerate(body.joint_offsets_m):
        parent = next((p for _, p, c in JOINTS if c == s), None)
        positions[s] = offset if parent is None else positions[parent] + offset
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (NUM_SEGMENTS, 1))
    return {
        "identity": CalibrationPose(positions, identity),
        "tpose": CalibrationPose(positions.copy(), identity.copy()),
        "tpose-isb": CalibrationPose(positions.copy(), np.array(ISB_OFFSETS_WXYZ)),
    }


def generate(name: str, rate_hz: float = DEFAULT_RATE_HZ, body: Body | None = None) -> Take:
    """The synthetic take ``name`` (a key of :data:`MOTIONS`) sampled at ``rate_hz``."""
    if name not in MOTIONS:
        raise UnknownMotionError(f"unknown synthetic motion {name!r}; known: {', '.join(MOTIONS)}")
    if not (math.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
        raise SynthRateError(
            f"frame rate must be between {MIN_RATE_HZ:g} and {MAX_RATE_HZ:g} Hz, got {rate_hz:g}"
        )
    motion = MOTIONS[name]
    body = body or make_body()
    times = frame_times(motion.duration_s, rate_hz)
    program = motion.build(times)
    pose = _Pose(body, program)
    # CoM target: the rest CoM moved sideways, by `weight`, to above the left or right ankle
    # (the rest CoM is 2 mm ahead of the ankles, 5 cm in front of the heel edge).
    rest = _Pose(body, Program.rest(1))
    rest.place(np.zeros((1, 2)))
    rest_com_xy = rest.com()[0, :2]
    left_y, right_y = pose.rest_ankles[_LEFT, 1], pose.rest_ankles[_RIGHT, 1]
    w = program.weight
    target = np.tile(rest_com_xy, (w.size, 1))
    target[:, 1] += np.where(
        w >= 0.0, w * (left_y - rest_com_xy[1]), -w * (right_y - rest_com_xy[1])
    )
    _solve_pelvis(pose, target)
    orientations = _continuous_quaternions(rotations.from_matrix(pose.rotations))
    contacts = _foot_contacts(body, pose.positions, pose.rotations)
    return Take(
        frame_rate=float(rate_hz),
        times=times,
        positions=pose.positions.copy(),
        orientations=orientations,
        joint_angles=joint_angles_from_orientations(orientations),
        com=pose.com(),
        foot_contacts=contacts,
        calibration=_calibration(body),
        points=body.points,
        metadata=TakeMetadata(
            mvnx_version=4,
            mvn_version="",
            mvn_build="nao-imitation synthetic take (not an MVN recording)",
            configuration="FullBody",
            subject=f"synthetic {BODY_HEIGHT_M:.2f} m {BODY_MASS_KG:.0f} kg adult",
            original_filename=f"{name}.mvnx",
            comment=f"SYNTHETIC, generated by `nao-imitate synth`: {motion.description}.",
        ),
    )


def foot_points_world(body: Body, positions: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(T, 4, 3) left heel, left toe tip, right heel, right toe tip in the world frame."""
    out = []
    for side in ("Left", "Right"):
        foot, toe = segment_index(f"{side}Foot"), segment_index(f"{side}Toe")
        heel = body.points[f"{side}Foot"][f"p{side}HeelFoot"]
        tip = body.points[f"{side}Toe"][f"p{side}Toe"]
        out.append(positions[:, foot] + np.einsum("tij,j->ti", rot[:, foot], heel))
        out.append(positions[:, toe] + np.einsum("tij,j->ti", rot[:, toe], tip))
    return np.stack(out, axis=1)


def _foot_contacts(body: Body, positions: np.ndarray, rot: np.ndarray) -> np.ndarray:
    return foot_points_world(body, positions, rot)[..., 2] < CONTACT_HEIGHT_M


def write_demo_takes(
    out_dir: str | Path, names: Sequence[str] | None = None, rate_hz: float = DEFAULT_RATE_HZ
) -> list[Path]:
    """Generate and write ``names`` (default: all of :data:`MOTIONS`) as ``out_dir/NAME.mvnx``."""
    from nao_imitation_env.human.mvnx_writer import write_mvnx

    out = Path(out_dir)
    written = []
    for name in names or list(MOTIONS):
        path = out / f"{name}.mvnx"
        write_mvnx(generate(name, rate_hz), path, decimals=DEMO_DECIMALS)
        written.append(path)
    return written
