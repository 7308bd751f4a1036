"""Re-anchoring the planned soles on where the feet really are.

The plan keeps each support sole at a planned placement ``S_k`` (world, flat on the floor). The
real feet need not be there: a swing foot lands where the swinging leg, deflected by its own
dynamics, put it, and a stance foot that unloaded may have turned or slid. A plan that then
holds both feet at their planned placements drives the legs against the floor, and the foot
with less load slides.

**Measured relative pose.** The encoders ``q`` alone give the pose of sole ``b`` in sole ``a``,
``T_ab = T_a(q)^-1 T_b(q)`` (forward kinematics; the floating base cancels). Re-anchoring foot
``b`` on foot ``a`` sets

    S_b <- flat(S_a T_ab)

(``flat``: z, roll and pitch set to 0, x, y and yaw kept), so the planned soles stand as far
apart, and as turned, as the measured ones.

**When** (the foot ``a`` it is anchored on is the other foot, which carries the robot):

- *touchdown*: the swing foot, once the contact phase is back in double support and its FSRs
  read at least ``loaded_fraction`` of both feet's total (a foot in the air or still sliding
  in is not where it will stand); and before that once, as soon as its FSRs read
  ``touch_fraction`` of the total (a plan that holds it where the swing aimed it drags the
  barely loaded foot along the floor while the robot stands on the other one; None: not);
- *a stance foot that unloaded*: in double support, foot ``b``'s FSRs read less than
  ``unloaded_fraction`` of the total for at least ``unloaded_s``; when it carries at least
  ``loaded_fraction`` again, it is re-anchored.

A re-anchoring that moves a sole by less than ``tolerance_m`` and ``tolerance_rad`` is skipped
(sensor noise does not move the plan), and one that would move it by more than ``max_shift_m``
or ``max_turn_rad`` is refused (encoders that cannot be right).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from nao_imitation_env.control.geometry import flat_on_floor, planar_pose
from nao_imitation_env.control.state import RobotState
from nao_imitation_env.robot.model import NaoModel


@dataclass(frozen=True)
class ReanchorConfig:
    """Settings of :class:`SupportAnchor` (SI units; see the module docstring)."""

    unloaded_fraction: float = 0.1
    loaded_fraction: float = 0.3
    touch_fraction: float | None = 0.05
    unloaded_s: float = 0.04
    tolerance_m: float = 0.001
    tolerance_rad: float = math.radians(0.5)
    max_shift_m: float = 0.04
    max_turn_rad: float = math.radians(20.0)


class SupportAnchor:
    """Where the planned soles should be, from the measured joint angles and foot forces.

    Args:
        nao_model: the robot (pinocchio model and index maps).
        sole_ids: pinocchio frame ids of the left and right soles.
        dt_s: the control period.
        config: thresholds.

    Call :meth:`reset` at the episode start, :meth:`observe` every tick, and
    :meth:`placement` for a foot to re-anchor.
    """

    def __init__(
        self,
        nao_model: NaoModel,
        sole_ids: list[int],
        dt_s: float,
        config: ReanchorConfig | None = None,
    ) -> None:
        self.config = config or ReanchorConfig()
        self._model = nao_model.pin_model
        self._data = self._model.createData()
        self._q_idx = nao_model.pin_q_idx
        self._q = nao_model.stand_q()
        self._sole_ids = sole_ids
        self.dt_s = dt_s
        self.reset()

    def reset(self) -> None:
        self._unloaded_ticks = [0, 0]
        self._landing = [False, False]
        self._q_meas: np.ndarray | None = None
        self.count = 0

    def landed(self, foot: int) -> None:
        """Foot ``foot`` has just been put down in the plan: re-anchor it when it touches and
        once it carries."""
        self._unloaded_ticks[foot] = max(1, round(self.config.unloaded_s / self.dt_s))
        self._landing[foot] = self.config.touch_fraction is not None

    def observe(self, state: RobotState, double_support: bool) -> int | None:
        """Take this tick's measurements; returns the foot (0 left, 1 right) to re-anchor (one
        that unloaded in double support and now carries again, or a landed foot that touches),
        or None."""
        q = np.asarray(state.q_rad, dtype=float)
        self._q_meas = q.copy() if np.all(np.isfinite(q)) else None
        forces = np.array([_load_n(state.fsr_left_n), _load_n(state.fsr_right_n)], dtype=float)
        total = float(forces.sum())
        reloaded = None
        cfg = self.config
        need = max(1, round(cfg.unloaded_s / self.dt_s))
        for k in range(2):
            share = forces[k] / total if total > 0.0 else 0.0
            if not double_support:
                self._unloaded_ticks[k] = 0
            elif share < cfg.unloaded_fraction:
                self._unloaded_ticks[k] += 1
            elif share >= cfg.loaded_fraction:
                if self._unloaded_ticks[k] >= need:
                    reloaded = k
                self._unloaded_ticks[k] = 0
                self._landing[k] = False
            if double_support and self._landing[k] and share >= cfg.touch_fraction:
                reloaded = k
                self._landing[k] = False
        return reloaded

    def placement(self, foot: int, soles_world: list[pin.SE3]) -> pin.SE3 | None:
        """The planned placement of sole ``foot`` re-anchored on the other sole's planned
        placement through the measured relative pose, or None when the measurement is missing
        or the change is below the tolerance or beyond the bounds."""
        if self._q_meas is None:
            return None
        q = self._q
        q[self._q_idx] = self._q_meas
        pin.framesForwardKinematics(self._model, self._data, q)
        other = 1 - foot
        relative = self._data.oMf[self._sole_ids[other]].actInv(
            self._data.oMf[self._sole_ids[foot]]
        )
        new = flat_on_floor(soles_world[other] * relative)
        before, after = planar_pose(soles_world[foot]), planar_pose(new)
        shift = float(np.linalg.norm(after[:2] - before[:2]))
        turn = abs(math.remainder(after[2] - before[2], 2.0 * math.pi))
        cfg = self.config
        if shift < cfg.tolerance_m and turn < cfg.tolerance_rad:
            return None
        if shift > cfg.max_shift_m or turn > cfg.max_turn_rad:
            return None
        self.count += 1
        return new


def _load_n(fsr_n: np.ndarray) -> float:
    f = np.asarray(fsr_n, dtype=float)
    return float(np.where(np.isfinite(f), np.maximum(f, 0.0), 0.0).sum())
