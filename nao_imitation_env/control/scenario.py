"""Ready-made imitation stacks and scripted targets, to exercise the hierarchy end to end.

Used by the tests and ``benchmarks/bench_hqp.py``, and a worked example of how a controller
feeds the stack: every tick it sets the support phase, the support polygon and the targets,
then calls :meth:`HierarchicalQP.solve`.

Two robots: NAO V5 (``models/nao_v5.xml`` through :class:`nao_imitation_env.robot.NaoModel`)
and pinocchio's sample humanoid (``buildSampleModelHumanoid``, free-flyer, 28 joints), so the
solver is checked on a model it was not written for.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from nao_imitation_env.control.nao_stack import build_nao_stack
from nao_imitation_env.hqp.imitation_stack import (
    ImitationStack,
    SupportPhase,
    build_imitation_stack,
)
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot import constants as nao


@dataclass
class StackSetup:
    """A robot with its imitation stack and a standing configuration.

    Attributes:
        model: pinocchio model.
        stack: the six-level imitation stack.
        q0: (nq,) standing configuration, soles on z = 0.
        sole_x_m, sole_y_m: sole rectangle in the sole frame (the left foot; y is mirrored for
            the right), m.
        size_m: base height above the soles, m (scales the scripted motion).
        sole_rotation: (3, 3) rotation from a z-up sole frame to the foot task frame (identity
            when the task frame is already z-up, as NAO's soles are).
    """

    model: pin.Model
    stack: ImitationStack
    q0: np.ndarray
    sole_x_m: tuple[float, float]
    sole_y_m: tuple[float, float]
    size_m: float
    sole_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def sole_corners_world(self, placement: pin.SE3, side: str) -> np.ndarray:
        """(4, 2) world xy corners of a sole at ``placement``; ``side`` 'left' or 'right'."""
        ys = self.sole_y_m if side == "left" else (-self.sole_y_m[1], -self.sole_y_m[0])
        corners = np.array([[x, y, 0.0] for x in self.sole_x_m for y in ys])
        rotation = placement.rotation @ self.sole_rotation
        return (corners @ rotation.T + placement.translation)[:, :2]


def nao_setup(position_margin_rad: float = 0.02) -> StackSetup:
    """NAO V5 in its ``stand`` keyframe, with its velocity limits and the HipYawPitch coupling."""
    robot = NaoModel.load()
    stack = build_nao_stack(
        robot, tracked_joints=nao.JOINT_NAMES, position_margin_rad=position_margin_rad
    )
    q0 = robot.stand_q()
    return StackSetup(robot.pin_model, stack, q0, nao.SOLE_X_M, nao.SOLE_Y_LEFT_M, float(q0[2]))


def sample_humanoid_setup(position_margin_rad: float = 0.02) -> StackSetup:
    """pinocchio's sample humanoid, knees and elbows bent, soles flat on z = 0.

    Its hip "shoulder3" (z) joints are coupled like NAO's HipYawPitch pair; its velocity limits
    are scaled to a fifth.
    """
    model = pin.buildSampleModelHumanoid()
    q0 = pin.neutral(model)
    for side in ("lleg", "rleg"):  # hip, knee, ankle pitch sum to zero: the sole stays flat
        for joint, angle in (("shoulder2", -0.4), ("elbow", 0.8), ("wrist2", -0.4)):
            q0[model.joints[model.getJointId(f"{side}_{joint}_joint")].idx_q] = angle
    for side in ("larm", "rarm"):
        for joint, angle in (("shoulder2", 0.5), ("elbow", -0.9)):
            q0[model.joints[model.getJointId(f"{side}_{joint}_joint")].idx_q] = angle
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    sole = data.oMf[model.getFrameId("lleg_effector_body")]
    q0[2] -= sole.translation[2]
    stack = build_imitation_stack(
        model,
        left_foot="lleg_effector_body",
        right_foot="rleg_effector_body",
        left_hand="larm_effector_body",
        right_hand="rarm_effector_body",
        head="head2_body",
        base="root_joint",
        leg_joints=[n for n in model.names if "leg_" in n],
        coupled_joints=("lleg_shoulder3_joint", "rleg_shoulder3_joint"),
        position_margin_rad=position_margin_rad,
        # Its 10 rad/s limits move 1 m links at 10 m/s: far beyond what one 20 ms linearisation
        # step models well. A fifth keeps it in the range of NAO (0.2 m links at 4 to 8 rad/s).
        velocity_scale=0.2,
    )
    # The effector frame's x axis points along the shank: turn the sole rectangle z-up.
    return StackSetup(model, stack, q0, (-0.15, 0.2), (-0.1, 0.1), float(q0[2]), sole.rotation.T)


class ScriptedMotion:
    """Smooth, reachable targets around the standing pose, with optional stepping in place.

    The motion starts exactly at the standing pose (every target equals the current value at
    t = 0, and the CoM reference blends from the standing CoM over the first ``ramp_s``). Every
    ``period_s`` the schedule is: CoM to the left foot (double support), left support
    with the right foot lifted by ``lift`` and put back, CoM to the right foot, right support
    with the left foot lifted, CoM back to the centre. Throughout, the hands draw loops, the
    head turns, the base bobs down and the joint targets sway. With ``stepping=False`` the robot
    stays in double support and the CoM sways gently between the feet.

    Args:
        setup: the robot and stack.
        stepping: include the single-support phases.
        polygon_margin_m: inward shrink of the support polygon.
    """

    def __init__(
        self, setup: StackSetup, stepping: bool = True, polygon_margin_m: float = 0.005
    ) -> None:
        self.setup = setup
        self.stepping = stepping
        self.margin = polygon_margin_m
        self.period_s = 10.0
        state = KinematicState(setup.model)
        state.update(setup.q0)
        st = setup.stack
        self.feet = {
            "left": state.frame_placement(st.left_foot_fixed.frame_id).copy(),
            "right": state.frame_placement(st.right_foot_fixed.frame_id).copy(),
        }
        self.hands0 = {
            "left": state.frame_placement(st.left_hand.frame_id).translation.copy(),
            "right": state.frame_placement(st.right_hand.frame_id).translation.copy(),
        }
        self.head0 = state.frame_placement(st.head_orientation.frame_id).rotation.copy()
        self.base0 = state.frame_placement(st.base_height.frame_id).copy()
        self.q_joints0 = setup.q0[st.joints.idx_q].copy()
        self.centre = {
            side: setup.sole_corners_world(self.feet[side], side).mean(axis=0)
            for side in ("left", "right")
        }
        self.com_mid = 0.5 * (self.centre["left"] + self.centre["right"])
        self.com0 = state.com_world_m[:2].copy()
        self.ramp_s = 1.0
        self.shift = 0.6  # CoM goes 60 % of the way to the stance sole centre
        self.joint_sway_rad = 0.1
        st.left_foot_fixed.set_target(self.feet["left"])
        st.right_foot_fixed.set_target(self.feet["right"])
        st.base_orientation.set_target_rotation(self.base0.rotation)
        # Stepping leaves the torso orientation free: on one foot, an upright torso with the CoM
        # over the stance foot and a posed swing foot leave NAO's legs (coupled HipYawPitch) no
        # freedom, and the arms would have to carry the CoM away from their targets.
        st.base_orientation.weight = 0.0 if stepping else 1.0
        st.tilt_box_in_single_support = not stepping
        st.posture.set_target(setup.q0)

    def phase(self, t_s: float) -> tuple[SupportPhase, np.ndarray, float]:
        """Support phase, CoM xy reference and swing progress in [0, 1] at time ``t_s``."""
        phase, com_ref, swing = self._schedule(t_s)
        if t_s < self.ramp_s:
            blend = 0.5 - 0.5 * np.cos(np.pi * t_s / self.ramp_s)
            com_ref = self.com0 + blend * (com_ref - self.com0)
        return phase, com_ref, swing

    def _schedule(self, t_s: float) -> tuple[SupportPhase, np.ndarray, float]:
        if not self.stepping:
            sway = 0.3 * np.sin(2 * np.pi * t_s / 4.0)
            return "double", self.com_mid + sway * (self.centre["left"] - self.com_mid), 0.0
        tau = (t_s % self.period_s) / self.period_s * 5.0  # five 2 s segments
        seg, s = int(tau), tau - int(tau)
        blend = 0.5 - 0.5 * np.cos(np.pi * s)
        # Over the stance foot, but only as far as needed (60 % of the way to the sole centre, well
        # inside the sole): a full shift would take the hips to their roll limits.
        mid = self.com_mid
        left = mid + self.shift * (self.centre["left"] - mid)
        right = mid + self.shift * (self.centre["right"] - mid)
        if seg == 0:
            return "double", mid + blend * (left - mid), 0.0
        if seg == 1:
            return "left", left, s
        if seg == 2:
            return "double", left + blend * (right - left), 0.0
        if seg == 3:
            return "right", right, s
        return "double", right + blend * (mid - right), 0.0

    def apply(self, t_s: float) -> SupportPhase:
        """Set every target of the stack for time ``t_s``; returns the support phase."""
        st, size = self.setup.stack, self.setup.size_m
        phase, com_ref, swing = self.phase(t_s)
        st.set_support(phase)
        supporting = [s for s in ("left", "right") if phase in ("double", s)]
        corners = np.vstack([self.setup.sole_corners_world(self.feet[s], s) for s in supporting])
        st.com_polygon.set_vertices(corners, margin_m=self.margin)
        st.com.set_target(com_ref)
        lift = np.array([0.0, 0.0, 0.1 * size * np.sin(np.pi * swing) ** 2])  # lands at rest
        for side, task in (("left", st.left_foot_swing), ("right", st.right_foot_swing)):
            task.set_target(pin.SE3(self.feet[side].rotation, self.feet[side].translation + lift))
        w = 2 * np.pi * t_s
        # The base only goes down (crouching): up would straighten the knees into singularity.
        base = self.base0.translation - [0.0, 0.0, 0.02 * size * (1.0 - np.cos(w / 3.0))]
        st.base_height.set_target_position(base)
        # Hands loop forward-up and out (arms hang nearly straight at the start: every target
        # is nearer the shoulder, so it stays reachable).
        r = 0.08 * size
        rise = r * (1.0 - np.cos(w / 2.0))
        for side, sign, task in (("left", 1.0, st.left_hand), ("right", -1.0, st.right_hand)):
            loop = np.array([rise, sign * 0.5 * r * np.sin(w / 2.0), rise])
            # The body follows the CoM: so do the hands (as a human's hands move with the body).
            body = np.append(com_ref - self.com0, 0.0)
            task.set_target_position(self.hands0[side] + body + loop)
        yaw = 0.4 * np.sin(w / 2.5)
        st.head_orientation.set_target_rotation(pin.rpy.rpyToMatrix(0.0, 0.0, yaw) @ self.head0)
        phases = np.arange(len(self.q_joints0))
        sway = np.sin(w / 3.0 + phases) - np.sin(phases)
        st.joints.set_target(self.q_joints0 + self.joint_sway_rad * sway)
        return phase
