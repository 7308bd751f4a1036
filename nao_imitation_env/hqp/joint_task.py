"""Joint tracking: the robot's joint angles follow desired ones (e.g. human-mapped angles).

The thesis (eq. 4.33/4.34) writes this as an inequality with a squared right-hand side; here it
is what it should be, a weighted least-squares task at low priority:

    min || W (q + v dt - q_des) ||^2 / dt^2   over the selected joints
    <=>  J = S (selection of the joints' velocity entries),  e = gain * (q_des - q) / dt

With ``gain = 1`` the task asks to reach ``q_des`` in one step. Per-joint weights let the legs
count less than the arms, as the thesis does.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.joints import joint_indices
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Task, check_finite


class JointTask(Task):
    """Track desired angles of the named 1-DoF joints.

    Args:
        model: pinocchio model.
        joints: joint names, the order of ``q_des`` and of per-joint weights.
        weight: scalar or (n,) per-joint weights.
        gain: fraction of the error removed per step, (0, 1].

    The desired angles start at the model's neutral configuration; set them with
    :meth:`set_target` (rad, ``joints`` order).
    """

    def __init__(
        self,
        model: pin.Model,
        joints: Sequence[str],
        weight: float | np.ndarray = 1.0,
        gain: float = 1.0,
        name: str = "joints",
    ) -> None:
        self.joints = tuple(joints)
        self.idx_q, self.idx_v = joint_indices(model, self.joints)
        self._selection = np.zeros((len(self.joints), model.nv))
        self._selection[np.arange(len(self.joints)), self.idx_v] = 1.0
        self._q_des_rad = pin.neutral(model)[self.idx_q]
        super().__init__(len(self.joints), weight, gain, name)

    @property
    def target_rad(self) -> np.ndarray:
        """(n,) desired joint angles, rad (a copy)."""
        return self._q_des_rad.copy()

    def set_target(self, q_des_rad: np.ndarray) -> None:
        """Set the (n,) desired angles, rad, in ``joints`` order."""
        self._q_des_rad[:] = check_finite(q_des_rad, (len(self.joints),), f"{self.name} target")

    def error(self, state: KinematicState) -> np.ndarray:
        return self._q_des_rad - state.q[self.idx_q]

    def jacobian(self, state: KinematicState) -> np.ndarray:
        return self._selection
