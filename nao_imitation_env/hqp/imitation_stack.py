"""The task hierarchy of DESIGN.md for a humanoid with two feet, two hands and a head.

Levels, highest first (names in quotes are the level names in diagnostics):

0. "hard": joint position limits with a margin, joint velocity limits, the optional joint
   coupling (NAO's LHipYawPitch = RHipYawPitch), the support feet fixed in 6-D.
1. "balance": CoM xy inside the (shrunk) support polygon (inequality) and at the balance
   reference (equality); the optional self-collision constraint (inequality,
   :mod:`~nao_imitation_env.hqp.self_collision`): level 0 takes only boxes and equalities;
   in single support the torso's tilt within ``tilt_max_rad`` of its target (inequality,
   :mod:`~nao_imitation_env.hqp.tilt_box`).
2. "feet_base": the swing foot pose (single support); base height.
3. "hands_head": hand positions and head orientation.
4. "joints": base orientation and joint tracking (legs weighted less).
5. "regularisation": posture and damping.

The base orientation sits with the joints, below the hands, not beside the base height as
DESIGN.md suggests: in double support the legs keep 3 degrees of freedom once the feet and the
CoM are fixed, one fewer than height plus orientation. At level 2 the unreachable remainder of
the orientation would pull the arms in (moving them shifts the CoM, which frees the legs), and
the hands, one level lower, would lose their reach.

Every task exists in every support phase, so the solver's dimensions never change;
:meth:`ImitationStack.set_support` switches feet between "fixed" (level 0) and "swing"
(level 2) by their weights (a zero-weight row neither constrains nor freezes anything).

In single support the torso's orientation is bounded at level 1: with the orientation only at
level 4, below the hands, a swinging leg's CoM shift is compensated by tipping the torso, which
no single foot balances. A box, not an equality: an upright torso pinned with the CoM over the
stance foot leaves the arms to carry the CoM, away from their targets.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.com_polygon import ComPolygonConstraint
from nao_imitation_env.hqp.com_task import ComTask
from nao_imitation_env.hqp.damping_task import DampingTask
from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.fixed_frame import FixedFrameConstraint
from nao_imitation_env.hqp.frame_task import FrameTask
from nao_imitation_env.hqp.joint_coupling import JointCoupling
from nao_imitation_env.hqp.joint_limits import JointPositionLimit, JointVelocityLimit
from nao_imitation_env.hqp.joint_task import JointTask
from nao_imitation_env.hqp.joints import one_dof_joint_names
from nao_imitation_env.hqp.level import Level
from nao_imitation_env.hqp.posture_task import PostureTask
from nao_imitation_env.hqp.task import Constraint
from nao_imitation_env.hqp.tilt_box import TiltBoxConstraint

SupportPhase = Literal["double", "left", "right"]


@dataclass
class ImitationStack:
    """The tasks of the imitation hierarchy (set their targets each tick) and its levels."""

    levels: list[Level]
    position_limit: JointPositionLimit
    velocity_limit: JointVelocityLimit
    coupling: JointCoupling | None
    left_foot_fixed: FixedFrameConstraint
    right_foot_fixed: FixedFrameConstraint
    com_polygon: ComPolygonConstraint
    com: ComTask
    left_foot_swing: FrameTask
    right_foot_swing: FrameTask
    base_height: FrameTask
    base_orientation: FrameTask
    tilt_box: TiltBoxConstraint
    left_hand: FrameTask
    right_hand: FrameTask
    head_orientation: FrameTask
    joints: JointTask
    posture: PostureTask
    damping: DampingTask
    support: SupportPhase = "double"
    swing_weight: float = 1.0
    tilt_box_in_single_support: bool = True
    self_collision: Constraint | None = None

    def set_support(self, phase: SupportPhase) -> None:
        """Fix the stance foot (or both) at level 0 and free the swing foot to level 2.

        Set the fixed feet's targets (:meth:`FixedFrameConstraint.set_target` or
        ``set_target_from_state``) when a foot becomes a stance foot.
        """
        if phase not in ("double", "left", "right"):
            raise HqpError(f"support phase must be 'double', 'left' or 'right', got {phase!r}")
        left_fixed = phase in ("double", "left")
        right_fixed = phase in ("double", "right")
        self.left_foot_fixed.weight = 1.0 if left_fixed else 0.0
        self.right_foot_fixed.weight = 1.0 if right_fixed else 0.0
        self.left_foot_swing.weight = 0.0 if left_fixed else self.swing_weight
        self.right_foot_swing.weight = 0.0 if right_fixed else self.swing_weight
        self.tilt_box.enabled = phase != "double" and self.tilt_box_in_single_support
        self.support = phase


def build_imitation_stack(
    model: pin.Model,
    *,
    left_foot: str,
    right_foot: str,
    left_hand: str,
    right_hand: str,
    head: str,
    base: str,
    leg_joints: Sequence[str],
    coupled_joints: tuple[str, str] | None = None,
    tracked_joints: Sequence[str] | None = None,
    position_margin_rad: float = 0.02,
    velocity_scale: float = 1.0,
    velocity_limits_rad_s: Mapping[str, float] | None = None,
    leg_joint_weight: float = 0.3,
    posture_weight: float = 0.1,
    damping_weight: float = 1e-2,
    max_polygon_edges: int = 8,
    joint_tracking_gain: float = 0.3,
    balance_damping: float = 1e-2,
    feet_base_damping: float = 1e-2,
    limb_damping: float = 5e-2,
    self_collision: Constraint | None = None,
    tilt_max_rad: float = 0.1,
    yaw_max_rad: float = 0.05,
    tilt_rate_max_rad_s: float = 1.0,
) -> ImitationStack:
    """Assemble the six levels of DESIGN.md on ``model`` (frame and joint names given).

    Args:
        left_foot, right_foot: sole frames (fixed in support, posed in swing).
        left_hand, right_hand: hand frames (position tracked).
        head: head frame (orientation tracked); base: floating-base frame (height, orientation).
        leg_joints: joints weighted by ``leg_joint_weight`` in joint tracking (arms, head: 1).
        coupled_joints: ``(a, b)`` held equal at level 0, e.g. the two HipYawPitch joints.
        tracked_joints: joints of the joint-tracking task; default every 1-DoF joint.
        position_margin_rad: kept from each position limit.
        velocity_scale: fraction of the velocity limits used.
        velocity_limits_rad_s: joint name -> velocity limit; default the model's own
            (``model.velocityLimit``; MJCF files usually carry none).
        joint_tracking_gain: gain of the joint-tracking task. 1 is the literal
            ``min ||q + v dt - q_human||`` (reach ``q_des`` in one step); human-mapped angles
            never agree exactly with the hand and CoM targets above them, and with gain 1 a
            0.13 rad disagreement asks a NAO knee for its full 6.4 rad/s every tick, whose
            second-order effect moves the stance foot. 0.3 (time constant ~3 ticks) keeps the
            stance foot within 1 mm in the stepping scenario.
        balance_damping, feet_base_damping, limb_damping: damped-least-squares ``lambda`` of
            the balance (and regularisation) level, the feet/base level, and the hands/head and
            joint levels. The limb value is larger because a hand position barely depends on
            the wrist yaw (about 1 cm/rad on NAO): undamped, small conflicts there ask for the
            wrist's full speed; the CoM moves only about 0.1 m per rad of any joint, so its
            damping must stay small to track well.
        self_collision: an inequality (e.g. a
            :class:`~nao_imitation_env.hqp.self_collision.SelfCollisionConstraint`) added to the
            balance level next to the CoM polygon.
        tilt_max_rad: in single support the torso tilts at most this much about the world's
            horizontal axes from its target orientation (level 1), at most ``yaw_max_rad``
            about the vertical, and turns at most ``tilt_rate_max_rad_s`` fast.
    """
    pos_limit = JointPositionLimit(model, margin_rad=position_margin_rad)
    if velocity_limits_rad_s is None:
        vel_limit = JointVelocityLimit(model, scale=velocity_scale)
    else:
        vel_limit = JointVelocityLimit(
            model,
            joints=list(velocity_limits_rad_s),
            v_max=np.array(list(velocity_limits_rad_s.values()), dtype=float),
            scale=velocity_scale,
        )
    coupling = None if coupled_joints is None else JointCoupling(model, *coupled_joints)
    left_fixed = FixedFrameConstraint(model, left_foot, name="left_foot_fixed")
    right_fixed = FixedFrameConstraint(model, right_foot, name="right_foot_fixed")
    hard_tasks = [left_fixed, right_fixed] + ([coupling] if coupling is not None else [])

    polygon = ComPolygonConstraint(max_halfspaces=max_polygon_edges)
    com = ComTask("xy", name="com_xy")
    left_swing = FrameTask(model, left_foot, "pose", weight=0.0, name="left_foot_swing")
    right_swing = FrameTask(model, right_foot, "pose", weight=0.0, name="right_foot_swing")
    base_height = FrameTask(model, base, "position", weight=[0.0, 0.0, 1.0], name="base_height")
    base_orient = FrameTask(model, base, "orientation", name="base_orientation")
    tilt_box = TiltBoxConstraint(model, base, tilt_max_rad, yaw_max_rad, tilt_rate_max_rad_s)
    l_hand = FrameTask(model, left_hand, "position", name="left_hand")
    r_hand = FrameTask(model, right_hand, "position", name="right_hand")
    head_orient = FrameTask(model, head, "orientation", name="head_orientation")

    tracked = list(one_dof_joint_names(model) if tracked_joints is None else tracked_joints)
    legs = set(leg_joints)
    unknown = legs - set(one_dof_joint_names(model))
    if unknown:
        raise HqpError(f"leg joints not in the model: {sorted(unknown)}")
    joint_weights = np.array([leg_joint_weight if j in legs else 1.0 for j in tracked])
    joints = JointTask(
        model, tracked, weight=joint_weights, gain=joint_tracking_gain, name="joint_tracking"
    )
    posture = PostureTask(model, weight=posture_weight, gain=0.1)
    damping = DampingTask(model, weight=damping_weight)

    levels = [
        Level("hard", tasks=hard_tasks, constraints=[pos_limit, vel_limit]),
        Level(
            "balance",
            tasks=[com],
            constraints=[polygon, tilt_box]
            + ([self_collision] if self_collision is not None else []),
            damping=balance_damping,
        ),
        Level(
            "feet_base",
            tasks=[left_swing, right_swing, base_height],
            damping=feet_base_damping,
        ),
        Level("hands_head", tasks=[l_hand, r_hand, head_orient], damping=limb_damping),
        Level("joints", tasks=[base_orient, joints], damping=limb_damping),
        Level("regularisation", tasks=[posture, damping], damping=balance_damping),
    ]
    return ImitationStack(
        levels=levels,
        position_limit=pos_limit,
        velocity_limit=vel_limit,
        coupling=coupling,
        left_foot_fixed=left_fixed,
        right_foot_fixed=right_fixed,
        com_polygon=polygon,
        com=com,
        left_foot_swing=left_swing,
        right_foot_swing=right_swing,
        base_height=base_height,
        base_orientation=base_orient,
        tilt_box=tilt_box,
        left_hand=l_hand,
        right_hand=r_hand,
        head_orientation=head_orient,
        joints=joints,
        posture=posture,
        damping=damping,
        self_collision=self_collision,
    )
