"""The weight shift before a lift, started early from a recording's future.

A person shifts the weight and lifts the foot at once; NAO must have its CoM over the stance
foot first (the lift waits for it, :class:`~nao_imitation_env.control.contact.Contact` and the
feasibility guard), so a lift the robot sees only when the human makes it comes late, with the
human's foot already high. A recording knows its future: :class:`LiftPreview` holds the
retargeter's support phase at every control tick of the take played at its speed,
``phi_k = phase(targets(t_0 + k dt))``, and tells the controller, at tick ``k``, the first single
support phase among ``phi_{k+1} .. phi_{k+N}``, ``N = round(lead_s / dt)``, that starts a single
support of at least ``min_single_s``: the lift the human makes within ``lead_s`` of robot time.
The controller then moves the CoM reference into that stance foot while both feet are still
down (the same transfer as for a lift the targets already ask for), so the lift can start when
the human's does. A shorter single support is not prepared: it is over before a shifted weight
and a swing at the feasibility guard's bounds would pay off, and the robot does better keeping
both feet down (the lift then waits for the measured capture point, as live).

``lead_s`` and ``min_single_s`` are robot time, not take time: the CoM needs as long to cross
over at any playback speed. A live stream has no future (no preview): the robot shifts when
the human lifts, and the guard makes the swing follow later, at bounded speed.
"""

from __future__ import annotations

import math

import numpy as np

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.human.source import TakeSource
from nao_imitation_env.human.take import Take
from nao_imitation_env.retarget import RetargetConfig, Retargeter


class LiftPreview:
    """The upcoming lifts of a take played at ``speed`` (see the module docstring).

    Args:
        phases: (K,) the targets' support phase (SupportPhase values) at the take's control
            ticks, tick 0 the take's first frame.
        dt_s: the control period.
        lead_s: how far ahead a lift is announced, s of robot time.
        min_single_s: only a lift into a single support at least this long is announced.
    """

    def __init__(
        self,
        phases: np.ndarray,
        dt_s: float,
        lead_s: float = 0.4,
        min_single_s: float = 0.8,
    ) -> None:
        for name, value in (("lead_s", lead_s), ("min_single_s", min_single_s)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        self.phases = np.asarray(phases, dtype=int)
        self.dt_s = float(dt_s)
        self.horizon = round(lead_s / dt_s)
        # The first tick of each long enough single support.
        starts = []
        k, n = 0, len(self.phases)
        while k < n:
            j = k
            while j < n and self.phases[j] == self.phases[k]:
                j += 1
            if self.phases[k] != int(SupportPhase.DOUBLE) and (j - k) * dt_s >= min_single_s - 1e-9:
                starts.append(k)
            k = j
        # Index of the next announced lift after each tick (len(phases) if none).
        single = np.array(starts, dtype=int)
        nxt = np.full(len(self.phases) + 1, len(self.phases))
        pos = np.searchsorted(single, np.arange(len(self.phases)), side="right")
        has = pos < len(single)
        nxt[: len(self.phases)][has] = single[pos[has]]
        self._next_single = nxt

    @classmethod
    def of_take(
        cls,
        take: Take,
        speed: float,
        dt_s: float,
        config: RetargetConfig | None = None,
        lead_s: float = 0.4,
        min_single_s: float = 0.8,
    ) -> LiftPreview:
        """Retarget ``take`` at ``speed`` once, at every control tick, for its phases."""
        source = TakeSource(take, speed=speed, start_s=0.0)
        n_ticks = int(math.floor(source.duration_s / dt_s)) + 1
        retargeter = Retargeter(config=config)
        phases = np.zeros(n_ticks, dtype=int)
        last = int(SupportPhase.DOUBLE)
        for k in range(n_ticks):
            targets = retargeter.step(source.latest(k * dt_s))
            if targets is not None:
                last = int(targets.support_phase)
            phases[k] = last
        return cls(phases, dt_s, lead_s, min_single_s)

    def upcoming(self, tick: int) -> SupportPhase | None:
        """The single-support phase the targets enter within ``lead_s`` after ``tick``, or None
        (no lift ahead, or ``tick`` outside the take)."""
        if tick < 0 or tick >= len(self.phases):
            return None
        k = int(self._next_single[tick])
        if k >= len(self.phases) or k - tick > self.horizon:
            return None
        return SupportPhase(int(self.phases[k]))
