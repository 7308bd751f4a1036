"""The controller: one control tick from (human frame, measured robot state) to a joint command.

One :class:`Controller` serves offline retargeting, closed-loop evaluation in MuJoCo, the
Gymnasium environment and the real robot; it never knows which. Per tick, top to bottom:

1. **Retarget** the newest human frame (:class:`~nao_imitation_env.retarget.Retargeter`):
   scaled hand, swing-foot, base and head targets in the support frame, the human-mapped joint
   angles, the CoM reference (thesis eq. 3.10 to 3.13) and the support phase.
2. **Support**: the robot's soles stay where they stand (planned poses in the controller's
   world, a floor frame fixed at :meth:`Controller.reset`). The support frame of the targets'
   phase places the targets in that world; the support polygon is built from the planned soles
   of the robot's *contact* phase, which follows the targets' phase only once the balance
   filter's CoM and DCM are over the stance foot (a foot is never lifted before that) and the
   feasibility guard (:mod:`~nao_imitation_env.control.feasibility`) lets it: the capture point
   of the measured state is over the stance sole. In single support the guard gives the swing
   foot's target (the human's, bounded in reach, speed and acceleration, held or put back down
   as the measured capture point nears or leaves the stance sole). A foot that lands, or that
   unloaded and carries again, has its planned sole re-anchored where the encoders say it is
   (:mod:`~nao_imitation_env.control.reanchor`); from a recording, the CoM moves over the stance
   foot before the human lifts (``lift_ahead``, :mod:`~nao_imitation_env.control.weight_shift`),
   and the swing aims at the human's swing foot a little ahead (``swing_ahead``), so that the
   swing leg, at its velocity limits, trails it to where the human's foot is; the lift itself
   starts that much ahead of the human's. In single support
   the swing leg may use ``swing_leg_velocity_scale`` of its velocity limits.
3. **Balance**: the CoM reference, plus the bounded learned residual and the measured
   centre-of-pressure feedback, goes through the LIPM balance filter, whose ZMP stays inside the
   shrunk polygon (:class:`~nao_imitation_env.balance.BalanceFilter`).
4. **HQP**: the strict hierarchy of DESIGN.md (:func:`~nao_imitation_env.hqp.build_imitation_stack`)
   gives the generalized velocity ``v``; the plan advances ``q <- q (+) v dt``.
5. **Command**: the plan's joint angles, offset by what the position servos give way under
   gravity and led by their lag (:mod:`~nao_imitation_env.control.servo`), pass the safety
   layer (limits, rates, NaN, stale reference) and become the
   :class:`~nao_imitation_env.control.state.JointCommand`.

Measurements (closing the loop): every tick the measured torso tilt (IMU) and centre of pressure
(FSRs, in the planned sole frames) are compared with the plan. The CoP error can shift the
balance filter's reference (``cop_feedback_gain``, bounded; off by default: as an integrator
without leak it winds up on a steady CoP offset), and a tilt
beyond ``tipping_tilt_rad`` switches the controller to *tipping*: the human is ignored and the
command holds the last safe pose, then returns to ``stand`` within the rate limits, so a tipping
robot is noticed from the measurements, not from the plan.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from nao_imitation_env.balance.filter import BalanceFilter, BalanceFilterConfig, BalanceOutput
from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.planar import support_frame_pose, transform_points
from nao_imitation_env.balance.support_polygon import SupportPolygon
from nao_imitation_env.control.contact import Contact
from nao_imitation_env.control.cop import FsrCop
from nao_imitation_env.control.engagement import EngagePose, engagement_weight
from nao_imitation_env.control.feasibility import (
    FeasibilityConfig,
    MeasuredCapturePoint,
    SwingGuard,
)
from nao_imitation_env.control.geometry import flat_on_floor, tilt_rad
from nao_imitation_env.control.nao_stack import (
    LEG_JOINTS,
    add_momentum_rate_bound,
    build_nao_stack,
)
from nao_imitation_env.control.reanchor import ReanchorConfig, SupportAnchor
from nao_imitation_env.control.safety import SafetyConfig, SafetyLayer
from nao_imitation_env.control.servo import ServoFeedforward
from nao_imitation_env.control.state import JointCommand, RobotState
from nao_imitation_env.control.stiffness import LegStiffnessEstimate, StiffnessEstimateConfig
from nao_imitation_env.control.weight_shift import SwingAhead, led_swing_position
from nao_imitation_env.hqp import HierarchicalQP, SolveResult
from nao_imitation_env.hqp.joints import one_dof_joint_names
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.retarget import HumanCalibration, RetargetConfig, Retargeter, Targets
from nao_imitation_env.retarget.geometry import rot_z
from nao_imitation_env.robot import constants as nao
from nao_imitation_env.robot.model import NaoModel

__all__ = [
    "Controller",
    "ControllerConfig",
    "StepInfo",
    "closed_loop_balance_config",
    "tilt_rad",
]


def closed_loop_balance_config() -> BalanceFilterConfig:
    """The balance filter's settings in the controller: the CoM follows its reference through
    the critically damped law alone (``velocity_feedforward=False``; the rest as
    :class:`~nao_imitation_env.balance.filter.BalanceFilterConfig`).

    Without the feedforward the law ``c_ddot = w_n^2 (r - c) - 2 w_n c_dot`` is a second-order
    low-pass of the reference (unit DC gain, no overshoot): a slow motion is followed as with
    it, a brief fast excursion with a smaller, slower CoM motion. A feedforward moves the planned
    CoM at the reference's own speed, faster the faster a take plays, while the measured robot
    leans further than its plan (its position servos yield under the upper body's weight) and
    carries on past the planned CoM when the plan stops: its real CoM then runs ahead of the
    plan over the toes.
    """
    return BalanceFilterConfig(velocity_feedforward=False)


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of :class:`Controller` (SI units).

    Attributes:
        control_rate_hz: ticks per second (50 as ALMotion; 100 as the DCM).
        balance: the LIPM balance filter (margins, residual bound, CoM height). The default
            is :func:`closed_loop_balance_config`: no reference-velocity feedforward.
        safety: the safety layer (limit margin, velocity scale, stale reference).
        retarget: the retargeter (scaling, bounds, support phases).
        com_margin_m: the HQP keeps the CoM inside the support polygon shrunk by this.
        lift_margin_m: the CoM and DCM must be this far inside the stance sole before a foot
            is lifted.
        cop_feedback_gain: fraction of the measured CoP error (measured - planned ZMP) taken
            off the CoM reference each tick (0 disables).
        cop_feedback_bound_m: bound of that correction per axis.
        knee_min_rad: the plan keeps the knees bent at least this much: a straight knee is a
            singularity of the foot constraints (the legs chatter between their velocity
            limits there).
        leg_velocity_scale: the plan moves the leg joints at most this fraction of their
            velocity limits (the safety layer still allows all of it). The hands level reaches
            with the whole body when an arm saturates, and at the hips' full speed the torso
            swing's second-order effect moves the planned feet.
        swing_leg_velocity_scale: in single support, the swing leg's fraction instead (its
            HipYawPitch, shared with the stance leg, keeps ``leg_velocity_scale``): the swing
            foot is what lags a fast human, and the stance foot's plan does not move with it.
        swing_tilt_max_rad: the swing sole's target tilts at most this much from level (see
            :meth:`Controller._swing_rotation`).
        knee_reach_rad: the base-height target is capped at what the stance legs reach with
            the knees bent this much (see :meth:`Controller._reachable_base_height_m`; ``stand``
            has 0.40). A much deeper bend crouches the robot at once at the start.
        servo_stiffness_nm_per_rad: ``(legs, arms and head)`` kp of the position servos; the
            command adds the torque that holds the plan against gravity divided by it
            (:mod:`~nao_imitation_env.control.servo`). The model's values (kp 60 and 21.1).
            None: no gravity term (a kinematic robot).
        leg_stiffness_estimate: the legs' kp is estimated on line from how far the servos give
            way under load, starting at ``servo_stiffness_nm_per_rad``'s (:mod:`~nao_imitation_env.
            control.stiffness`); None keeps the configured one.
        servo_lead_s: the arm and head commands lead the plan by this much of its velocity. A
            position servo trails a ramp by ``kd / kp``: 51 ms for the model's arm and head
            servos (HULKs' identified kp and damping), so on fast arm swings the hand trails
            its plan. 0 for a robot without servo lag.
        servo_moment_length_m: the gravity term divides the load between two stance soles as
            between supports under their centres, pricing a sole's moment like a force at this
            lever arm (:mod:`~nao_imitation_env.control.servo`, eq. (2)).
        tipping_tilt_rad: measured torso tilt beyond the plan's at which the robot counts as
            tipping (imitation stops, the safety layer returns to ``stand``).
        min_foot_force_n: a foot carrying less than this has no centre of pressure.
        self_collision: keep the arms off the legs, the torso and each other in the plan
            (:func:`~nao_imitation_env.robot.collision_shapes.nao_self_collision`).
        engage_s: engagement ramp: over this long from the first human frame the HQP targets
            (hands, head and base orientation, base height, joint angles) blend from the pose
            held at :meth:`Controller.reset` to the retargeted ones, with a smoothstep weight
            (0 disables; the balance filter already smooths the CoM). Without it the arms left
            ``stand`` for the human's pose at full speed and the measured CoP reached the sole
            edge in the first second. Closed-loop episodes run it on the take's first frame
            before the take starts (``EpisodeConfig.preroll_s``).
        feasibility: the feasibility guard of single support (measured capture point, bounded
            swing, postponed lift, foot put back down; :mod:`~nao_imitation_env.control.
            feasibility`).
        reanchor: re-anchoring of a landed or reloaded foot's planned sole on where the
            encoders say it is (:mod:`~nao_imitation_env.control.reanchor`); None: the planned
            soles stay where the plan put them.
        momentum_rate_max_nm: ``(x, y, z)`` bound of the plan's centroidal angular momentum
            rate in single support, at the balance level
            (:mod:`~nao_imitation_env.hqp.momentum_rate`); None: unbounded (the default: the
            swing's speed, acceleration and turn rate are bounded by the guard instead).
    """

    control_rate_hz: float = 50.0
    balance: BalanceFilterConfig = field(default_factory=closed_loop_balance_config)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    retarget: RetargetConfig = field(default_factory=RetargetConfig)
    com_margin_m: float = 0.015
    lift_margin_m: float = 0.02
    cop_feedback_gain: float = 0.0
    cop_feedback_bound_m: float = 0.02
    knee_min_rad: float = 0.15
    knee_reach_rad: float = 0.3
    leg_velocity_scale: float = 0.7
    swing_leg_velocity_scale: float = 1.0
    swing_tilt_max_rad: float = 0.1
    servo_stiffness_nm_per_rad: tuple[float, float] | None = (60.0, 21.1)
    servo_lead_s: float = 0.05
    leg_stiffness_estimate: StiffnessEstimateConfig | None = field(
        default_factory=StiffnessEstimateConfig
    )
    servo_moment_length_m: float = 0.02
    tipping_tilt_rad: float = math.radians(25.0)
    min_foot_force_n: float = 2.0
    self_collision: bool = True
    engage_s: float = 1.0
    feasibility: FeasibilityConfig = field(default_factory=FeasibilityConfig)
    reanchor: ReanchorConfig | None = field(default_factory=ReanchorConfig)
    momentum_rate_max_nm: tuple[float, float, float] | None = None

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control_rate_hz


@dataclass(frozen=True)
class StepInfo:
    """What one :meth:`Controller.step` did, for metrics, plots and the Gymnasium observation.

    Frames: "world" is the controller's floor frame (origin on the floor midway between the soles
    at :meth:`Controller.reset`, x forward, z up); "support" is the support frame of the targets.

    Attributes:
        time_s: the tick's time (the robot state's clock), s.
        targets: the retargeter's output used this tick (None before the first human frame).
        new_frame: a new human frame arrived this tick.
        support_phase: the robot's contact phase (0 double, 1 left, 2 right).
        support_pose_world: (3,) the targets' support frame (x_m, y_m, yaw_rad).
        polygon_world: the support polygon of the contact phase (unshrunk).
        com_ref_world_m: (2,) the balance filter's CoM reference (the HQP's CoM target).
        zmp_ref_world_m: (2,) its ZMP.
        com_plan_world_m: (3,) the plan's CoM after this tick.
        cop_world_m: (2,) measured centre of pressure, or None if the feet carry no load.
        hands_target_world_m, hands_plan_world_m: (2, 3) hand targets and the plan's hands.
        hands_target_support_m: (2, 3) hand targets in the support frame.
        swing_foot_target_world_m: (3,) in single support the human's sole of the robot's
            swing foot (the swing target, or on the floor if the human stands on both feet);
            None in double support or before the first human frame.
        q_human_rad: (24,) human-mapped joint angles (JOINT_NAMES order).
        q_plan_rad: (24,) the plan's joint angles after this tick (before the safety layer).
        q_plan: (31,) the plan's full pinocchio configuration (floating base first).
        hqp: the solver's result (per-level diagnostics).
        balance: the balance filter's output.
        tipping: the measurements say the robot is tipping; imitation is suspended.
        step_ms: compute time of this tick, ms.
    """

    time_s: float
    targets: Targets | None
    new_frame: bool
    support_phase: SupportPhase
    support_pose_world: np.ndarray
    polygon_world: SupportPolygon
    com_ref_world_m: np.ndarray
    zmp_ref_world_m: np.ndarray
    com_plan_world_m: np.ndarray
    cop_world_m: np.ndarray | None
    hands_target_world_m: np.ndarray
    hands_plan_world_m: np.ndarray
    hands_target_support_m: np.ndarray
    swing_foot_target_world_m: np.ndarray | None
    q_human_rad: np.ndarray
    q_plan_rad: np.ndarray
    q_plan: np.ndarray
    hqp: SolveResult | None
    balance: BalanceOutput | None
    tipping: bool
    step_ms: float


@dataclass(frozen=True)
class _Prepared:
    """What :meth:`Controller.prepare` found for the next step: the state it was given, the
    measured torso tilt beyond the plan's (rad), the measured capture point (world, or None),
    the planned soles then and the measured CoP on them (world, or None), and its compute time
    (s). A sole moves only by a new placement (:class:`~.contact.Contact`), so the CoP holds
    while the placements are the same objects."""

    state: RobotState
    tilt_excess_rad: float
    dcm: np.ndarray | None
    soles: tuple[pin.SE3, pin.SE3]
    cop: np.ndarray | None
    seconds: float


class Controller:
    """Human frame and robot state in, safe joint command out (see the module docstring).

    Args:
        nao: the loaded robot model (MuJoCo and pinocchio).
        config: settings.

    Call :meth:`reset` with the first measured state, then :meth:`step` every control tick.
    """

    def __init__(self, nao_model: NaoModel, config: ControllerConfig | None = None) -> None:
        self.nao = nao_model
        self.config = config or ControllerConfig()
        self.dt_s = self.config.dt_s
        model = nao_model.pin_model
        self._model = model
        self._data = model.createData()
        self.stack = build_nao_stack(
            nao_model,
            position_margin_rad=self.config.safety.position_margin_rad,
            velocity_scale=self.config.safety.velocity_scale,
            leg_velocity_scale=max(
                self.config.leg_velocity_scale, self.config.swing_leg_velocity_scale
            ),
            knee_min_rad=self.config.knee_min_rad,
            self_collision=self.config.self_collision,
        )
        self.momentum_rate = None
        if self.config.momentum_rate_max_nm is not None:
            self.momentum_rate = add_momentum_rate_bound(
                self.stack, nao_model, self.config.momentum_rate_max_nm
            )
        self.solver = HierarchicalQP(model, self.stack.levels, self.dt_s)
        self._velocity_factors = {phase: self._velocity_factors_of(phase) for phase in SupportPhase}

        # JOINT_NAMES order -> the joint task's order (pinocchio's).
        tracked = one_dof_joint_names(model)
        self._to_tracked = np.array([nao.JOINT_NAMES.index(n) for n in tracked])
        self._sole_ids = [nao_model.pin_frame_id(s) for s in nao.SOLE_SITES.values()]
        self._hand_ids = [nao_model.pin_frame_id(s) for s in nao.HAND_SITES.values()]
        self.contact = Contact(self.stack, self._sole_ids, self.config.lift_margin_m)
        self._cop = FsrCop(nao_model, self.config.min_foot_force_n)
        self.capture = MeasuredCapturePoint(nao_model, self._sole_ids, self.config.feasibility)
        self.guard = SwingGuard(self.config.feasibility, self.dt_s)
        self.anchor = None
        if self.config.reanchor is not None:
            self.anchor = SupportAnchor(nao_model, self._sole_ids, self.dt_s, self.config.reanchor)
        # Hip-pitch joints, their offsets from the torso origin (torso frame) and the hip-ankle
        # distance with the knee at knee_reach_rad.
        self._hip_ids = [model.getJointId(f"{s}HipPitch") for s in "LR"]
        self._hip_offsets_m = [
            np.array([0.0, side * nao.HIP_OFFSET_Y_M, -nao.HIP_OFFSET_Z_M]) for side in (1.0, -1.0)
        ]
        a, b = nao.THIGH_LENGTH_M, nao.TIBIA_LENGTH_M
        self._leg_reach_m = math.sqrt(
            a * a + b * b + 2.0 * a * b * math.cos(self.config.knee_reach_rad)
        )
        self.safety = SafetyLayer(self.dt_s, nao_model.stand_joints_rad(), self.config.safety)
        self.servo = ServoFeedforward(
            model,
            nao_model.pin_v_idx,
            self._sole_ids,
            LEG_JOINTS,
            self.config.servo_stiffness_nm_per_rad,
            self.config.servo_lead_s,
            self.dt_s,
            self.config.servo_moment_length_m,
        )
        self.stiffness: LegStiffnessEstimate | None = None
        if self.config.servo_stiffness_nm_per_rad and self.config.leg_stiffness_estimate:
            self.stiffness = LegStiffnessEstimate(
                LEG_JOINTS,
                self.config.servo_stiffness_nm_per_rad[0],
                self.dt_s,
                self.config.leg_stiffness_estimate,
            )
        self.balance = BalanceFilter(self.config.balance)
        self.retargeter = Retargeter(config=self.config.retarget)
        self._last: StepInfo | None = None
        self._info_args: tuple | None = None  # what the last step's StepInfo is made from
        self._q: np.ndarray | None = None
        self._prepared: _Prepared | None = None

    def reset(
        self,
        state: RobotState,
        last_command_rad: np.ndarray | None = None,
        calibration: HumanCalibration | None = None,
    ) -> None:
        """Start from the measured joint angles, the soles put flat on the floor.

        The controller's world is the floor frame midway between the soles; the balance filter
        starts at the plan's CoM; the retargeter takes ``calibration``, or recalibrates on the
        next human frame if None. Give ``last_command_rad`` (24,) when the robot is already
        holding a command (the velocity limits then apply from it); otherwise the measured
        angles stand for it. The engagement ramp starts again from the pose held now.
        """
        q = self.nao.stand_q()
        q_meas = np.asarray(state.q_rad, dtype=float)
        if q_meas.shape == (nao.N_JOINTS,) and np.all(np.isfinite(q_meas)):
            q[self.nao.pin_q_idx] = np.clip(q_meas, nao.Q_MIN_RAD, nao.Q_MAX_RAD)
        left_hyp, right_hyp = (
            self.nao.pin_q_idx[nao.JOINT_NAMES.index(n)] for n in nao.HIP_YAW_PITCH_PAIR
        )
        q[right_hyp] = q[left_hyp]  # one motor: the left wins, as on NAO
        # Put the base so that the soles' midpoint is at the origin, flat (the mean sole frame).
        q[:7] = np.array([0, 0, 0, 0, 0, 0, 1.0])
        pin.framesForwardKinematics(self._model, self._data, q)
        soles = [self._data.oMf[i] for i in self._sole_ids]
        mid = pin.SE3.Interpolate(soles[0], soles[1], 0.5)
        base = mid.inverse()
        # The world is then that mid frame: origin between the soles, x along their mean heading.
        q[:7] = pin.SE3ToXYZQUAT(base)
        pin.framesForwardKinematics(self._model, self._data, q)
        self._q = q
        self.contact.reset([flat_on_floor(self._data.oMf[i]) for i in self._sole_ids])
        self.stack.velocity_limit.scale_joints(self._velocity_factors[SupportPhase.DOUBLE])
        self.stack.posture.set_target(self.nao.stand_q())
        self.solver.state.update(q)
        self.stack.base_height.set_target_from_state(self.solver.state)
        self.stack.base_orientation.set_target_from_state(self.solver.state)
        self.stack.head_orientation.set_target_from_state(self.solver.state)
        self.stack.left_hand.set_target_from_state(self.solver.state)
        self.stack.right_hand.set_target_from_state(self.solver.state)
        self.stack.com.set_target(self.solver.state.com_world_m[:2])
        self.stack.joints.set_target(q[self.nao.pin_q_idx][self._to_tracked])
        self.balance.reset(self.solver.state.com_world_m[:2].copy())
        # Where the engagement ramp starts: the targets of the pose held now.
        self._engage_from = EngagePose.from_stack(
            self.stack, q[self.nao.pin_q_idx][self._to_tracked]
        )
        self._engage_ticks = 0
        self.retargeter = Retargeter(calibration, config=self.config.retarget)
        previous = q[self.nao.pin_q_idx] if last_command_rad is None else last_command_rad
        self.safety.reset(previous, state.time_s)
        self._targets: Targets | None = None
        self._last_sample: tuple[int, float] | None = None
        self._tipping = False
        self._cop_correction = np.zeros(2)
        self.capture.reset()
        self.guard.reset()
        if self.anchor is not None:
            self.anchor.reset()
        if self.momentum_rate is not None:
            self.momentum_rate.reset()
        self.servo.reset()
        if self.stiffness is not None:
            self.stiffness.reset()  # the feedforward takes its gain before each command
        self._last, self._info_args = None, None
        self._prepared = None

    @property
    def q_plan(self) -> np.ndarray:
        """(31,) the plan's pinocchio configuration (floating base first), a copy."""
        if self._q is None:
            raise RuntimeError("Controller.reset(state) must be called first")
        return self._q.copy()

    # -- one tick --------------------------------------------------------------------------------
    def prepare(self, state: RobotState) -> None:
        """The part of the next :meth:`step` that needs only the measured ``state`` and the plan,
        not the human frame: the tipping check, the measured capture point and centre of
        pressure, and the HQP's kinematics and configuration-only rows at the plan
        (:meth:`~nao_imitation_env.hqp.HierarchicalQP.prepare`). A real-time loop calls it
        between its sensor read and the pose, so that less lies between the pose and the
        command; :meth:`step` with the same ``state`` then goes on from here (it prepares
        itself when not called first), with the same result."""
        if self._q is None:
            raise RuntimeError("Controller.reset(state) must be called before prepare()")
        if self._prepared is not None:
            raise RuntimeError("Controller.prepare: already prepared; call step() first")
        t0 = time.perf_counter()
        self._make_info()
        tilt_excess = tilt_rad(state.torso_quat_wxyz) - tilt_rad(self._torso_quat_wxyz())
        if tilt_excess > self.config.tipping_tilt_rad:
            self._tipping = True
        dcm = self.capture.update(
            state,
            (self.contact.is_stance(0), self.contact.is_stance(1)),
            self.contact.soles_world,
            self._torso_yaw_rad(),
            self.dt_s,
        )
        soles = tuple(self.contact.soles_world)
        cop = self._cop.measure(state, soles)
        self.solver.prepare(self._q)
        self._prepared = _Prepared(state, tilt_excess, dcm, soles, cop, time.perf_counter() - t0)

    def step(
        self,
        frame: HumanFrame | None,
        state: RobotState,
        residual_com_m: np.ndarray | None = None,
        preview: Sequence[Targets] | None = None,
        lift_ahead: SupportPhase | None = None,
        swing_ahead: SwingAhead | None = None,
    ) -> JointCommand:
        """One control tick: the newest human frame (or None) and the measured state in, the
        joint command out. ``residual_com_m`` (2,) is the learned CoM correction in the support
        frame (bounded by the balance filter). ``preview`` (recordings only) holds the
        retargeter's targets of the next ticks, so the balance filter can look ahead.
        ``lift_ahead`` (recordings only, :class:`~nao_imitation_env.control.weight_shift.
        LiftPreview`) is the single support the human enters shortly: the CoM moves over that
        stance foot before the lift. ``swing_ahead`` (recordings only, :meth:`~nao_imitation_env.
        control.weight_shift.LiftPreview.swing_ahead`) is the human's swing foot a little
        ahead: the swing aims there."""
        if self._prepared is None:
            self.prepare(state)
        prepared, self._prepared = self._prepared, None
        if prepared.state is not state:
            raise ValueError("Controller.step: state is not the one given to prepare()")
        t0 = time.perf_counter() - prepared.seconds
        new_frame = self._retarget(frame)
        targets = self._targets
        tilt_excess, dcm = prepared.tilt_excess_rad, prepared.dcm

        support_phase = targets.support_phase if targets is not None else SupportPhase.DOUBLE
        support_pose = support_frame_pose(support_phase, *self.contact.sole_poses())
        wanted = support_phase
        if wanted == SupportPhase.DOUBLE and swing_ahead is not None:
            wanted = swing_ahead.phase  # the human lifts within the lead: lift with the lead
        self._update_contact(wanted, dcm, state)
        polygon = SupportPolygon.from_feet(
            self.contact.phase, *self.contact.sole_poses(), frame="world"
        )
        cop = prepared.cop
        if any(a is not b for a, b in zip(prepared.soles, self.contact.soles_world, strict=True)):
            cop = self._cop.measure(state, self.contact.soles_world)  # a sole was re-planned

        balance_out = None
        hqp = None
        if targets is not None and not self._tipping:
            self._engage_ticks += 1
            balance_out = self._balance(
                targets, support_pose, polygon, cop, residual_com_m, preview, lift_ahead
            )
            self._set_hqp_targets(
                targets, support_pose, balance_out, polygon, dcm, tilt_excess, cop, swing_ahead
            )
            if self.momentum_rate is not None:
                self.momentum_rate.enabled = self.contact.phase != SupportPhase.DOUBLE
            hqp = self.solver.solve(self._q)
            self._q = hqp.q_next
        q_plan_rad = self._q[self.nao.pin_q_idx].copy()
        if hqp is None:  # no plan this tick (no human yet, or tipping): hold what is sent
            request_rad = self.safety.last_command_rad
        else:
            stance = [self.contact.is_stance(k) for k in range(2)]
            self.solver.state.update(self._q)  # the plan's kinematics, reused by _info
            if self.stiffness is not None:
                self.stiffness.measured(state.q_rad)
                self.servo.set_leg_stiffness(self.stiffness.kp_nm_per_rad)
            request_rad = self.servo.command(q_plan_rad, self.solver.state, stance)
        command = self.safety.filter(
            request_rad, state.time_s, new_reference=new_frame and not self._tipping
        )
        if self.stiffness is not None:
            # A held command has no planned load: those ticks count for nothing.
            load = self.servo.torque_nm if hqp is not None else np.zeros_like(request_rad)
            self.stiffness.sent(command.q_cmd_rad, load)
        if self.safety.overridden:
            # Held, back to stand or a rejected target: the plan follows what is commanded.
            # Otherwise it is inside the safety layer's limits already (the HQP's hard level)
            # and only the servo offsets can have been clamped.
            self._q[self.nao.pin_q_idx] = command.q_cmd_rad
        self.servo.plan_moved_to(self._q[self.nao.pin_q_idx])
        self._info_args = (
            state, targets, new_frame, support_pose, polygon, balance_out, cop, hqp, q_plan_rad,
            time.perf_counter() - t0,
        )  # fmt: skip
        return command

    @property
    def last(self) -> StepInfo | None:
        """What the last :meth:`step` did (None before the first step after a reset). It is
        made when first asked for, so that a real-time loop hands the command over first."""
        self._make_info()
        return self._last

    def _make_info(self) -> None:
        """The last step's StepInfo, from what it left (before anything of it changes)."""
        if self._info_args is not None:
            args, self._info_args = self._info_args, None
            self._last = self._info(*args)

    def guard_report(self) -> dict[str, float | int]:
        """What the feasibility guard gave up so far: ``swing_limited_s``, ``guard_events``."""
        return self.guard.report()

    # -- the pieces of a tick ----------------------------------------------------------------------
    def _velocity_factors_of(self, phase: SupportPhase) -> np.ndarray:
        """The factors on the plan's velocity limits (built with the larger of the two leg
        scales) in ``phase``: ``leg_velocity_scale`` for the legs, ``swing_leg_velocity_scale``
        for the swing leg but its HipYawPitch (one motor with the stance leg's)."""
        cfg = self.config
        built = max(cfg.leg_velocity_scale, cfg.swing_leg_velocity_scale)
        swinging = {SupportPhase.LEFT: "R", SupportPhase.RIGHT: "L"}.get(phase)
        factors = []
        for joint in self.stack.velocity_limit.joints:
            scale = built
            if joint in LEG_JOINTS:
                own = joint[0] == swinging and "Yaw" not in joint
                scale = cfg.swing_leg_velocity_scale if own else cfg.leg_velocity_scale
            factors.append(scale / built)
        return np.array(factors)

    def _update_contact(
        self, wanted: SupportPhase, dcm: np.ndarray | None, state: RobotState
    ) -> None:
        """Move the contact phase towards ``wanted`` as the feasibility guard allows: a lift
        waits for the measured capture point over the stance sole, a foot the guard puts
        down ends the single support, and a foot still in the air stays in single support
        until the guard has lowered it. A foot that lands, or that unloaded in double support
        and carries again, is re-anchored where it really is
        (:mod:`~nao_imitation_env.control.reanchor`)."""
        contact, guard = self.contact, self.guard
        before = contact.phase
        reloaded = None
        if self.anchor is not None:
            reloaded = self.anchor.observe(state, before == SupportPhase.DOUBLE)
        postponed = False
        if before == SupportPhase.DOUBLE and wanted != SupportPhase.DOUBLE:
            stance = SupportPolygon.from_feet(wanted, *contact.sole_poses(), frame="world")
            if not guard.lift_allowed(stance, dcm):
                wanted, postponed = SupportPhase.DOUBLE, True
        elif before != SupportPhase.DOUBLE:
            if guard.is_down():
                wanted = SupportPhase.DOUBLE
            elif wanted != before and guard.is_airborne():
                wanted = before
        contact.update(wanted, self.solver.state, self._q, self.balance.com_m, self.balance.dcm_m)
        if contact.phase != before:
            self.stack.velocity_limit.scale_joints(self._velocity_factors[contact.phase])
            if before == SupportPhase.DOUBLE:
                k = 1 if contact.phase == SupportPhase.LEFT else 0
                self.solver.state.update(self._q)
                guard.begin(self.solver.state.frame_placement(self._sole_ids[k]))
            else:
                guard.end()
                if self.anchor is not None:
                    self.anchor.landed(1 if before == SupportPhase.LEFT else 0)
        if reloaded is not None and contact.phase == SupportPhase.DOUBLE:
            placement = self.anchor.placement(reloaded, contact.soles_world)
            if placement is not None:
                contact.reanchor(reloaded, placement)
        limited = postponed or (contact.phase != SupportPhase.DOUBLE and guard.limited)
        guard.account(limited)

    def _retarget(self, frame: HumanFrame | None) -> bool:
        """Feed a new frame to the retargeter; True if it was new."""
        if frame is None:
            return False
        key = (frame.sample, frame.time_s)
        if key == self._last_sample:
            return False
        self._last_sample = key
        targets = self.retargeter.step(frame)
        if targets is None:
            return False
        self._targets = targets
        return bool(targets.valid)

    def _balance(
        self,
        targets: Targets,
        support_pose: np.ndarray,
        polygon: SupportPolygon,
        cop: np.ndarray | None,
        residual_com_m: np.ndarray | None,
        preview: Sequence[Targets] | None = None,
        lift_ahead: SupportPhase | None = None,
    ) -> BalanceOutput:
        rot = rot_z(float(support_pose[2]))[:2, :2]
        reference = transform_points(support_pose, targets.com_ref_support_m)
        window = None
        if preview:
            soles = self.contact.sole_poses()
            window = np.array(
                [
                    transform_points(
                        support_frame_pose(t.support_phase, *soles), t.com_ref_support_m
                    )
                    for t in preview
                ]
            )
        if cop is not None and self.last is not None and self.config.cop_feedback_gain > 0:
            error = cop - self.last.zmp_ref_world_m
            bound = self.config.cop_feedback_bound_m
            self._cop_correction = np.clip(
                self._cop_correction - self.config.cop_feedback_gain * error, -bound, bound
            )
            reference = reference + self._cop_correction
            if window is not None:
                window = window + self._cop_correction
        residual = None if residual_com_m is None else rot @ np.asarray(residual_com_m, float)
        target_polygon = None
        lifting = targets.support_phase != SupportPhase.DOUBLE
        if self.contact.phase == SupportPhase.DOUBLE and lifting:
            target_polygon = SupportPolygon.from_feet(
                targets.support_phase, *self.contact.sole_poses(), frame="world"
            )
        elif targets.com_target_phase is not None:
            target_polygon = SupportPolygon.from_feet(
                targets.com_target_phase, *self.contact.sole_poses(), frame="world"
            )
        elif self.contact.phase == SupportPhase.DOUBLE and lift_ahead is not None:
            # The human lifts soon (a recording's future): shift the weight now.
            target_polygon = SupportPolygon.from_feet(
                lift_ahead, *self.contact.sole_poses(), frame="world"
            )
        return self.balance.step(
            reference,
            polygon,
            self.dt_s,
            residual_m=residual,
            target_polygon=target_polygon,
            preview_m=window,
        )

    def _set_hqp_targets(
        self,
        targets: Targets,
        support_pose: np.ndarray,
        balance_out: BalanceOutput,
        polygon: SupportPolygon,
        dcm: np.ndarray | None,
        tilt_excess_rad: float,
        cop: np.ndarray | None = None,
        swing_ahead: SwingAhead | None = None,
    ) -> None:
        stack = self.stack
        yaw = float(support_pose[2])
        rz = rot_z(yaw)
        origin = np.array([support_pose[0], support_pose[1], 0.0])
        stack.com.set_target(balance_out.com_next_m)
        stack.com_polygon.set_vertices(polygon.shrink(self.config.com_margin_m).vertices_m)
        hands_world = targets.hands_support_m @ rz.T + origin
        # The target is the torso origin's height when upright; the legs only set the hip
        # centre's, HIP_OFFSET_Z_M below it, so a pitched or rolled torso lowers the origin.
        base_rotation = rz @ targets.base_rotation_support
        tilt_cos = float(base_rotation[2, 2])
        base_z = targets.base_height_m - nao.HIP_OFFSET_Z_M * (1.0 - tilt_cos)
        base_z = self._reachable_base_height_m(
            base_z, balance_out.com_next_m, rz[:2, 1], base_rotation
        )
        pose = EngagePose(
            hands_world_m=hands_world,
            base_z_m=base_z,
            base_rotation=base_rotation,
            head_rotation=rz @ targets.head_rotation_support,
            q_tracked_rad=targets.q_human_rad[self._to_tracked],
        )
        alpha = engagement_weight(self._engage_ticks, self.dt_s, self.config.engage_s)
        if alpha < 1.0:
            pose = self._engage_from.blend_toward(pose, alpha)
        stack.left_hand.set_target_position(pose.hands_world_m[0])
        stack.right_hand.set_target_position(pose.hands_world_m[1])
        stack.base_height.set_target_position(np.array([0.0, 0.0, pose.base_z_m]))
        stack.base_orientation.set_target_rotation(pose.base_rotation)
        stack.tilt_box.set_target_rotation(pose.base_rotation)
        stack.head_orientation.set_target_rotation(pose.head_rotation)
        stack.joints.set_target(pose.q_tracked_rad)
        if self.contact.phase != SupportPhase.DOUBLE:
            self._set_swing_target(
                targets, rz, origin, polygon, dcm, tilt_excess_rad, cop, swing_ahead
            )

    def _set_swing_target(
        self,
        targets: Targets,
        rz: np.ndarray,
        origin: np.ndarray,
        polygon: SupportPolygon,
        dcm: np.ndarray | None,
        tilt_excess_rad: float,
        cop: np.ndarray | None,
        swing_ahead: SwingAhead | None,
    ) -> None:
        """The swing sole's target: the human's (led to ``swing_ahead`` when given), as far and
        as fast as the feasibility guard allows (flat towards its pre-lift place when the guard
        lowers it or the human is back on both feet)."""
        stack, guard = self.stack, self.guard
        k = 1 if self.contact.phase == SupportPhase.LEFT else 0
        human = None
        now_s = None
        if targets.support_phase == self.contact.phase:
            now_s = targets.swing_foot_position_support_m
            rotation_s = targets.swing_foot_rotation_support
        if swing_ahead is not None and swing_ahead.phase == self.contact.phase:
            # Aimed ahead; before the human's lift (now_s None) the human's foot is down.
            ahead = support_frame_pose(swing_ahead.phase, *self.contact.sole_poses())
            rz = rot_z(float(ahead[2]))
            origin = np.array([ahead[0], ahead[1], 0.0])
            now_s = led_swing_position(
                np.zeros(3) if now_s is None else now_s,
                swing_ahead.position_support_m,
                guard.config.lead_floor_m,
            )
            rotation_s = swing_ahead.rotation_support
        if now_s is not None:
            human = rz @ now_s + origin
            hip = self.solver.state.data.oMi[self._hip_ids[k]].translation
            human = guard.reachable(human, hip)
        else:
            guard.lowered = False
        margin = None if dcm is None else float(polygon.signed_distance(dcm))
        cop_margin = None if cop is None else float(polygon.signed_distance(cop))
        sideways = float(np.linalg.norm(self.capture.swing_velocity_m_s))
        position = guard.target(human, margin, tilt_excess_rad, cop_margin, sideways)
        human_rotation = None
        if human is not None:
            human_rotation = self._swing_rotation(rz @ rotation_s)
        rotation = guard.orientation(human_rotation)
        swing = stack.left_foot_swing if k == 0 else stack.right_foot_swing
        swing.set_target(pin.SE3(rotation, position))

    def _swing_rotation(self, rotation: np.ndarray) -> np.ndarray:
        """The swing sole's target rotation tilted back towards level so that its tilt (angle
        of the sole's z axis from the vertical) is at most ``swing_tilt_max_rad``, about the
        horizontal axis ``e_z x z_sole``. A human foot pitched toe-down in a kick's backswing
        put NAO's longer toe into the floor; the scuff threw the robot over the stance sole's
        outer edge. The position target is the human's, unchanged."""
        z_sole = rotation[:, 2]
        tilt = math.acos(max(-1.0, min(1.0, float(z_sole[2]))))
        excess = tilt - self.config.swing_tilt_max_rad
        if excess <= 0.0:
            return rotation
        axis = np.array([-z_sole[1], z_sole[0], 0.0])  # e_z x z_sole
        axis /= np.linalg.norm(axis)
        return pin.exp3(-excess * axis) @ rotation

    def _reachable_base_height_m(
        self,
        base_z_m: float,
        com_world_m: np.ndarray,
        support_y_axis: np.ndarray,
        base_rotation: np.ndarray,
    ) -> float:
        """``base_z_m`` capped at the torso height the stance legs reach over the CoM target.

        Hip ``k`` is placed at ``h_k = c + y_s ((p_k - g) . y_s)``: ``c`` the CoM target,
        ``y_s`` = ``support_y_axis``, ``p_k`` and ``g`` the plan's hip-pitch joint and CoM (only
        the sideways offset is taken from the plan: the hips stand further out than the CoM
        when it shifts over one foot, by about a quarter; the forward one follows the torso's
        pitch, and taking it fed a backward lean that lowered the cap further). With ``d_k``
        the horizontal distance of ``h_k`` from stance ankle ``k``, ``L`` the hip-ankle distance
        with the knee bent ``knee_reach_rad`` and ``o_k`` hip ``k``'s offset from the torso
        origin turned by the target torso rotation ``base_rotation`` (3, 3), the torso origin is
        at most ``FOOT_HEIGHT_M + min_k (sqrt(L^2 - d_k^2) - o_k,z)`` high (a rolled torso
        lowers one hip: without ``o_k`` that leg's knee was pressed to ``knee_min_rad`` and the
        other leg's hip chattered between its velocity limits on test_mocap). Above that the
        target is out of reach: the knees stop at ``knee_min_rad`` and the linearised height
        task, at its maximum, swung the hips, the torso and the head between their velocity
        limits every tick (kick, single-leg stance, weight shifts).
        """
        state = self.solver.state  # kinematics of self._q (updated at the end of each tick)
        com_plan = state.com_world_m[:2]
        reach2 = self._leg_reach_m**2
        highest = math.inf
        for k, sole in enumerate(self.contact.soles_world):
            if not self.contact.is_stance(k):
                continue
            sideways = float(
                (state.data.oMi[self._hip_ids[k]].translation[:2] - com_plan) @ support_y_axis
            )
            hip = com_world_m + sideways * support_y_axis
            d2 = float(np.sum((hip - sole.translation[:2]) ** 2))
            offset_z = float(base_rotation[2] @ self._hip_offsets_m[k])
            highest = min(highest, math.sqrt(max(reach2 - d2, 0.0)) - offset_z)
        return min(base_z_m, nao.FOOT_HEIGHT_M + highest)

    def _torso_yaw_rad(self) -> float:
        x, y, z, w = self._q[3:7]
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

    def _torso_quat_wxyz(self) -> np.ndarray:
        x, y, z, w = self._q[3:7]
        return np.array([w, x, y, z])

    def _info(
        self,
        state: RobotState,
        targets: Targets | None,
        new_frame: bool,
        support_pose: np.ndarray,
        polygon: SupportPolygon,
        balance_out: BalanceOutput | None,
        cop: np.ndarray | None,
        hqp: SolveResult | None,
        q_plan_rad: np.ndarray,
        step_s: float,
    ) -> StepInfo:
        st = self.solver.state
        st.update(self._q)
        hands_plan = np.array([st.frame_placement(i).translation for i in self._hand_ids])
        com_plan = st.com_world_m.copy()
        if targets is not None:
            rz = rot_z(float(support_pose[2]))
            origin = np.array([support_pose[0], support_pose[1], 0.0])
            hands_target = targets.hands_support_m @ rz.T + origin
            hands_support = targets.hands_support_m.copy()
            q_human = targets.q_human_rad.copy()
            swing = None
            if self.contact.phase != SupportPhase.DOUBLE:
                # The human's sole of the robot's swing foot: its swing target, or its place on
                # the floor once the human stands on both feet (the robot's may still be up).
                k = 1 if self.contact.phase == SupportPhase.LEFT else 0
                swing = rz @ targets.robot_soles_support_m[k] + origin
        else:
            hands_target = hands_plan.copy()
            hands_support = np.full((2, 3), np.nan)
            q_human = q_plan_rad.copy()
            swing = None
        com_ref = balance_out.com_m if balance_out is not None else com_plan[:2].copy()
        zmp_ref = balance_out.zmp_m if balance_out is not None else com_plan[:2].copy()
        return StepInfo(
            time_s=float(state.time_s),
            targets=targets,
            new_frame=new_frame,
            support_phase=self.contact.phase,
            support_pose_world=support_pose,
            polygon_world=polygon,
            com_ref_world_m=com_ref,
            zmp_ref_world_m=zmp_ref,
            com_plan_world_m=com_plan,
            cop_world_m=cop,
            hands_target_world_m=hands_target,
            hands_plan_world_m=hands_plan,
            hands_target_support_m=hands_support,
            swing_foot_target_world_m=swing,
            q_human_rad=q_human,
            q_plan_rad=q_plan_rad,
            q_plan=self._q.copy(),
            hqp=hqp,
            balance=balance_out,
            tipping=self._tipping,
            step_ms=step_s * 1e3,
        )
