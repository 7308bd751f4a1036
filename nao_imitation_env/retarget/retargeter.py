"""The retargeter: human frames in, one :class:`Targets` per frame out (reactive, no look-ahead).

Per frame (:meth:`Retargeter.step`):

1. Reject a frame whose positions or orientations are not finite: the last targets are held and
   returned with ``valid=False`` (None before the first good frame). Missing or non-finite
   optional fields only switch sources: no CoM -> CoM from segment masses
   (:mod:`.human_com`); no or non-finite foot contacts -> support phase from foot heights.
2. Calibrate on the first good frame unless a :class:`HumanCalibration` was given.
3. Human support phase: :class:`~nao_imitation_env.balance.support_phase.SupportPhaseDetector`
   (MVN foot contacts when present, else foot height and speed, with hysteresis and debounce).
4. Robot support phase: :class:`~nao_imitation_env.balance.support_phase.LiftOffGate` lets the
   robot lift a foot only once the retargeted CoM reference is over the other foot (inside its
   sole shrunk by ``lift_off_margin_m``); until then the phase stays double support and
   ``com_target_phase`` names the foot to move the CoM over. Back to double support, the swing
   foot first descends to the floor at ``landing_speed_m_s``.
5. In the support frame of that phase (:mod:`.support`): segment-wise scaling (:mod:`.scaling`)
   gives hand, elbow and swing-foot targets; the CoM reference comes from the normalised offsets
   between the feet (thesis eq. 3.10 to 3.13, :func:`~nao_imitation_env.balance.retarget_com`)
   with the robot's nominal sole points; the base height from the pelvis (eq. 3.14 to 3.16, 3.15
   read as ``Delta_R = (h_R / h_H) Delta_H``); base and head orientation from the human pelvis and
   head; NAO joint angles from :mod:`.joint_map`.

Swing foot: it keeps the human foot's scaled pose in the air; within ``landing_height_m`` of the
floor it is blended towards the robot's nominal sole place, flat and heading straight, so it
lands flat where double support expects it; it never goes below the floor and keeps
``min_foot_separation_m`` sideways from the stance ankle. Steps (feet landing elsewhere) are not
retargeted: the robot's feet return to their nominal stance.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from nao_imitation_env.balance.com_retarget import (
    NAO_FOOT_EXTENT,
    FootExtent,
    base_height_ratio,
    retarget_base_height,
    retarget_com,
)
from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.support_phase import (
    LiftOffGate,
    SupportPhaseConfig,
    SupportPhaseDetector,
)
from nao_imitation_env.balance.support_polygon import SupportPolygon
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.take import Take
from nao_imitation_env.retarget import geometry as geo
from nao_imitation_env.retarget.body import HEAD, LIMBS, PELVIS
from nao_imitation_env.retarget.calibration import HumanCalibration, frame_is_finite
from nao_imitation_env.retarget.human_com import segment_com_world
from nao_imitation_env.retarget.joint_map import JointMapping, map_joints
from nao_imitation_env.retarget.keypoints import human_keypoints
from nao_imitation_env.retarget.scaling import (
    NAO_SEGMENTS,
    RobotSegments,
    ScaledBody,
    scale_to_robot,
)
from nao_imitation_env.retarget.support import human_support_frame, robot_soles
from nao_imitation_env.robot import constants as nao

#: NAO's torso height above the soles with straight legs (the zero pose), m.
STRAIGHT_TORSO_HEIGHT_M = NAO_SEGMENTS.leg_m + nao.HIP_OFFSET_Z_M
#: The project's ``stand`` posture (models/nao_v5.xml keyframe): knees 0.4 rad, hip pitch -0.16,
#: feet flat. Its torso height is the default start of the base-height target.
STAND_KNEE_RAD = 0.40
STAND_HIP_PITCH_RAD = -0.16
STAND_TORSO_HEIGHT_M = (
    nao.FOOT_HEIGHT_M
    + nao.TIBIA_LENGTH_M * math.cos(STAND_KNEE_RAD + STAND_HIP_PITCH_RAD)
    + nao.THIGH_LENGTH_M * math.cos(STAND_HIP_PITCH_RAD)
    + nao.HIP_OFFSET_Z_M
)
#: Forward offset of NAO's CoM from its ankles in ``stand``, m (pinocchio on models/nao_v5.xml;
#: tests/test_retarget_com_rest.py checks it). The CoM reference starts there.
STAND_COM_FORWARD_M = 0.0139


@dataclass(frozen=True)
class RetargetConfig:
    """Parameters of the :class:`Retargeter` (SI units).

    Attributes:
        robot_half_foot_separation_m: ``a``: the robot's ankles stand ``2 a`` apart.
        base_height_initial_m: robot torso height target for the calibration pose (eq. 3.16's
            ``base_R(0)``); None: :data:`STAND_TORSO_HEIGHT_M`.
        base_height_min_m, base_height_max_m: bounds of the base height target.
        base_roll_max_rad, base_pitch_max_rad, base_yaw_max_rad: bounds of the base orientation
            target (roll, pitch and yaw of ``R_z(yaw) R_y(pitch) R_x(roll)`` in the support frame).
        min_foot_separation_m: least sideways distance of the swing ankle from the stance ankle.
        landing_height_m: below this height the swing foot is blended to its flat nominal place.
        landing_speed_m_s: descent speed of the swing foot once the human is back on both feet.
        touchdown_height_m: swing-foot height at which the robot is back in double support.
        lift_off_margin_m: the CoM reference must be this far inside the stance sole to lift.
        com_forward_rest_m: where the robot's CoM reference sits, forward of the ankles, while
            the human stands as at calibration. Eq. 3.12/3.13 map the human's forward CoM offset
            absolutely; people stand with the CoM further forward than a NAO in ``stand`` does
            (and over different foot proportions), so the forward displacement is taken
            relative to the first frame's and added to this.
        wrist_yaw_npose_rad: NAO's WristYaw for the human's N-pose palm.
        support: thresholds of the human support-phase detector.
        segments: NAO segment lengths used by the scaling.
        upper_body_only: the recording tracks the upper body only (MVN ``configuration=
            "UpperBody"``: pelvis pinned, legs static): then the robot stands still in double
            support (base at ``base_height_start_m``, upright; CoM reference midway between the
            ankles; legs of ``q_human_rad`` in the ``stand`` posture) and the scaling starts at
            the robot's hip centre. None: decided from the take's metadata where there is one
            (:func:`retarget_take`, :meth:`Retargeter.for_take`), else False.
    """

    robot_half_foot_separation_m: float = nao.HIP_OFFSET_Y_M
    base_height_initial_m: float | None = None
    base_height_min_m: float = 0.23
    base_height_max_m: float = STRAIGHT_TORSO_HEIGHT_M - 0.002
    base_roll_max_rad: float = 0.3
    base_pitch_max_rad: float = 0.6
    base_yaw_max_rad: float = 0.8
    min_foot_separation_m: float = 0.09
    landing_height_m: float = 0.03
    landing_speed_m_s: float = 0.1
    touchdown_height_m: float = 0.002
    lift_off_margin_m: float = 0.02
    com_forward_rest_m: float = STAND_COM_FORWARD_M
    wrist_yaw_npose_rad: float = 0.0
    support: SupportPhaseConfig = field(default_factory=SupportPhaseConfig)
    segments: RobotSegments = NAO_SEGMENTS
    upper_body_only: bool | None = None

    def __post_init__(self) -> None:
        positive = (
            "robot_half_foot_separation_m",
            "base_height_min_m",
            "landing_height_m",
            "landing_speed_m_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"RetargetConfig.{name} must be > 0, got {value!r}")
        if not self.base_height_min_m < self.base_height_max_m:
            raise ValueError("RetargetConfig needs base_height_min_m < base_height_max_m")

    @property
    def base_height_start_m(self) -> float:
        if self.base_height_initial_m is None:
            return STAND_TORSO_HEIGHT_M
        return float(self.base_height_initial_m)


@dataclass(frozen=True, eq=False)
class HumanSide:
    """Human-side values of one frame (for metrics and plots). Human support frame, metres.

    Attributes:
        phase: the human's support phase (the detector's, before the lift-off gate).
        hands_support_m: (2, 3) the human's hand points (palm centres), left, right, unscaled.
        com_support_m: (3,) the human's CoM.
        com_from_segments: True if the frame had no usable CoM and it was computed.
        com_offset: eq. 3.10 ``o`` (0 over the left ankle, 1 over the right), clipped to [0, 1].
        com_forward_offset: eq. 3.12 ``o'``, clipped to [0, 1].
        pelvis_height_m: hip-joint centre above the floor.
        foot_height_m: (2,) each foot's lowest sole point above its calibrated floor.
        scaled: the whole body scaled to NAO (robot support frame); ``scaled.hand`` are the hand
            targets.
    """

    phase: SupportPhase
    hands_support_m: np.ndarray
    com_support_m: np.ndarray
    com_from_segments: bool
    com_offset: float
    com_forward_offset: float
    pelvis_height_m: float
    foot_height_m: np.ndarray
    scaled: ScaledBody


@dataclass(frozen=True, eq=False)
class Targets:
    """What the robot should do for one human frame.

    Frames: "support" is the robot's support frame of ``support_phase`` (on the floor, z up,
    x forward; at the stance sole in single support, midway between the ankles in double support,
    see :mod:`.support`); the human side uses the same definition on the human's feet, and
    ``support_pose_world`` / ``support_origin_world_m`` place the human's one in the MVN world.

    Attributes:
        time_s: frame time, s.
        sample: the frame's sample counter.
        valid: False if this frame was rejected and the previous targets are held.
        status: "ok", or why the frame was rejected.
        support_phase: the robot's support phase (after the lift-off gate).
        com_target_phase: while waiting to lift a foot, the stance foot to move the CoM over
            (its sole shrunk by the margin is the balance filter's ``target_polygon``); else None.
        support_pose_world: (3,) the human support frame in the MVN world, (x_m, y_m, yaw_rad).
        support_origin_world_m: (3,) its origin (z = the calibrated floor), MVN world.
        robot_soles_support_m: (2, 3) the robot's sole points (left, right): nominal stance
            points, the swing foot at its target.
        hands_support_m: (2, 3) hand targets (NAO ``l_hand`` / ``r_hand`` sites), left, right.
        elbows_support_m: (2, 3) elbow targets (NAO ``LElbow`` / ``RElbow`` origins).
        swing_side: "left", "right" or None (double support).
        swing_foot_position_support_m: (3,) swing sole target (NAO ``l_sole``/``r_sole`` site), or
            None in double support.
        swing_foot_rotation_support: (3, 3) its orientation (the ankle-roll frame), or None.
        base_height_m: torso origin height target above the floor.
        base_rotation_support: (3, 3) torso orientation target.
        base_rpy_rad: (3,) the same as (roll, pitch, yaw), ``R = R_z(yaw) R_y(pitch) R_x(roll)``.
        head_rotation_support: (3, 3) head orientation target (NAO ``Head`` link).
        com_ref_support_m: (2,) CoM reference on the floor plane (eq. 3.10 to 3.13), before the
            balance filter.
        q_human_rad: (24,) human-mapped NAO joint angles in ``JOINT_NAMES`` order, within limits.
        q_human_clipped: (24,) bool, joints whose mapped angle was clipped to a limit.
        human: the human-side values used (:class:`HumanSide`).
    """

    time_s: float
    sample: int
    valid: bool
    status: str
    support_phase: SupportPhase
    com_target_phase: SupportPhase | None
    support_pose_world: np.ndarray
    support_origin_world_m: np.ndarray
    robot_soles_support_m: np.ndarray
    hands_support_m: np.ndarray
    elbows_support_m: np.ndarray
    swing_side: str | None
    swing_foot_position_support_m: np.ndarray | None
    swing_foot_rotation_support: np.ndarray | None
    base_height_m: float
    base_rotation_support: np.ndarray
    base_rpy_rad: np.ndarray
    head_rotation_support: np.ndarray
    com_ref_support_m: np.ndarray
    q_human_rad: np.ndarray
    q_human_clipped: np.ndarray
    human: HumanSide


def stand_legs(mapping: JointMapping) -> JointMapping:
    """``mapping`` with the leg joints set to the ``stand`` posture (feet flat, knees bent)."""
    q = mapping.q_rad.copy()
    for side in "LR":
        q[_JOINT[side + "HipYawPitch"]] = 0.0
        q[_JOINT[side + "HipRoll"]] = 0.0
        q[_JOINT[side + "HipPitch"]] = STAND_HIP_PITCH_RAD
        q[_JOINT[side + "KneePitch"]] = STAND_KNEE_RAD
        q[_JOINT[side + "AnklePitch"]] = -(STAND_HIP_PITCH_RAD + STAND_KNEE_RAD)
        q[_JOINT[side + "AnkleRoll"]] = 0.0
    unclipped = np.where(_LEG_JOINTS, q, mapping.q_unclipped_rad)
    return JointMapping(q_rad=q, q_unclipped_rad=unclipped)


_JOINT = {name: i for i, name in enumerate(nao.JOINT_NAMES)}
_LEG_JOINTS = np.array(["Hip" in n or "Knee" in n or "Ankle" in n for n in nao.JOINT_NAMES])


def _bounded_rotation(r: np.ndarray, bounds_rad: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (3,) of ``r``, each within ``+-bounds_rad`` (3,)."""
    # np.clip's arithmetic (a NaN stays NaN) without the overhead of its wrapper.
    return np.minimum(np.maximum(geo.rpy_from_matrix(r), -bounds_rad), bounds_rad)


class Retargeter:
    """Streaming retargeter; feed frames in time order (see the module docstring).

    Args:
        calibration: the subject's calibration; None: taken from the first good frame.
        config: parameters.
        points: MVNX segment points (``Take.points``) for calibrating from the first frame.
    """

    def __init__(
        self,
        calibration: HumanCalibration | None = None,
        config: RetargetConfig | None = None,
        points: dict[str, dict[str, np.ndarray]] | None = None,
    ) -> None:
        self.config = config if config is not None else RetargetConfig()
        self._points = points
        self.calibration: HumanCalibration | None = None
        self.rejected_frames = 0
        self._last: Targets | None = None
        self._last_q_unclipped: np.ndarray | None = None
        self._com_forward_shift_m: float | None = None
        self.gate = LiftOffGate(margin_m=self.config.lift_off_margin_m)
        cfg = self.config
        self._rpy_max_rad = np.array(
            [cfg.base_roll_max_rad, cfg.base_pitch_max_rad, cfg.base_yaw_max_rad], dtype=float
        )
        if calibration is not None:
            self._set_calibration(calibration)

    @classmethod
    def for_take(
        cls,
        take: Take,
        config: RetargetConfig | None = None,
        calibration: HumanCalibration | None = None,
    ) -> Retargeter:
        """A retargeter calibrated on the first frames of ``take``
        (:meth:`HumanCalibration.from_take`) unless ``calibration`` is given; an
        ``upper_body_only`` left at None follows the take's MVN configuration."""
        config = config if config is not None else RetargetConfig()
        if config.upper_body_only is None:
            upper = take.metadata.configuration.strip().lower() == "upperbody"
            config = dataclasses.replace(config, upper_body_only=upper)
        return cls(calibration or HumanCalibration.from_take(take), config)

    def _set_calibration(self, calib: HumanCalibration) -> None:
        self.calibration = calib
        self.detector = SupportPhaseDetector(self.config.support, calib.foot_point_z_world_m)
        self.human_extent = FootExtent(
            back_m=float(np.mean(calib.heel_extent_m)),
            forward_m=float(np.mean(calib.toe_extent_m)),
        )
        self.base_ratio = base_height_ratio(self.config.segments.leg_m, calib.pelvis_height_m)
        a = self.config.robot_half_foot_separation_m
        self._sole_polygons = (
            SupportPolygon.from_foot("left", np.array([0.0, a, 0.0]), frame="support"),
            SupportPolygon.from_foot("right", np.array([0.0, -a, 0.0]), frame="support"),
        )
        self.gate.reset()
        self._com_forward_shift_m = None

    @property
    def last_targets(self) -> Targets | None:
        return self._last

    def step(self, frame: HumanFrame) -> Targets | None:
        """Targets for ``frame``; None only before the first frame that could be used."""
        if not frame_is_finite(frame):
            self.rejected_frames += 1
            if self._last is None:
                return None
            self._last = dataclasses.replace(
                self._last,
                time_s=float(frame.time_s),
                sample=int(frame.sample),
                valid=False,
                status="rejected: non-finite segment positions or orientations",
            )
            return self._last
        if self.calibration is None:
            self._set_calibration(HumanCalibration.from_frames([frame], self._points))
        targets = self._compute(frame)
        self._last = targets
        return targets

    # ------------------------------------------------------------------------------------------
    def _compute(self, frame: HumanFrame) -> Targets:
        cfg = self.config
        calib = self.calibration
        kp = human_keypoints(frame, calib)
        upper_only = bool(cfg.upper_body_only)
        human_phase = self.detector.update(
            frame.time_s, frame.positions_world_m, frame.foot_contacts
        )
        if upper_only:
            human_phase = SupportPhase.DOUBLE
        com_world = frame.com_world_m
        from_segments = com_world is None or not np.isfinite(com_world).all()
        if from_segments:
            com_world = segment_com_world(frame, calib, kp)

        # The lift-off gate works in the double-support frame, where both soles are known.
        # Only the ankles are needed there; the whole body is expressed once, in the final frame.
        frame_ds = human_support_frame(SupportPhase.DOUBLE, kp, calib)
        _, r_ds, o_ds = frame_ds
        ankle_ds = (kp.ankle - o_ds) @ r_ds  # = kp.expressed_in(r_ds, o_ds).ankle
        com_ds = r_ds.T @ (com_world - o_ds)
        soles_ds = robot_soles(SupportPhase.DOUBLE, cfg.robot_half_foot_separation_m)
        com_ds_ret = retarget_com(
            com_ds, ankle_ds[0], ankle_ds[1], soles_ds[0], soles_ds[1],
            human_extent=self.human_extent, robot_extent=NAO_FOOT_EXTENT,
        )  # fmt: skip
        if self._com_forward_shift_m is None:
            self._com_forward_shift_m = cfg.com_forward_rest_m - float(com_ds_ret.forward_robot_m)
        com_shift = np.array([self._com_forward_shift_m, 0.0])
        previous = self._last
        landing_z = None
        if previous is not None and previous.swing_foot_position_support_m is not None:
            landing_z = float(previous.swing_foot_position_support_m[2])
            if human_phase != previous.support_phase:
                dt = max(0.0, frame.time_s - previous.time_s)
                landing_z = max(0.0, landing_z - cfg.landing_speed_m_s * dt)
        decision = self.gate.update(
            human_phase, com_ds_ret.com_robot_m + com_shift, *self._sole_polygons,
            swing_foot_height_m=None if landing_z is None else landing_z,
        )  # fmt: skip
        phase = decision.phase

        double = phase == SupportPhase.DOUBLE
        pose, r_s, o_s = frame_ds if double else human_support_frame(phase, kp, calib)
        kp_s = kp.expressed_in(r_s, o_s)
        soles = soles_ds if double else robot_soles(phase, cfg.robot_half_foot_separation_m)
        hip_centre = None
        if upper_only:
            hip_centre = np.array([0.0, 0.0, cfg.base_height_start_m - nao.HIP_OFFSET_Z_M])
        scaled = scale_to_robot(
            kp_s, phase, soles, float(com_ds_ret.offset), cfg.segments, hip_centre_m=hip_centre
        )
        com_s = com_ds if double else r_s.T @ (com_world - o_s)
        if double:
            com_ret = com_ds_ret
        else:
            com_ret = retarget_com(
                com_s, kp_s.ankle[0], kp_s.ankle[1], soles[0], soles[1],
                human_extent=self.human_extent, robot_extent=NAO_FOOT_EXTENT,
            )  # fmt: skip

        swing_side, swing_pos, swing_rot = None, None, None
        robot_soles_out = soles.copy()
        if phase != SupportPhase.DOUBLE:
            k = 1 if phase == SupportPhase.LEFT else 0
            swing_side = ("left", "right")[k]
            swing_pos, swing_rot = self._swing_foot(
                k, scaled.sole[k], r_s.T @ kp.aligned[LIMBS[k].foot], soles[k], landing_z,
                human_phase != phase,
            )  # fmt: skip
            robot_soles_out[k] = swing_pos

        pelvis_h = float(kp_s.hip_centre[2])
        base_h = float(
            retarget_base_height(
                pelvis_h, calib.pelvis_height_m, cfg.base_height_start_m, self.base_ratio
            )
        )
        base_h = min(cfg.base_height_max_m, max(cfg.base_height_min_m, base_h))
        base_rpy = _bounded_rotation(r_s.T @ kp.aligned[PELVIS], self._rpy_max_rad)
        previous_q = None if self._last is None else self._last_q_unclipped
        mapping = map_joints(kp, calib, cfg.wrist_yaw_npose_rad, previous_q)
        self._last_q_unclipped = mapping.q_unclipped_rad
        com_ref = np.asarray(com_ret.com_robot_m, dtype=float) + com_shift
        if upper_only:
            base_h = cfg.base_height_start_m
            base_rpy = np.zeros(3)
            com_ref = np.array([cfg.com_forward_rest_m, 0.0])
            mapping = stand_legs(mapping)
        return Targets(
            time_s=float(frame.time_s),
            sample=int(frame.sample),
            valid=True,
            status="ok",
            support_phase=phase,
            com_target_phase=decision.com_target,
            support_pose_world=np.asarray(pose, dtype=float),
            support_origin_world_m=o_s,
            robot_soles_support_m=robot_soles_out,
            hands_support_m=scaled.hand,
            elbows_support_m=scaled.elbow,
            swing_side=swing_side,
            swing_foot_position_support_m=swing_pos,
            swing_foot_rotation_support=swing_rot,
            base_height_m=base_h,
            base_rotation_support=geo.matrix_from_rpy(base_rpy),
            base_rpy_rad=base_rpy,
            head_rotation_support=r_s.T @ kp.aligned[HEAD],
            com_ref_support_m=com_ref,
            q_human_rad=mapping.q_rad,
            q_human_clipped=mapping.clipped,
            human=HumanSide(
                phase=SupportPhase(human_phase),
                hands_support_m=kp_s.hand,
                com_support_m=com_s,
                com_from_segments=bool(from_segments),
                com_offset=float(com_ret.offset),
                com_forward_offset=float(com_ret.forward_offset),
                pelvis_height_m=pelvis_h,
                foot_height_m=kp.sole_height_m.copy(),
                scaled=scaled,
            ),
        )

    def _swing_foot(
        self,
        k: int,
        scaled_sole: np.ndarray,
        rotation_support: np.ndarray,
        nominal: np.ndarray,
        landing_z: float | None,
        landing: bool,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Swing sole target (3,) and orientation (3, 3) in the support frame (module doc)."""
        cfg = self.config
        pos = np.array(scaled_sole, dtype=float)
        pos[2] = max(0.0, pos[2])
        if landing and landing_z is not None:
            pos[2] = min(pos[2], landing_z)  # back on both feet: come down, never up
        u = geo.smoothstep(pos[2], 0.0, cfg.landing_height_m)
        pos[:2] = nominal[:2] + u * (pos[:2] - nominal[:2])
        side = 1.0 if k == 0 else -1.0  # the swing foot is on this side of the stance foot
        pos[1] = side * max(side * pos[1], cfg.min_foot_separation_m)
        rpy = geo.rpy_from_matrix(rotation_support)
        return pos, geo.matrix_from_rpy(u * rpy)


def retarget_take(
    take: Take,
    config: RetargetConfig | None = None,
    calibration: HumanCalibration | None = None,
) -> list[Targets | None]:
    """Targets for every frame of ``take``, in order (calibrated on its first frames unless
    ``calibration`` is given)."""
    retargeter = Retargeter.for_take(take, config, calibration)
    return [retargeter.step(take.frame(i)) for i in range(take.num_frames)]
