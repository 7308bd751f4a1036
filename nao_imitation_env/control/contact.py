"""The robot's contact phase and its planned soles, switched safely.

The soles are planned poses in the controller's world (flat on the floor). The contact phase
follows the targets' support phase with one condition: a foot is lifted only once the balance
filter's CoM and DCM are inside the stance sole shrunk by ``lift_margin_m``; it is put down
(flat, where the plan has it) as soon as the targets return to double support. The stack's
support level and fixed-foot targets follow the contact phase.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.support_polygon import SupportPolygon
from nao_imitation_env.control.geometry import flat_on_floor, planar_pose
from nao_imitation_env.hqp import ImitationStack, KinematicState

_PHASE_NAME = {
    SupportPhase.DOUBLE: "double",
    SupportPhase.LEFT: "left",
    SupportPhase.RIGHT: "right",
}


def is_stance(k: int, phase: SupportPhase) -> bool:
    """Foot ``k`` (0 left, 1 right) carries the robot in ``phase``."""
    return phase == SupportPhase.DOUBLE or (phase == SupportPhase.LEFT) == (k == 0)


class Contact:
    """Contact phase and planned soles of the robot, driving ``stack``'s support level.

    Args:
        stack: the imitation stack (its support phase and fixed-foot targets are set here).
        sole_ids: pinocchio frame ids of the left and right soles.
        lift_margin_m: the CoM and DCM must be this far inside the stance sole before a lift.

    Attributes:
        phase: the contact phase.
        soles_world: [left, right] planned sole placements (world).
    """

    def __init__(self, stack: ImitationStack, sole_ids: list[int], lift_margin_m: float) -> None:
        self.stack = stack
        self.sole_ids = sole_ids
        self.lift_margin_m = lift_margin_m
        self.phase = SupportPhase.DOUBLE
        self.soles_world: list[pin.SE3] = []
        # The planar poses of the sole placements they were computed for (several per tick).
        self._poses_of: tuple[pin.SE3, pin.SE3] | None = None
        self._poses: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self, soles_world: list[pin.SE3]) -> None:
        """Double support on ``soles_world`` (left, right)."""
        self.soles_world = soles_world
        self._set(SupportPhase.DOUBLE)

    def sole_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) planar poses of the left and right planned soles (read-only arrays)."""
        left, right = self.soles_world
        cached = self._poses_of
        if cached is None or cached[0] is not left or cached[1] is not right:
            # A sole moves only by a new placement in soles_world (flat_on_floor makes one).
            poses = (planar_pose(left), planar_pose(right))
            for pose in poses:
                pose.setflags(write=False)
            self._poses_of, self._poses = (left, right), poses
        return self._poses

    def is_stance(self, k: int) -> bool:
        """Foot ``k`` carries the robot in the current phase."""
        return is_stance(k, self.phase)

    def update(
        self,
        wanted: SupportPhase,
        state: KinematicState,
        q: np.ndarray,
        com_m: np.ndarray | None,
        dcm_m: np.ndarray | None,
    ) -> None:
        """Move towards ``wanted``. ``state`` is updated to the plan ``q`` (31,) only to land a
        swing foot; ``com_m``, ``dcm_m`` (2,) are the balance filter's (None before its start).
        """
        if wanted == self.phase:
            return
        if wanted == SupportPhase.DOUBLE or self.phase != SupportPhase.DOUBLE:
            # Landing (or a direct swap): the swing foot becomes a support foot where it is.
            state.update(q)
            for k in range(2):
                if not self.is_stance(k):
                    self.soles_world[k] = flat_on_floor(state.frame_placement(self.sole_ids[k]))
            self._set(SupportPhase.DOUBLE)
            if wanted == SupportPhase.DOUBLE:
                return
        stance = SupportPolygon.from_feet(wanted, *self.sole_poses(), frame="world")
        inner = stance.shrink(self.lift_margin_m)
        if com_m is not None and inner.contains(com_m) and inner.contains(dcm_m):
            self._set(wanted)

    def reanchor(self, k: int, placement: pin.SE3) -> None:
        """Plan sole ``k`` at ``placement`` (world, flat) from now on."""
        self.soles_world[k] = placement
        self._set(self.phase)

    def _set(self, phase: SupportPhase) -> None:
        self.phase = phase
        self.stack.set_support(_PHASE_NAME[phase])
        self.stack.left_foot_fixed.set_target(self.soles_world[0])
        self.stack.right_foot_fixed.set_target(self.soles_world[1])
