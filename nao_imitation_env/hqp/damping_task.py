"""Damping regularisation: prefer small velocities.

    min || W v ||^2      i.e.  J = I (nv rows), e = 0

At the lowest level it makes the solution unique (full rank) and smooth over ticks.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Task


class DampingTask(Task):
    """Minimise the weighted norm of the whole generalized velocity (base included).

    Args:
        model: pinocchio model (for nv).
        weight: scalar or (nv,) weights.
    """

    def __init__(self, model: pin.Model, weight: float | np.ndarray = 1e-3, name: str = "damping"):
        self._identity = np.eye(model.nv)
        self._zero = np.zeros(model.nv)
        super().__init__(model.nv, weight, 1.0, name)

    def error(self, state: KinematicState) -> np.ndarray:
        return self._zero.copy()

    def jacobian(self, state: KinematicState) -> np.ndarray:
        return self._identity

    def compute(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        return self._identity, self._zero
