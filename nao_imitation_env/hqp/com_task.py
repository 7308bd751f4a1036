"""Centre of mass position (horizontal or full) in the world.

error = c* - c       (m, world; rows x, y or x, y, z)
J     = J_com        (rows of pinocchio's CoM Jacobian, world coordinates)
e     = gain * error / dt
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Task, check_finite

ComAxes = Literal["xy", "xyz"]


class ComTask(Task):
    """Drive the CoM (xy or xyz, world) to a target.

    Args:
        axes: ``"xy"`` (2 rows, the balance reference) or ``"xyz"`` (3 rows).
        weight: scalar or per-row weights.
        gain: fraction of the error removed per step, (0, 1].
    """

    def __init__(
        self,
        axes: ComAxes = "xy",
        weight: float | np.ndarray = 1.0,
        gain: float = 1.0,
        name: str | None = None,
    ) -> None:
        if axes not in ("xy", "xyz"):
            raise HqpError(f"ComTask axes must be 'xy' or 'xyz', got {axes!r}")
        self.axes = axes
        n_rows = len(axes)
        self._target_world_m = np.zeros(n_rows)
        super().__init__(n_rows, weight, gain, name or f"com_{axes}")

    @property
    def target_world_m(self) -> np.ndarray:
        """(2,) or (3,) CoM target in the world, m (a copy)."""
        return self._target_world_m.copy()

    def set_target(self, com_world_m: np.ndarray) -> None:
        """Set the CoM target, world, m: (2,) for ``"xy"``, (3,) for ``"xyz"``."""
        self._target_world_m[:] = check_finite(com_world_m, (self.n_rows,), f"{self.name} target")

    def set_target_from_state(self, state: KinematicState) -> None:
        """Make the current CoM the target."""
        self.set_target(state.com_world_m[: self.n_rows])

    def error(self, state: KinematicState) -> np.ndarray:
        return self._target_world_m - state.com_world_m[: self.n_rows]

    def jacobian(self, state: KinematicState) -> np.ndarray:
        return state.com_jacobian[: self.n_rows]
