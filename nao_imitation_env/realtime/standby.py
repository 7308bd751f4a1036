"""Hold, then return to ``stand`` within the rate limits: what the loop sends without a human.

:class:`StandReturn` is a :class:`~nao_imitation_env.control.safety.SafetyLayer` whose reference
is stale from its first tick: it holds the last command for ``hold_s``, then moves every joint
towards ``stand`` at the layer's ``blend_speed_rad_s`` (slow: a person is near), inside the
position and velocity limits on every tick.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from nao_imitation_env.control.safety import SafetyConfig, SafetyLayer
from nao_imitation_env.control.state import JointCommand

#: Joint distance (rad) from ``stand`` below which the robot is there.
AT_STAND_RAD = 1e-6


class StandReturn:
    """Args: control period (s), the ``stand`` joint angles (24,), the safety settings."""

    def __init__(
        self, period_s: float, stand_q_rad: np.ndarray, config: SafetyConfig | None = None
    ) -> None:
        self.period_s = float(period_s)
        self.stand_q_rad = np.asarray(stand_q_rad, dtype=float)
        self.config = config or SafetyConfig()
        self._layer: SafetyLayer | None = None

    def start(self, last_command_rad: np.ndarray, time_s: float, hold_s: float) -> None:
        """Begin from the last command sent, at ``time_s``: hold it ``hold_s``, then go."""
        config = dataclasses.replace(
            self.config, stale_after_s=self.period_s / 2.0, hold_s=max(0.0, hold_s)
        )
        self._layer = SafetyLayer(self.period_s, self.stand_q_rad, config)
        self._layer.reset(last_command_rad, time_s - self.period_s)
        self._stand = np.clip(self.stand_q_rad, self._layer.q_lo_rad, self._layer.q_hi_rad)

    def step(self, time_s: float) -> JointCommand:
        """The command for the tick at ``time_s``."""
        if self._layer is None:
            raise RuntimeError("StandReturn.start() must come first")
        return self._layer.filter(self._layer.last_command_rad, time_s, new_reference=False)

    @property
    def at_stand(self) -> bool:
        """The last command is ``stand`` (the layer's clamped copy of it)."""
        if self._layer is None:
            return False
        gap = np.abs(self._layer.last_command_rad - self._stand)
        return bool(np.max(gap) < AT_STAND_RAD)
