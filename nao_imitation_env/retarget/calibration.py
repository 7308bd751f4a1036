"""Human calibration: body dimensions, floor and reference orientations from the first frames.

The subject starts in an N-pose (standing, arms hanging, palms facing the thighs), as MVN asks for
its own calibration. :meth:`HumanCalibration.from_frames` measures, from the mean of the given
frames (the first frames of a take, or the first frames received from a live stream):

- **Body heading** ``B0`` (3, 3): the rotation about the world vertical whose y axis points from
  the right hip joint to the left one (projected on the floor), so x is the subject's forward.
- **Floor**: each foot's sole height in the world, ``floor_z_world_m[side]``: the lowest of the
  foot's sole points (MVN ``points`` of the Foot and Toe segments: heel, metatarsals, pivot, toe
  tip). Real takes differ in origin and floor height (0.0 m, -0.85 m, ...), so nothing assumes
  z = 0. Without points (a live stream) the sole is put ``BALL_HEIGHT_RATIO`` times the ankle to
  ball-of-foot distance below the Toe segment origin (the ball joint), an anthropometric guess.
  Soles more than ``MAX_FLOOR_MISMATCH_M`` apart in height mean a raised foot: the floor is the
  lower sole for both feet.
- **Heights**: pelvis (hip-joint centre) and ankles above the floor; the ankle height is measured
  from each foot's own sole. If a leg is not upright (see the fallback below) the pelvis height
  is the legs' length, thigh + shank + ankle height, as in a standing N-pose, and a leg that is
  not upright takes the other foot's measures (ankle height, heel and toe extents, sole points).
- **Segment lengths** between MVN segment origins (which are the joint centres), see
  :data:`LENGTH_NAMES`. They are pose independent, so any frames give them.
- **Reference orientations** ``R_ref[s]`` (23 segments) and the **alignment** rotations
  ``A[s] = R_ref[s]^T B0``. The aligned frame of segment s at time t is ``F_s(t) = R_s(t) A[s]``:
  it equals ``B0`` for every segment in the calibration pose, so relative rotations between
  aligned frames are zero in the N-pose whatever the suit's segment frame conventions are, and a
  joint mapping built on them is relative to the subject's own N-pose. If an arm does not hang at
  calibration (its upper arm or forearm more than ``npose_tolerance_rad`` from the vertical, e.g.
  a take that starts mid-gesture), that arm's references fall back to the ideal MVN N-pose
  (:func:`~nao_imitation_env.retarget.body.canonical_npose_rotations`) turned by ``B0``. The
  trunk (pelvis, spine, neck, head, shoulders) and each leg fall back likewise, as a group, when
  a line from joint to joint in it is more than the tolerance off its N-pose direction (a take
  that starts in a squat, a bend or on one leg). The segments that fell back are listed in
  ``fallback_segments``.
- **Hand point** (palm centre) and **sole points** in their segment frames, used every frame.
- **Feet**: ankle separation, each foot's toe-out angle, heel and toe extents from the ankle.
- **CoM** at calibration (from the frames, or from segment masses if they have none).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human import rotations
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.segments import SEGMENT_NAMES
from nao_imitation_env.human.take import Take
from nao_imitation_env.retarget import geometry as geo
from nao_imitation_env.retarget.body import (
    HEAD,
    LIMBS,
    NECK,
    PELVIS,
    SIDES,
    canonical_npose_rotations,
)

#: Without sole points: the sole lies this fraction of the ankle to ball-joint distance below the
#: ball joint (the real takes with points measure 0.08 to 0.15).
BALL_HEIGHT_RATIO = 0.12
#: Without hand points: the palm centre lies this fraction of the forearm length beyond the wrist.
HAND_POINT_FOREARM_RATIO = 0.38
#: Without sole points: heel and toe tip extents from the ankle, in units of the horizontal ankle to
#: ball-joint distance (an average adult foot: heel 0.05 m behind, toe 0.2 m ahead of the ankle).
HEEL_EXTENT_RATIO = 0.3
TOE_EXTENT_RATIO = 1.35
#: The calibration pose must have the trunk (hip centre to shoulder centre) closer than this to
#: the vertical.
MAX_CALIBRATION_LEAN_RAD = math.radians(45.0)
#: Default duration of the N-pose window at the start of a take, seconds.
DEFAULT_CALIBRATION_S = 0.2
#: Soles further apart in height than this at calibration: one foot is off the floor, which is
#: then the lower sole's for both feet (standing feet differ by under 1 cm in the real takes).
MAX_FLOOR_MISMATCH_M = 0.03

_SPINE = (PELVIS, *(SEGMENT_NAMES.index(n) for n in ("L5", "L3", "T12", "T8")))


@dataclass(frozen=True)
class _NPoseGroup:
    """Segments that fall back to the ideal N-pose together, judged by the lines from segment
    origin to segment origin (joint centres) that point along ``direction`` in an N-pose. Joint
    positions, unlike segment axes, do not depend on the suit's segment frames."""

    segments: tuple[int, ...]
    links: tuple[tuple[int, int], ...]
    direction: tuple[float, float, float]

    def is_off(self, pos: np.ndarray, tolerance_rad: float) -> bool:
        """True if a link of ``pos`` (23, 3) is more than ``tolerance_rad`` off the direction."""
        return any(
            geo.angle_between(pos[b] - pos[a], np.array(self.direction)) > tolerance_rad
            for a, b in self.links
        )


#: Each arm, judged by its upper arm and forearm; the trunk, judged by its spine (not by the
#: neck: a subject standing in N-pose may look down); each leg, judged by its thigh and shank (a
#: standing foot's ankle to ball line slopes by 20 to 35 deg in the real takes, too close to the
#: tolerance to judge by).
_NPOSE_GROUPS: tuple[_NPoseGroup, ...] = (
    *(
        _NPoseGroup(
            segments=m.arm,
            links=((m.upper_arm, m.forearm), (m.forearm, m.hand)),
            direction=(0.0, 0.0, -1.0),
        )
        for m in LIMBS
    ),
    _NPoseGroup(
        segments=(*_SPINE, NECK, HEAD, *(limbs.shoulder for limbs in LIMBS)),
        links=tuple(zip(_SPINE, (*_SPINE[1:], NECK), strict=True)),
        direction=(0.0, 0.0, 1.0),
    ),
    *(
        _NPoseGroup(
            segments=(m.thigh, m.shank, m.foot, m.toe),
            links=((m.thigh, m.shank), (m.shank, m.foot)),
            direction=(0.0, 0.0, -1.0),
        )
        for m in LIMBS
    ),
)

#: Keys of :attr:`HumanCalibration.lengths_m`. Per-side entries hold a (2,) array (left, right).
LENGTH_NAMES: tuple[str, ...] = (
    "hip_width",  # hip joint to hip joint
    "torso",  # hip-joint centre to shoulder-joint centre
    "shoulder_width",  # shoulder joint to shoulder joint
    "neck",  # shoulder-joint centre to the head joint (C1)
    "upper_arm",  # (2,) shoulder joint to elbow
    "forearm",  # (2,) elbow to wrist
    "hand",  # (2,) wrist to the hand point (palm centre)
    "thigh",  # (2,) hip joint to knee
    "shank",  # (2,) knee to ankle
)


class CalibrationError(NaoImitationError):
    """The calibration frames give no usable calibration (no finite frame, degenerate body)."""


def _hand_point_label(points: dict[str, np.ndarray], side: str) -> np.ndarray | None:
    s = side.capitalize()
    if f"p{s}HandPalm" in points:
        return np.asarray(points[f"p{s}HandPalm"], dtype=float)
    if f"p{s}TopOfHand" in points:
        return 0.5 * np.asarray(points[f"p{s}TopOfHand"], dtype=float)
    return None


def _sole_labels(points: dict[str, np.ndarray]) -> list[str]:
    """Point labels on the underside of a foot: everything but joints and the top of the foot."""
    return [k for k in points if not k.startswith("j") and "TopOf" not in k]


def frame_is_finite(frame: HumanFrame) -> bool:
    """True if the positions and orientations of ``frame`` are all finite."""
    positions_ok = np.isfinite(frame.positions_world_m).all()
    return bool(positions_ok and np.isfinite(frame.orientations_wxyz).all())


@dataclass(frozen=True, eq=False)
class HumanCalibration:
    """What the retargeter knows about the subject. World = the MVN world of the frames.

    Attributes:
        heading_world: (3, 3) body heading ``B0`` (x forward, y left, z up) in the world.
        floor_z_world_m: (2,) sole height of the left and right foot in the world, m.
        pelvis_height_m: hip-joint centre above the mean floor height, m.
        ankle_height_m: (2,) ankle joint above its foot's floor, m.
        lengths_m: segment lengths by :data:`LENGTH_NAMES`, m.
        reference_rotations: (23, 3, 3) segment orientations (segment to world) of the N-pose.
        alignment: (23, 3, 3) ``A[s] = reference_rotations[s]^T heading_world``.
        fallback_segments: names of the segments whose reference is the ideal MVN N-pose.
        forearm_in_upper_arm: (2, 3) unit forearm direction (elbow to wrist) in the aligned upper
            arm frame at calibration (``(0, 0, -1)`` for a straight arm; a real N-pose shows the
            elbow's carrying angle); the elbow mapping measures flexion from it.
        hand_point_segment_m: (2, 3) the hand point in the left / right Hand segment frame, m.
        sole_point_segments: per foot, (k,) int segment index of each sole point (Foot or Toe).
        sole_point_offsets_m: per foot, (k, 3) sole points in their segment frames, m.
        heel_extent_m: (2,) heel distance behind the ankle, along the foot, m.
        toe_extent_m: (2,) toe tip distance ahead of the ankle, along the foot, m.
        foot_separation_m: horizontal distance between the two ankles, m.
        foot_yaw_rad: (2,) heading of each foot (ankle to ball joint) relative to ``B0``, rad.
        foot_point_z_world_m: (4,) world z of the left ankle, left ball, right ankle and right ball
            joints (Foot and Toe segment origins) in the calibration pose, m.
        com_world_m: (3,) centre of mass in the calibration pose, world, m.
        head_com_offset_m: CoM of head and neck above the head joint (C1), along the head's z, m.
        time_s: time of the first calibration frame, s.
        num_frames: number of frames averaged.
        has_points: whether segment points (MVNX ``points``) were used.
    """

    heading_world: np.ndarray
    floor_z_world_m: np.ndarray
    pelvis_height_m: float
    ankle_height_m: np.ndarray
    lengths_m: dict[str, float | np.ndarray]
    reference_rotations: np.ndarray
    alignment: np.ndarray
    fallback_segments: tuple[str, ...]
    forearm_in_upper_arm: np.ndarray
    hand_point_segment_m: np.ndarray
    sole_point_segments: tuple[np.ndarray, np.ndarray]
    sole_point_offsets_m: tuple[np.ndarray, np.ndarray]
    heel_extent_m: np.ndarray
    toe_extent_m: np.ndarray
    foot_separation_m: float
    foot_yaw_rad: np.ndarray
    foot_point_z_world_m: np.ndarray
    com_world_m: np.ndarray
    head_com_offset_m: float
    time_s: float
    num_frames: int
    has_points: bool

    @functools.cached_property
    def floor_height_world_m(self) -> float:
        """Mean of the two feet's floor heights, world z, m (computed once: read every frame)."""
        return float(np.mean(self.floor_z_world_m))

    @functools.cached_property
    def sole_points_both_feet(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sole points of both feet in one list (left foot's first): segment indices
        (k_l + k_r,), offsets in their segment frames (k_l + k_r, 3), m, and the index where each
        foot's points start, ``(0, k_l)`` (for ``np.minimum.reduceat``)."""
        if min(len(seg) for seg in self.sole_point_segments) == 0:
            raise CalibrationError("calibration: a foot has no sole points")
        segments = np.concatenate(self.sole_point_segments)
        offsets = np.concatenate(self.sole_point_offsets_m)
        starts = np.array([0, len(self.sole_point_segments[0])])
        for array in (segments, offsets, starts):
            array.setflags(write=False)
        return segments, offsets, starts

    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_take(
        cls,
        take: Take,
        duration_s: float = DEFAULT_CALIBRATION_S,
        npose_tolerance_rad: float = math.radians(35.0),
    ) -> HumanCalibration:
        """Calibrate on the frames of the first ``duration_s`` seconds of ``take`` (at least one),
        with the take's segment points."""
        n = int(np.searchsorted(take.times, take.times[0] + duration_s, side="right"))
        frames = [take.frame(i) for i in range(max(1, n))]
        return cls.from_frames(frames, take.points, npose_tolerance_rad)

    @classmethod
    def from_frames(
        cls,
        frames: Sequence[HumanFrame],
        points: dict[str, dict[str, np.ndarray]] | None = None,
        npose_tolerance_rad: float = math.radians(35.0),
    ) -> HumanCalibration:
        """Calibrate on ``frames`` (non-finite frames are skipped) and optional segment points
        (``Take.points``: segment name -> label -> (3,) offset in the segment frame)."""
        good = [f for f in frames if frame_is_finite(f)]
        if not good:
            raise CalibrationError(
                f"calibration: none of the {len(frames)} calibration frames is finite"
            )
        points = points or {}
        pos = np.mean([f.positions_world_m for f in good], axis=0)
        rots = rotations.to_matrix(np.array([f.orientations_wxyz for f in good]))
        ref_measured = np.array([geo.average_rotation(rots[:, s]) for s in range(23)])

        hips = np.array([pos[LIMBS[k].thigh] for k in range(2)])
        hip_line = hips[0] - hips[1]
        hip_line[2] = 0.0
        if np.linalg.norm(hip_line) < 0.02:
            raise CalibrationError(
                "calibration: the hip joints are less than 2 cm apart on the floor plane "
                f"({np.linalg.norm(hip_line):.3f} m); the frames do not show a standing person"
            )
        heading = geo.heading_rotation(np.cross(geo.unit(hip_line), geo.UP))
        shoulders = np.array([pos[LIMBS[k].upper_arm] for k in range(2)])
        lean = geo.angle_between(shoulders.mean(axis=0) - hips.mean(axis=0), geo.UP)
        if lean > MAX_CALIBRATION_LEAN_RAD:
            raise CalibrationError(
                f"calibration: the trunk is {math.degrees(lean):.0f} deg from the vertical; the "
                "calibration frames must show the subject standing upright (N-pose)"
            )

        # Reference orientations: measured, except the arms, trunk and legs not as in an N-pose
        # (a take that starts mid-gesture, in a squat, a bend or on one leg).
        reference = ref_measured.copy()
        canonical = canonical_npose_rotations()
        fallback: list[str] = []
        for group in _NPOSE_GROUPS:
            if group.is_off(pos, npose_tolerance_rad):
                for s in group.segments:
                    reference[s] = heading @ canonical[s]
                    fallback.append(SEGMENT_NAMES[s])
        alignment = np.einsum("sji,jk->sik", reference, heading)

        lengths = _lengths(pos)
        forearm_in_upper_arm = np.zeros((2, 3))
        for k, limbs in enumerate(LIMBS):
            if SEGMENT_NAMES[limbs.upper_arm] in fallback:
                forearm_in_upper_arm[k] = -geo.UP  # the ideal N-pose: a straight arm
            else:
                forearm_in_upper_arm[k] = heading.T @ geo.unit(pos[limbs.hand] - pos[limbs.forearm])
        for key in ("hip_width", "torso", "shoulder_width"):
            if lengths[key] < 0.02:
                raise CalibrationError(f"calibration: {key} length {lengths[key]:.3f} m < 2 cm")

        # Hand points (palm centre) in the hand segment frames.
        hand_pts = np.zeros((2, 3))
        for k, (limbs, side) in enumerate(zip(LIMBS, SIDES, strict=True)):
            p = _hand_point_label(points.get(SEGMENT_NAMES[limbs.hand], {}), side)
            if p is None:
                # Straight wrist: continue the forearm, in the hand's reference frame.
                forearm_dir = geo.unit(pos[limbs.hand] - pos[limbs.forearm])
                if SEGMENT_NAMES[limbs.hand] in fallback:
                    forearm_dir = -geo.UP
                p = (
                    reference[limbs.hand].T
                    @ forearm_dir
                    * HAND_POINT_FOREARM_RATIO
                    * lengths["forearm"][k]
                )
            hand_pts[k] = p
        lengths["hand"] = np.linalg.norm(hand_pts, axis=1)

        # Sole points and floor per foot.
        seg_idx: list[np.ndarray] = []
        offsets: list[np.ndarray] = []
        floor = np.zeros(2)
        heel = np.zeros(2)
        toe_ext = np.zeros(2)
        foot_yaw = np.zeros(2)
        has_points = False
        for k, limbs in enumerate(LIMBS):
            idx, off = [], []
            for s in (limbs.foot, limbs.toe):
                seg_points = points.get(SEGMENT_NAMES[s], {})
                for label in _sole_labels(seg_points):
                    idx.append(s)
                    off.append(np.asarray(seg_points[label], dtype=float))
            ankle, ball = pos[limbs.foot], pos[limbs.toe]
            ankle_to_ball = float(np.linalg.norm(ball - ankle))
            # Along the foot: the ankle to ball-joint direction on the floor plane.
            forward = ball - ankle
            forward[2] = 0.0
            forward = geo.unit(forward)
            foot_yaw[k] = geo.wrap_angle(math.atan2(forward[1], forward[0]) - geo.yaw_of(heading))
            if idx:
                has_points = True
                world = np.array(
                    [pos[s] + ref_measured[s] @ o for s, o in zip(idx, off, strict=True)]
                )
                floor[k] = float(np.min(world[:, 2]))
                along = (world - ankle) @ forward
                heel[k] = max(0.0, -float(np.min(along)))
                toe_ext[k] = max(0.0, float(np.max(along)))
            else:
                floor[k] = float(ball[2] - BALL_HEIGHT_RATIO * ankle_to_ball)
                under_ankle = np.array([ankle[0], ankle[1], floor[k]])
                under_ball = np.array([ball[0], ball[1], floor[k]])
                idx = [limbs.foot, limbs.toe]
                off = [
                    ref_measured[limbs.foot].T @ (under_ankle - ankle),
                    ref_measured[limbs.toe].T @ (under_ball - ball),
                ]
                horizontal = math.hypot(*(ball - ankle)[:2])
                heel[k] = HEEL_EXTENT_RATIO * horizontal
                toe_ext[k] = TOE_EXTENT_RATIO * horizontal
            seg_idx.append(np.array(idx, dtype=int))
            offsets.append(np.array(off, dtype=float))

        ankles = np.array([pos[limbs.foot] for limbs in LIMBS])
        ankle_height = ankles[:, 2] - floor  # above each foot's own sole
        foot_point_z = np.array([[pos[m.foot, 2], pos[m.toe, 2]] for m in LIMBS])
        if abs(floor[0] - floor[1]) > MAX_FLOOR_MISMATCH_M:
            # A raised foot: the floor is under the other one, and the raised foot's joints
            # rest that much lower on it.
            foot_point_z -= (floor - floor.min())[:, None]
            floor = np.full(2, floor.min())
        bent = [SEGMENT_NAMES[m.thigh] in fallback for m in LIMBS]
        for k in range(2):
            if bent[k] and not bent[1 - k]:
                # A raised or bent leg's foot may point: it takes the standing foot's
                # measures (the two feet are alike).
                for values in (ankle_height, heel, toe_ext, foot_point_z):
                    values[k] = values[1 - k]
        hip_centre = hips.mean(axis=0)
        pelvis_height = float(hip_centre[2] - floor.mean())
        if any(bent):
            # The standing height is the legs' length: an N-pose's legs hang straight (in the
            # full-body real takes the measured height is within 4 mm of it).
            pelvis_height = float(np.mean(lengths["thigh"] + lengths["shank"] + ankle_height))
        if not pelvis_height > 0.3:
            raise CalibrationError(
                f"calibration: the hip joints are {pelvis_height:.3f} m above the floor; the "
                "frames do not show a standing person"
            )
        if np.any(ankle_height <= 0.0):
            raise CalibrationError(
                f"calibration: ankle heights {ankle_height.tolist()} m; the sole is not below them"
            )
        head_points = points.get(SEGMENT_NAMES[HEAD], {})
        if "pTopOfHead" in head_points:
            head_com = 0.5 * float(np.linalg.norm(head_points["pTopOfHead"]))
        else:
            head_com = float(np.linalg.norm(pos[HEAD] - pos[NECK]))

        coms = [f.com_world_m for f in good if f.com_world_m is not None]
        coms = [c for c in coms if np.all(np.isfinite(c))]
        calib = cls(
            heading_world=heading,
            floor_z_world_m=floor,
            pelvis_height_m=pelvis_height,
            ankle_height_m=ankle_height,
            lengths_m=lengths,
            reference_rotations=reference,
            alignment=alignment,
            fallback_segments=tuple(fallback),
            forearm_in_upper_arm=forearm_in_upper_arm,
            hand_point_segment_m=hand_pts,
            sole_point_segments=(seg_idx[0], seg_idx[1]),
            sole_point_offsets_m=(offsets[0], offsets[1]),
            heel_extent_m=heel,
            toe_extent_m=toe_ext,
            foot_separation_m=float(math.hypot(*(ankles[0] - ankles[1])[:2])),
            foot_yaw_rad=foot_yaw,
            foot_point_z_world_m=foot_point_z.reshape(4),
            com_world_m=np.zeros(3),
            head_com_offset_m=head_com,
            time_s=float(good[0].time_s),
            num_frames=len(good),
            has_points=has_points,
        )
        if coms:
            com = np.mean(coms, axis=0)
        else:
            from nao_imitation_env.retarget.human_com import segment_com_world

            com = np.mean([segment_com_world(f, calib) for f in good], axis=0)
        object.__setattr__(calib, "com_world_m", com)
        return calib


def _lengths(pos: np.ndarray) -> dict[str, float | np.ndarray]:
    """Segment lengths (see LENGTH_NAMES) from segment origins (23, 3)."""

    def dist(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.linalg.norm(a - b))

    left, right = LIMBS
    hip_c = 0.5 * (pos[left.thigh] + pos[right.thigh])
    sh_c = 0.5 * (pos[left.upper_arm] + pos[right.upper_arm])
    return {
        "hip_width": dist(pos[left.thigh], pos[right.thigh]),
        "torso": dist(hip_c, sh_c),
        "shoulder_width": dist(pos[left.upper_arm], pos[right.upper_arm]),
        "neck": dist(sh_c, pos[HEAD]),
        "upper_arm": np.array([dist(pos[m.upper_arm], pos[m.forearm]) for m in LIMBS]),
        "forearm": np.array([dist(pos[m.forearm], pos[m.hand]) for m in LIMBS]),
        "hand": np.zeros(2),  # filled from the hand points by from_frames
        "thigh": np.array([dist(pos[m.thigh], pos[m.shank]) for m in LIMBS]),
        "shank": np.array([dist(pos[m.shank], pos[m.foot]) for m in LIMBS]),
    }
