"""The engagement ramp: from the pose held at reset to the retargeted targets.

Over ``engage_s`` from the first human frame the HQP targets (hands, base height, base and head
orientation, joint angles) move from those of the pose held at
:meth:`~nao_imitation_env.control.controller.Controller.reset` to the retargeted ones with the
weight ``alpha = 3 u^2 - 2 u^3``, ``u = min(1, t / engage_s)`` (smoothstep: zero speed at both
ends). Positions and angles blend linearly, rotations along the geodesic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nao_imitation_env.control.geometry import slerp_rotation
from nao_imitation_env.hqp import ImitationStack
from nao_imitation_env.retarget.geometry import smoothstep


def engagement_weight(ticks: int, dt_s: float, engage_s: float) -> float:
    """``alpha`` after ``ticks`` ticks of ``dt_s``; 1 if the ramp is off (``engage_s <= 0``)."""
    if engage_s <= 0.0:
        return 1.0
    return smoothstep(ticks * dt_s, 0.0, engage_s)


@dataclass(frozen=True)
class EngagePose:
    """HQP targets in the world frame, at one end of the engagement ramp.

    Attributes:
        hands_world_m: (2, 3) left and right hand positions.
        base_z_m: torso origin height.
        base_rotation, head_rotation: (3, 3) torso and head orientations.
        q_tracked_rad: joint angles in the joint task's order.
    """

    hands_world_m: np.ndarray
    base_z_m: float
    base_rotation: np.ndarray
    head_rotation: np.ndarray
    q_tracked_rad: np.ndarray

    @classmethod
    def from_stack(cls, stack: ImitationStack, q_tracked_rad: np.ndarray) -> EngagePose:
        """The stack's current targets (copies) and the given joint angles."""
        return cls(
            hands_world_m=np.array(
                [stack.left_hand.target.translation, stack.right_hand.target.translation]
            ),
            base_z_m=float(stack.base_height.target.translation[2]),
            base_rotation=stack.base_orientation.target.rotation.copy(),
            head_rotation=stack.head_orientation.target.rotation.copy(),
            q_tracked_rad=np.array(q_tracked_rad, copy=True),
        )

    def blend_toward(self, target: EngagePose, alpha: float) -> EngagePose:
        """The pose a fraction ``alpha`` of the way from this one to ``target``."""
        return EngagePose(
            hands_world_m=self.hands_world_m + alpha * (target.hands_world_m - self.hands_world_m),
            base_z_m=self.base_z_m + alpha * (target.base_z_m - self.base_z_m),
            base_rotation=slerp_rotation(self.base_rotation, target.base_rotation, alpha),
            head_rotation=slerp_rotation(self.head_rotation, target.head_rotation, alpha),
            q_tracked_rad=self.q_tracked_rad + alpha * (target.q_tracked_rad - self.q_tracked_rad),
        )
