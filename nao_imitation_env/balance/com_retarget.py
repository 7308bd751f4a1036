"""CoM retargeting by the normalised offset between the feet, and base height by the pelvis
ratio (thesis eq. 3.10 to 3.16, with 3.15 read the right way up as in DESIGN.md).

Inputs are floor-plane points (..., 2) (only x, y of the ankles and CoMs). Human points are in
the MVN world frame; robot foot points in any frame (world or support frame); the retargeted
robot CoM comes out in the robot feet's frame. Everything broadcasts over leading axes, so one
call can retarget a whole take.

**Along the feet (eq. 3.10, 3.11).** With ``L``, ``R`` the left and right ankle points and the
ground projection ``C`` of the CoM, the normalised offset along the left-to-right line is

    o = (C_H - L_H) . (R_H - L_H) / |R_H - L_H|^2          (0 over the left ankle, 1 over the right)
    C_R = L_R + o (R_R - L_R)

**Across the feet (eq. 3.12, 3.13).** Let ``n = rot90(u)`` with ``u = (R - L) / |R - L|``: for a
person facing +x with the left foot at +y, ``n`` points forward. The forward displacement of the
CoM from the ankle line, ``d_H = (C_H - L_H) . n_H``, is normalised by the range the CoM can use
in front of and behind the ankles (``-back_H <= d_H <= forward_H``):

    o' = (d_H + back_H) / (forward_H + back_H)
    d_R = o' (forward_R + back_R) - back_R,     C_R += d_R n_R

The thesis measures these ranges as the largest CoM displacements the person and the robot can
hold; lacking that, they are taken from the feet (:class:`FootExtent`): for NAO the sole's reach
from the ankle (0.048 m back, 0.114 m forward); for the human the ankle-to-ball distance forward
and a documented fraction of it back (:func:`human_foot_extent`). ``o`` and ``o'`` are clipped to
[0, 1] by default, so the robot CoM target never leaves the band between its ankles and the
reach of its soles (the balance filter then keeps it inside the actual support polygon).

**Base height (eq. 3.14 to 3.16).** ``Delta_H(t) = base_H(t) - base_H(0)``, ``alpha = h_R / h_H``
(robot floating-base height over human pelvis height, both above the floor at the calibration
pose), ``Delta_R(t) = alpha Delta_H(t)``, ``base_R(t) = base_R(0) + Delta_R(t)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.balance.errors import BalanceInputError
from nao_imitation_env.balance.support_polygon import NAO_SOLE

#: Feet closer than this (m) give no usable foot line; the offset falls back to 0.5.
MIN_FOOT_DISTANCE_M = 1e-3

#: Heel reach behind the ankle as a fraction of the ankle-to-ball distance (an anthropometric
#: approximation: heel about 5 cm behind the ankle, ball about 15 cm in front, for an adult).
HUMAN_HEEL_FRACTION = 0.33


@dataclass(frozen=True)
class FootExtent:
    """How far the CoM may go behind (``back_m``) and in front of (``forward_m``) the ankle line."""

    back_m: float
    forward_m: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.back_m) and np.isfinite(self.forward_m)):
            raise BalanceInputError(f"foot extent must be finite, got {self}")
        if self.back_m + self.forward_m <= 0.0:
            raise BalanceInputError(f"foot extent must span a positive length, got {self}")


#: NAO: the sole rectangle's reach from the ankle.
NAO_FOOT_EXTENT = FootExtent(back_m=-NAO_SOLE.x_min_m, forward_m=NAO_SOLE.x_max_m)


def human_foot_extent(
    ankle_m: np.ndarray, ball_m: np.ndarray, heel_fraction: float = HUMAN_HEEL_FRACTION
) -> FootExtent:
    """A person's :class:`FootExtent` from one ankle point (MVN ``LeftFoot``/``RightFoot``) and
    the ball of the same foot (MVN ``LeftToe``/``RightToe``): forward = their horizontal distance,
    back = ``heel_fraction`` times that. Points are (2,) or (3,), any world frame."""
    ankle = np.asarray(ankle_m, dtype=float)[:2]
    ball = np.asarray(ball_m, dtype=float)[:2]
    forward = float(np.linalg.norm(ball - ankle))
    if not np.isfinite(forward) or forward <= 0.0:
        raise BalanceInputError(f"ankle and ball points give no foot length: {ankle}, {ball}")
    return FootExtent(back_m=heel_fraction * forward, forward_m=forward)


def _xy(points: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(points, dtype=float)
    if arr.shape[-1] not in (2, 3):
        raise BalanceInputError(f"{name} must end in an axis of 2 (x, y) or 3, got {arr.shape}")
    return arr[..., :2]


def _foot_axes(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left-to-right vector, its squared length, and the forward unit normal (rot90 of it)."""
    across = right - left
    length_sq = np.einsum("...i,...i->...", across, across)
    safe = np.where(length_sq > MIN_FOOT_DISTANCE_M**2, length_sq, 1.0)
    unit = across / np.sqrt(safe)[..., None]
    forward = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
    return across, length_sq, forward


def normalized_offset(
    com_m: np.ndarray, left_ankle_m: np.ndarray, right_ankle_m: np.ndarray, *, clip: bool = True
) -> np.ndarray:
    """Eq. 3.10: ``o`` along the left-to-right ankle line (0 left, 1 right), shape (...).

    Feet closer than :data:`MIN_FOOT_DISTANCE_M` give 0.5."""
    com = _xy(com_m, "com_m")
    left = _xy(left_ankle_m, "left_ankle_m")
    right = _xy(right_ankle_m, "right_ankle_m")
    across, length_sq, _ = _foot_axes(left, right)
    degenerate = length_sq <= MIN_FOOT_DISTANCE_M**2
    o = np.einsum("...i,...i->...", com - left, across) / np.where(degenerate, 1.0, length_sq)
    o = np.where(degenerate, 0.5, o)
    return np.clip(o, 0.0, 1.0) if clip else o


def forward_displacement(
    com_m: np.ndarray, left_ankle_m: np.ndarray, right_ankle_m: np.ndarray
) -> np.ndarray:
    """Signed distance (m) of the CoM in front of the ankle line, along its forward normal."""
    com = _xy(com_m, "com_m")
    left = _xy(left_ankle_m, "left_ankle_m")
    _, _, forward = _foot_axes(left, _xy(right_ankle_m, "right_ankle_m"))
    return np.einsum("...i,...i->...", com - left, forward)


@dataclass(frozen=True)
class CoMRetarget:
    """Result of :func:`retarget_com`. Shapes (...) or (..., 2).

    Attributes:
        com_robot_m: (..., 2) robot CoM target in the robot feet's frame.
        offset: ``o`` along the feet (eq. 3.10), after clipping.
        forward_offset: ``o'`` across the feet (eq. 3.12), after clipping.
        forward_robot_m: ``d_R`` (eq. 3.13), the robot CoM's distance in front of its ankle line.
        degenerate: (...) bool, the human's ankles coincide (offset 0.5, no forward part).
    """

    com_robot_m: np.ndarray
    offset: np.ndarray
    forward_offset: np.ndarray
    forward_robot_m: np.ndarray
    degenerate: np.ndarray


def retarget_com(
    com_human_m: np.ndarray,
    left_ankle_human_m: np.ndarray,
    right_ankle_human_m: np.ndarray,
    left_ankle_robot_m: np.ndarray,
    right_ankle_robot_m: np.ndarray,
    *,
    human_extent: FootExtent,
    robot_extent: FootExtent = NAO_FOOT_EXTENT,
    clip: bool = True,
) -> CoMRetarget:
    """Eq. 3.10 to 3.13: the robot CoM (floor-plane) target from the human's CoM and ankles.

    Human points: MVN world (x, y[, z]); robot ankles: (x, y[, z]) in the output frame.
    """
    points = (
        com_human_m,
        left_ankle_human_m,
        right_ankle_human_m,
        left_ankle_robot_m,
        right_ankle_robot_m,
    )
    if all(np.ndim(p) == 1 and len(p) in (2, 3) for p in points):
        return _retarget_one(points, human_extent, robot_extent, clip)
    com_h = _xy(com_human_m, "com_human_m")
    left_h = _xy(left_ankle_human_m, "left_ankle_human_m")
    right_h = _xy(right_ankle_human_m, "right_ankle_human_m")
    left_r = _xy(left_ankle_robot_m, "left_ankle_robot_m")
    right_r = _xy(right_ankle_robot_m, "right_ankle_robot_m")

    across_h, length_sq_h, _ = _foot_axes(left_h, right_h)
    degenerate = length_sq_h <= MIN_FOOT_DISTANCE_M**2
    o = normalized_offset(com_h, left_h, right_h, clip=clip)
    span_h = human_extent.forward_m + human_extent.back_m
    d_h = forward_displacement(com_h, left_h, right_h)
    o_fwd = (d_h + human_extent.back_m) / span_h
    if clip:
        o_fwd = np.clip(o_fwd, 0.0, 1.0)
    d_r = o_fwd * (robot_extent.forward_m + robot_extent.back_m) - robot_extent.back_m
    d_r = np.where(degenerate, 0.0, d_r)
    across_r, _, forward_r = _foot_axes(left_r, right_r)
    com_r = left_r + o[..., None] * across_r + d_r[..., None] * forward_r
    return CoMRetarget(
        com_robot_m=com_r,
        offset=np.asarray(o),
        forward_offset=np.asarray(o_fwd),
        forward_robot_m=np.asarray(d_r),
        degenerate=np.asarray(degenerate),
    )


def _retarget_one(
    points: tuple, human_extent: FootExtent, robot_extent: FootExtent, clip: bool
) -> CoMRetarget:
    """:func:`retarget_com` for one frame, on floats (numpy overhead dominates on 2-vectors)."""
    (cx, cy), (lx, ly), (rx, ry), (lrx, lry), (rrx, rry) = (
        (float(p[0]), float(p[1])) for p in points
    )
    ux, uy = rx - lx, ry - ly
    length_sq = ux * ux + uy * uy
    degenerate = not length_sq > MIN_FOOT_DISTANCE_M**2
    if degenerate:
        o, d_r, o_fwd = (
            0.5,
            0.0,
            (human_extent.back_m / (human_extent.forward_m + human_extent.back_m)),
        )
    else:
        o = ((cx - lx) * ux + (cy - ly) * uy) / length_sq
        length = math.sqrt(length_sq)
        d_h = ((cx - lx) * -uy + (cy - ly) * ux) / length  # along n = rot90(u)
        o_fwd = (d_h + human_extent.back_m) / (human_extent.forward_m + human_extent.back_m)
        if clip:
            o, o_fwd = min(max(o, 0.0), 1.0), min(max(o_fwd, 0.0), 1.0)
        d_r = o_fwd * (robot_extent.forward_m + robot_extent.back_m) - robot_extent.back_m
    ax, ay = rrx - lrx, rry - lry
    length_r = math.hypot(ax, ay)
    fx, fy = (-ay / length_r, ax / length_r) if length_r > MIN_FOOT_DISTANCE_M else (0.0, 0.0)
    return CoMRetarget(
        com_robot_m=np.array([lrx + o * ax + d_r * fx, lry + o * ay + d_r * fy]),
        offset=np.asarray(o),
        forward_offset=np.asarray(o_fwd),
        forward_robot_m=np.asarray(d_r),
        degenerate=np.asarray(degenerate),
    )


def base_height_ratio(robot_base_height_m: float, human_pelvis_height_m: float) -> float:
    """``alpha = h_R / h_H``: robot floating-base height over human pelvis height above the floor,
    both at the calibration pose (eq. 3.15 as corrected in DESIGN.md)."""
    h_r, h_h = float(robot_base_height_m), float(human_pelvis_height_m)
    if not (np.isfinite(h_r) and np.isfinite(h_h) and h_r > 0.0 and h_h > 0.0):
        raise BalanceInputError(f"base and pelvis heights must be > 0, got {h_r} and {h_h}")
    return h_r / h_h


def retarget_base_height(
    pelvis_z_human_m: np.ndarray,
    pelvis_z0_human_m: float,
    base_z0_robot_m: float,
    ratio: float,
) -> np.ndarray:
    """Eq. 3.14 to 3.16: ``base_R(t) = base_R(0) + alpha (pelvis_H(t) - pelvis_H(0))``, in the
    robot's height frame (the one ``base_z0_robot_m`` is in)."""
    return base_z0_robot_m + ratio * (np.asarray(pelvis_z_human_m, dtype=float) - pelvis_z0_human_m)
