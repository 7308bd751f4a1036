"""The weight shift before a lift, started early from a recording's future.

A person shifts the weight and lifts the foot at once; NAO must have its CoM over the stance
foot first (the lift waits for it, :class:`~nao_imitation_env.control.contact.Contact` and the
feasibility guard), so a lift the robot sees only when the human makes it comes late, with the
human's foot already high. A recording knows its future: :class:`LiftPreview` holds the
retargeter's support phase of the take at ``sample_s`` steps of take time,
``phi_i = phase(targets(t_0 + i h))``, once per take, and tells the controller, at take time
``t`` played at speed ``s``, the first single-support phase after ``t`` that the human enters
within ``lead_s`` of robot time (``s lead_s`` of take time) and that lasts at least
``min_single_s`` of robot time (``s min_single_s`` of take time).
The controller then moves the CoM reference into that stance foot while both feet are still
down (the same transfer as for a lift the targets already ask for), so the lift can start when
the human's does. A shorter single support is not prepared: it is over before a shifted weight
and a swing at the feasibility guard's bounds would pay off, and the robot does better keeping
both feet down (the lift then waits for the measured capture point, as live).

``lead_s`` and ``min_single_s`` are robot time, not take time: the CoM needs as long to cross
over at any playback speed. A live stream has no future (no preview): the robot shifts when
the human lifts, and the guard makes the swing follow later, at bounded speed.

**The swing foot ahead.** In single support the swing leg is at its velocity limits and the
plan's foot trails its target; from a recording the controller aims the swing at the human's
swing sole ``swing_lead_s`` of robot time ahead (:meth:`LiftPreview.swing_ahead`: the
retargeter's swing sole target, support frame, at take time ``t + s swing_lead_s``, within the
single support the human is in at ``t``; past its end, its last sample), so that the foot
trailing its target is where the human's is now. In double support it is the human's swing
sole at ``t + s swing_lead_s`` if the human is then in a single support long enough to
prepare (``min_single_s``): the robot lifts that much before the human's lift is reported
(which comes after the human's foot has risen ``lift_height_m``, about a tenth of a second
into the lift). Near the floor the lead stops
(:func:`led_swing_position`): the led target is no lower than the human's own target, or
``floor_band_m`` if that is higher: a foot that lands before the human's presses on the floor
while the robot still stands on the other one, and that one slides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.human.source import TakeSource
from nao_imitation_env.human.take import Take
from nao_imitation_env.retarget import RetargetConfig, Retargeter


@dataclass(frozen=True)
class SwingAhead:
    """The human's swing sole target ahead of now (support frame of its single support).

    Attributes:
        phase: the single support it belongs to.
        position_support_m: (3,) the swing sole target.
        rotation_support: (3, 3) its orientation.
    """

    phase: SupportPhase
    position_support_m: np.ndarray
    rotation_support: np.ndarray


def led_swing_position(now_m: np.ndarray, ahead_m: np.ndarray, floor_band_m: float) -> np.ndarray:
    """(3,) the swing target led to ``ahead_m`` but, near the floor, no lower than
    ``min(z_now, floor_band_m)`` (any frame with z up from the floor; module docstring)."""
    out = np.array(ahead_m, dtype=float)
    out[2] = max(out[2], min(float(now_m[2]), floor_band_m))
    return out


class LiftPreview:
    """The upcoming lifts of a take and its swing foot ahead (see the module docstring).

    Args:
        phases: (K,) the targets' support phase (SupportPhase values) at take times
            ``start_s + i sample_s``.
        sample_s: take time between two phases.
        start_s: take time of the first phase.
        lead_s: how far ahead a lift is announced, s of robot time.
        min_single_s: only a lift into a single support at least this long (robot time) is
            announced.
        swing_support_m: (K, 3) the targets' swing sole position (support frame; NaN in double
            support), or None (no swing ahead).
        swing_rotation_support: (K, 3, 3) its orientation (with ``swing_support_m``).
        swing_lead_s: how far ahead the swing is aimed, s of robot time.
    """

    def __init__(
        self,
        phases: np.ndarray,
        sample_s: float,
        start_s: float = 0.0,
        lead_s: float = 0.6,
        min_single_s: float = 0.8,
        swing_support_m: np.ndarray | None = None,
        swing_rotation_support: np.ndarray | None = None,
        swing_lead_s: float = 0.14,
    ) -> None:
        for name, value in (
            ("lead_s", lead_s),
            ("min_single_s", min_single_s),
            ("swing_lead_s", swing_lead_s),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        if not (math.isfinite(sample_s) and sample_s > 0.0):
            raise ValueError(f"sample_s must be > 0, got {sample_s!r}")
        self.phases = np.asarray(phases, dtype=int)
        self.sample_s = float(sample_s)
        self.start_s = float(start_s)
        self.lead_s = float(lead_s)
        self.min_single_s = float(min_single_s)
        self.swing_lead_s = float(swing_lead_s)
        self.swing_support_m = None
        self.swing_rotation_support = None
        if swing_support_m is not None:
            k = len(self.phases)
            self.swing_support_m = np.asarray(swing_support_m, dtype=float).reshape(k, 3)
            self.swing_rotation_support = np.asarray(swing_rotation_support, dtype=float).reshape(
                k, 3, 3
            )
        # The single supports as (first sample, number of samples, phase).
        runs = []
        k, n = 0, len(self.phases)
        while k < n:
            j = k
            while j < n and self.phases[j] == self.phases[k]:
                j += 1
            if self.phases[k] != int(SupportPhase.DOUBLE):
                runs.append((k, j - k, int(self.phases[k])))
            k = j
        self._runs = runs
        self._run_starts = np.array([r[0] for r in runs], dtype=int)

    @classmethod
    def of_take(
        cls,
        take: Take,
        config: RetargetConfig | None = None,
        sample_s: float = 0.02,
        lead_s: float = 0.6,
        min_single_s: float = 0.8,
        swing_lead_s: float = 0.14,
    ) -> LiftPreview:
        """Retarget ``take`` once at ``sample_s`` steps of take time for its phases and swing
        sole targets."""
        source = TakeSource(take, speed=1.0, start_s=0.0)
        n = int(math.floor(source.duration_s / sample_s)) + 1
        retargeter = Retargeter(config=config)
        phases = np.zeros(n, dtype=int)
        swing = np.full((n, 3), np.nan)
        rotation = np.tile(np.eye(3), (n, 1, 1))
        last = None
        for k in range(n):
            targets = retargeter.step(source.latest(k * sample_s))
            if targets is not None:
                last = targets
            if last is None:
                continue
            phases[k] = int(last.support_phase)
            if last.swing_foot_position_support_m is not None:
                swing[k] = last.swing_foot_position_support_m
                rotation[k] = last.swing_foot_rotation_support
        return cls(
            phases, sample_s, take.start_s, lead_s, min_single_s, swing, rotation, swing_lead_s
        )

    def upcoming(self, take_time_s: float, speed: float) -> SupportPhase | None:
        """The single-support phase the human enters within ``lead_s`` (robot time) after take
        time ``take_time_s`` played at ``speed``, if it lasts ``min_single_s``; else None."""
        i = (take_time_s - self.start_s) / self.sample_s
        if not (math.isfinite(i) and 0.0 <= i < len(self.phases)):
            return None
        first = int(np.searchsorted(self._run_starts, math.floor(i), side="right"))
        horizon = self.lead_s * speed / self.sample_s
        shortest = self.min_single_s * speed / self.sample_s - 1e-9
        for start, length, phase in self._runs[first:]:
            if start - i > horizon + 1e-6:
                return None
            if length >= shortest:
                return SupportPhase(phase)
        return None

    def swing_ahead(self, take_time_s: float, speed: float) -> SwingAhead | None:
        """The human's swing sole target ``swing_lead_s`` (robot time) after take time
        ``take_time_s`` played at ``speed``: within the single support of ``take_time_s`` (past
        its end, its last sample); from double support, the single support then entered if it
        lasts ``min_single_s``; else (and without swing samples) None."""
        if self.swing_support_m is None:
            return None
        i = (take_time_s - self.start_s) / self.sample_s
        if not (math.isfinite(i) and 0.0 <= i < len(self.phases)):
            return None
        now = int(math.floor(i))
        j = int(round(i + self.swing_lead_s * speed / self.sample_s))
        if self.phases[now] == int(SupportPhase.DOUBLE):
            # The human lifts within the lead: a single support long enough to prepare.
            j = min(j, len(self.phases) - 1)
            if self.phases[j] == int(SupportPhase.DOUBLE):
                return None
            run = int(np.searchsorted(self._run_starts, j, side="right")) - 1
            if self._runs[run][1] < self.min_single_s * speed / self.sample_s - 1e-9:
                return None
        else:
            run = int(np.searchsorted(self._run_starts, now, side="right")) - 1
            start, length, _ = self._runs[run]
            j = max(min(j, start + length - 1), now)
        phase = SupportPhase(int(self.phases[j]))
        return SwingAhead(phase, self.swing_support_m[j], self.swing_rotation_support[j])
