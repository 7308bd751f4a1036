"""What a real-time session measured, from the robot's own sensors only.

* ``tick_ms_*``: compute per tick (its start to the end of its work, less the time it waited for
  the read to be due and for the pose); ``tick_end_ms_*``: when the tick's work ended after its
  due time (under a period: the tick fits in it). ``latency_ms_*``: the clock time at which
  the command was handed to the transport minus the arrival time of the datagram whose pose the
  controller used (on the tick that first used that pose). ``processing_ms_*``: the part of it
  after the tick started or the pose arrived, whichever was later (the rest is the pose waiting
  for a tick: the stream and the ticks are not synchronised).
* ``hand_error_mm``: mean over imitating ticks (after the engagement ramp) and hands of
  ``||p_hand - p_target||`` in the controller's world. ``p_hand`` is forward kinematics of the
  *measured* joint angles, placed so that the stance sole (the left one in double support) is
  where the controller plans it: ``p = T_plan(sole) T_meas(sole)^-1 T_meas(hand)``. No ground
  truth is needed, so it means the same on a robot as in simulation (with the feet flat).
* ``limit_violations``: commands handed to the transport outside a joint's position limits or
  faster than its velocity limit from the previous command (whoever computed them).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.control.safety import command_within_limits
from nao_imitation_env.robot import constants as nao
from nao_imitation_env.robot.model import NaoModel


def _stats_ms(values_s: list[float]) -> tuple[float | None, float | None, float | None]:
    """(median, p99, max) in ms, or Nones for no values."""
    if not values_s:
        return None, None, None
    a = np.asarray(values_s) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


class MeasuredHands:
    """Hand positions from measured joint angles, anchored on a planned stance sole."""

    def __init__(self, nao_model: NaoModel) -> None:
        self.nao = nao_model
        self._model = nao_model.pin_model
        self._data = self._model.createData()
        self._q = nao_model.stand_q()
        self._soles = [nao_model.pin_frame_id(s) for s in nao.SOLE_SITES.values()]
        self._hands = [nao_model.pin_frame_id(s) for s in nao.HAND_SITES.values()]

    def hands_world_m(
        self, q_meas_rad: np.ndarray, soles_plan_world: list[pin.SE3], phase: SupportPhase
    ) -> np.ndarray:
        """(2, 3) left and right hands in the controller's world."""
        self._q[self.nao.pin_q_idx] = q_meas_rad
        pin.framesForwardKinematics(self._model, self._data, self._q)
        k = 1 if phase == SupportPhase.RIGHT else 0
        anchor = soles_plan_world[k] * self._data.oMf[self._soles[k]].inverse()
        return np.array([(anchor * self._data.oMf[h]).translation for h in self._hands])


class SessionStats:
    """Accumulates the session's figures tick by tick (see the module docstring)."""

    def __init__(self, control_period_s: float) -> None:
        self.control_period_s = control_period_s
        self.tick_s: list[float] = []
        self.tick_end_s: list[float] = []
        self.latency_s: list[float] = []
        self.processing_s: list[float] = []
        self.stage_s: dict[str, list[float]] = {}
        self.limit_violations = 0
        self.commands = 0
        self._prev_cmd: np.ndarray | None = None
        self._hand_sum_m = 0.0
        self._hand_n = 0

    def command(self, q_cmd_rad: np.ndarray) -> None:
        """A command handed to the transport."""
        if not command_within_limits(q_cmd_rad, self._prev_cmd, self.control_period_s):
            self.limit_violations += 1
        self._prev_cmd = np.array(q_cmd_rad, dtype=float, copy=True)
        self.commands += 1

    def tick(
        self,
        tick_s: float,
        stages_s: dict[str, float],
        latency_s: float | None,
        processing_s: float | None = None,
        end_s: float | None = None,
    ) -> None:
        self.tick_s.append(tick_s)
        if end_s is not None:
            self.tick_end_s.append(end_s)
        if processing_s is not None:
            self.processing_s.append(processing_s)
        for name, value in stages_s.items():
            self.stage_s.setdefault(name, []).append(value)
        if latency_s is not None:
            self.latency_s.append(latency_s)

    def hand_error(self, hands_world_m: np.ndarray, targets_world_m: np.ndarray) -> None:
        err = np.linalg.norm(hands_world_m - targets_world_m, axis=1)
        err = err[np.isfinite(err)]
        self._hand_sum_m += float(err.sum())
        self._hand_n += err.size

    def result(self) -> dict:
        tick = _stats_ms(self.tick_s)
        latency = _stats_ms(self.latency_s)
        processing = _stats_ms(self.processing_s)
        end = _stats_ms(self.tick_end_s)
        stages = {f"{name}_ms_median": _stats_ms(v)[0] for name, v in self.stage_s.items()}
        return {
            "tick_ms_median": tick[0],
            "tick_ms_p99": tick[1],
            "tick_ms_max": tick[2],
            "latency_ms_median": latency[0],
            "latency_ms_p99": latency[1],
            "latency_ms_max": latency[2],
            "processing_ms_median": processing[0],
            "processing_ms_p99": processing[1],
            "tick_end_ms_median": end[0],
            "tick_end_ms_p99": end[1],
            "tick_end_ms_max": end[2],
            "hand_error_mm": (None if self._hand_n == 0 else 1e3 * self._hand_sum_m / self._hand_n),
            "limit_violations": self.limit_violations,
            "commands": self.commands,
            "stages": stages,
        }
