"""Posture regularisation: pull the joints towards a reference configuration.

    error = (q_ref (-) q)[joints]     (pinocchio difference, rad)
    J     = S                         (selection of the joints' velocity entries)
    e     = gain * error / dt

Typically at the lowest level with a small weight and gain, so the solution is unique and the
robot drifts back to a comfortable posture where no higher task cares.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.joints import joint_indices, one_dof_joint_names
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Task, check_finite


class PostureTask(Task):
    """Pull the named joints (default: all 1-DoF joints) towards ``q_ref``.

    Args:
        model: pinocchio model.
        weight: scalar or per-joint weights.
        gain: fraction of the error removed per step, (0, 1]; small values give a slow pull.
        joints: joint names; default every 1-DoF joint (the free-flyer is left out).

    The reference starts at ``pin.neutral(model)``; set a full (nq,) configuration with
    :meth:`set_target`.
    """

    def __init__(
        self,
        model: pin.Model,
        weight: float | np.ndarray = 1.0,
        gain: float = 0.1,
        joints: Sequence[str] | None = None,
        name: str = "posture",
    ) -> None:
        self.model = model
        self.joints = tuple(one_dof_joint_names(model) if joints is None else joints)
        self.idx_q, self.idx_v = joint_indices(model, self.joints)
        self._selection = np.zeros((len(self.joints), model.nv))
        self._selection[np.arange(len(self.joints)), self.idx_v] = 1.0
        self._q_ref = pin.neutral(model)
        super().__init__(len(self.joints), weight, gain, name)

    def set_target(self, q_ref: np.ndarray) -> None:
        """Set the (nq,) reference configuration."""
        self._q_ref[:] = check_finite(q_ref, (self.model.nq,), f"{self.name} reference")

    def error(self, state: KinematicState) -> np.ndarray:
        return pin.difference(self.model, state.q, self._q_ref)[self.idx_v]

    def jacobian(self, state: KinematicState) -> np.ndarray:
        return self._selection
