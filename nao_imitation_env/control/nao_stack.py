"""The imitation stack of DESIGN.md built on NAO V5 (frame and joint names from the robot).

One place for the NAO-specific arguments of
:func:`~nao_imitation_env.hqp.build_imitation_stack`, shared by the controller and
:func:`nao_imitation_env.control.scenario.nao_setup`.
"""

from __future__ import annotations

from collections.abc import Sequence

from nao_imitation_env.hqp import ImitationStack, build_imitation_stack
from nao_imitation_env.hqp.momentum_rate import MomentumRateBound
from nao_imitation_env.robot import constants as nao
from nao_imitation_env.robot.collision_shapes import nao_self_collision
from nao_imitation_env.robot.model import NaoModel

#: NAO's leg joints (hips, knees, ankles), JOINT_NAMES order.
LEG_JOINTS = tuple(n for n in nao.JOINT_NAMES if "Hip" in n or "Knee" in n or "Ankle" in n)


def build_nao_stack(
    nao_model: NaoModel,
    *,
    tracked_joints: Sequence[str] | None = None,
    position_margin_rad: float = 0.02,
    velocity_scale: float = 1.0,
    leg_velocity_scale: float = 1.0,
    knee_min_rad: float | None = None,
    self_collision: bool = False,
) -> ImitationStack:
    """The six-level imitation stack on ``nao_model``'s pinocchio model.

    Soles, hands, ``Head`` and ``torso`` frames; the HipYawPitch pair coupled; velocity limits
    ``V_MAX_RAD_S`` with the leg joints' scaled by ``leg_velocity_scale`` (on top of the
    stack-wide ``velocity_scale``).

    Args:
        tracked_joints: joints of the joint-tracking task; default every 1-DoF joint in
            pinocchio's order.
        position_margin_rad: kept from each position limit.
        velocity_scale: fraction of every velocity limit used.
        leg_velocity_scale: further fraction for the leg joints.
        knee_min_rad: if given, both knees' lower position limit is raised to at least this.
        self_collision: add NAO's self-collision constraint
            (:func:`~nao_imitation_env.robot.collision_shapes.nao_self_collision`).
    """
    stack = build_imitation_stack(
        nao_model.pin_model,
        left_foot=nao.SOLE_SITES["left"],
        right_foot=nao.SOLE_SITES["right"],
        left_hand=nao.HAND_SITES["left"],
        right_hand=nao.HAND_SITES["right"],
        head="Head",
        base="torso",
        leg_joints=LEG_JOINTS,
        coupled_joints=nao.HIP_YAW_PITCH_PAIR,
        tracked_joints=tracked_joints,
        velocity_limits_rad_s={
            name: v * (leg_velocity_scale if name in LEG_JOINTS else 1.0)
            for name, v in zip(nao.JOINT_NAMES, nao.V_MAX_RAD_S, strict=True)
        },
        velocity_scale=velocity_scale,
        position_margin_rad=position_margin_rad,
        self_collision=nao_self_collision(nao_model) if self_collision else None,
    )
    if knee_min_rad is not None:
        limit = stack.position_limit
        for knee in ("LKneePitch", "RKneePitch"):
            i = limit.joints.index(knee)
            limit.q_min[i] = max(limit.q_min[i], knee_min_rad)
    return stack


def add_momentum_rate_bound(
    stack: ImitationStack, nao_model: NaoModel, rate_max_nm: Sequence[float]
) -> MomentumRateBound:
    """Add a :class:`~nao_imitation_env.hqp.momentum_rate.MomentumRateBound` (disabled; the
    caller enables it in single support) to ``stack``'s balance level, beside the CoM polygon
    and the torso box, and return it. Call it before the solver is built on the levels."""
    bound = MomentumRateBound(nao_model.pin_model, tuple(rate_max_nm))
    balance = next(level for level in stack.levels if level.name == "balance")
    balance.constraints = [*balance.constraints, bound]
    return bound
