"""The safety layer: the last thing a joint target passes before the transport.

Every tick it turns the controller's targets ``q_in`` (24,) into the command ``q_k`` actually
sent, so that whatever comes in (NaN, 1e300, a stale reference, a bug upstream)::

    q_min + m <= q_k <= q_max - m                     (position limits shrunk by a margin m)
    |q_k - q_{k-1}| <= s * v_max * T                  (velocity limits, relative to the last
                                                       command; T the control period, s <= 1)
    q_k[RHipYawPitch] = q_k[LHipYawPitch]             (one motor; the left target wins, as NAO)

It does, in order:

1. **reject**: a target with any NaN/Inf is dropped whole (``q_in := q_{k-1}``) and counted;
2. **stale reference**: if no new human frame arrived for ``stale_after_s``, the controller's
   target is ignored: hold ``q_{k-1}`` for ``hold_s``, then move towards ``stand`` at no more
   than ``blend_speed_rad_s``; fresh frames resume tracking (rate-limited, so no jump);
3. **couple** the HipYawPitch pair (left wins);
4. **clamp** to the shrunk limits, then **rate-limit** the step from ``q_{k-1}``.

Since ``q_{k-1}`` is inside the (convex) box, the rate-limited step from it towards a point in the
box stays in the box, so both bounds hold at once. ``limit_violations`` counts commands that
nonetheless left the hard limits (position or velocity, checked on the output, so it must stay 0:
it is the metric of DESIGN.md); ``clamped_count`` counts commands that clamping or rate limiting
changed (a diagnostic: how often the controller asked for too much).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.robot.constants import (
    HIP_YAW_PITCH_PAIR,
    JOINT_NAMES,
    N_JOINTS,
    Q_MAX_RAD,
    Q_MIN_RAD,
    V_MAX_RAD_S,
)

#: Changes smaller than this (rad) are rounding, not clamping.
_CHANGED_RAD = 1e-12
#: Slack (rad) when checking the output against the hard limits (floating-point rounding).
CHECK_TOL_RAD = 1e-9


@dataclass(frozen=True)
class SafetyConfig:
    """Settings of :class:`SafetyLayer`.

    Attributes:
        position_margin_rad: ``m``, distance kept from each joint's mechanical limit, rad.
        velocity_scale: ``s`` in (0, 1], fraction of the velocity limit a command may use.
        stale_after_s: reference age (s since the last new human frame) at which it is stale.
        hold_s: how long to hold the last command once stale before moving to ``stand``, s.
        blend_speed_rad_s: joint speed of the move to ``stand``, rad/s (slow: a person is near).
    """

    position_margin_rad: float = 0.01
    velocity_scale: float = 1.0
    stale_after_s: float = 0.5
    hold_s: float = 1.0
    blend_speed_rad_s: float = 0.3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position_margin_rad) and self.position_margin_rad >= 0.0):
            raise ValueError(f"position_margin_rad must be >= 0, got {self.position_margin_rad}")
        if not (0.0 < self.velocity_scale <= 1.0):
            raise ValueError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")
        for name in ("stale_after_s", "blend_speed_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"SafetyConfig.{name} must be > 0, got {value}")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ValueError(f"SafetyConfig.hold_s must be >= 0, got {self.hold_s}")


class SafetyLayer:
    """Clamp, rate-limit, couple, reject and watchdog joint targets (see the module docstring).

    Args:
        control_period_s: ``T``, seconds between two commands.
        stand_q_rad: (24,) the safe pose to return to when the reference is stale.
        config: margins and timings.

    Call :meth:`reset` with the measured joint angles before the first :meth:`filter`.
    """

    def __init__(
        self,
        control_period_s: float,
        stand_q_rad: np.ndarray,
        config: SafetyConfig | None = None,
    ) -> None:
        if not (math.isfinite(control_period_s) and control_period_s > 0.0):
            raise ValueError(f"control_period_s must be > 0, got {control_period_s}")
        self.config = config or SafetyConfig()
        self.control_period_s = float(control_period_s)
        m = self.config.position_margin_rad
        if np.any(Q_MAX_RAD - Q_MIN_RAD <= 2.0 * m):
            raise ValueError(f"position margin {m} rad leaves no range for some joint")
        #: (24,) shrunk position limits, rad.
        self.q_lo_rad = Q_MIN_RAD + m
        self.q_hi_rad = Q_MAX_RAD - m
        #: (24,) largest step per command, rad.
        self.step_max_rad = self.config.velocity_scale * V_MAX_RAD_S * self.control_period_s
        self._blend_step_rad = np.minimum(
            self.step_max_rad, self.config.blend_speed_rad_s * self.control_period_s
        )
        self._left = JOINT_NAMES.index(HIP_YAW_PITCH_PAIR[0])
        self._right = JOINT_NAMES.index(HIP_YAW_PITCH_PAIR[1])
        stand = np.asarray(stand_q_rad, dtype=float)
        if stand.shape != (N_JOINTS,) or not np.all(np.isfinite(stand)):
            raise ValueError(f"stand_q_rad must be {N_JOINTS} finite angles, got {stand.shape}")
        self._stand = self._couple_and_clamp(stand.copy())
        self._last = self._stand.copy()
        self._work = np.empty(N_JOINTS)
        self._last_reference_s = -math.inf
        self._stale_since_s: float | None = None
        self._started = False
        self.limit_violations = 0
        self.clamped_count = 0
        self.rejected_count = 0
        self.stale_ticks = 0
        #: The last :meth:`filter` ignored its target (stale reference or non-finite target).
        self.overridden = False

    # -- public --------------------------------------------------------------------------------
    def reset(self, q_measured_rad: np.ndarray, time_s: float) -> None:
        """Start from the measured joint angles (clamped into the box) and zero the counters.

        The reference counts as fresh at ``time_s``, so a loop that never receives a frame goes
        stale ``stale_after_s`` later."""
        q = np.asarray(q_measured_rad, dtype=float)
        if q.shape != (N_JOINTS,):
            raise ValueError(f"q_measured_rad must have shape ({N_JOINTS},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            q = self._stand
        self._last = self._couple_and_clamp(q.copy())
        self._last_reference_s = float(time_s)
        self._stale_since_s = None
        self._started = True
        self.overridden = False
        self.limit_violations = 0
        self.clamped_count = 0
        self.rejected_count = 0
        self.stale_ticks = 0

    @property
    def last_command_rad(self) -> np.ndarray:
        """(24,) the last command sent (after reset: the starting pose), a copy."""
        return self._last.copy()

    @property
    def stale(self) -> bool:
        """True while the reference is stale (the last :meth:`filter` ignored its target)."""
        return self._stale_since_s is not None

    def filter(
        self,
        q_target_rad: np.ndarray,
        time_s: float,
        *,
        new_reference: bool = True,
        stiffness: float = 1.0,
    ) -> JointCommand:
        """The command to send at ``time_s`` for the controller's target ``q_target_rad`` (24,).

        ``new_reference`` says whether a new human frame arrived since the previous tick.
        Raises ValueError only for a wrong shape (a programming error); bad values are handled.
        """
        if not self._started:
            raise RuntimeError("SafetyLayer.reset(q_measured_rad, time_s) must come first")
        q_in = np.asarray(q_target_rad, dtype=float)
        if q_in.shape != (N_JOINTS,):
            raise ValueError(f"q_target_rad must have shape ({N_JOINTS},), got {q_in.shape}")
        now = float(time_s)
        if new_reference:
            self._last_reference_s = now
            self._stale_since_s = None
        elif self._stale_since_s is None and now - self._last_reference_s >= (
            self.config.stale_after_s - 1e-9
        ):
            self._stale_since_s = now

        target = self._work
        step = self.step_max_rad
        self.overridden = True
        if self._stale_since_s is not None:
            self.stale_ticks += 1
            if now - self._stale_since_s < self.config.hold_s:
                target[:] = self._last
            else:
                target[:] = self._stand
                step = self._blend_step_rad
        elif not np.isfinite(q_in).all():
            self.rejected_count += 1
            target[:] = self._last
        else:
            self.overridden = False
            target[:] = q_in
            target[self._right] = target[self._left]
            # np.clip(x, lo, hi) as np.minimum(np.maximum(x, lo), hi) (the same for finite
            # x; np.clip costs several times more on arrays this small).
            clamped = np.minimum(np.maximum(target, self.q_lo_rad), self.q_hi_rad)
            changed = bool((np.abs(clamped - q_in) > _CHANGED_RAD).any())
            target[:] = clamped
            changed |= bool((np.abs(target - self._last) > step + _CHANGED_RAD).any())
            self.clamped_count += changed

        delta = target - self._last
        q_out = self._last + np.minimum(np.maximum(delta, -step, out=delta), step, out=delta)
        # Rounding guard; cannot move the command further from _last (projection on a box).
        np.minimum(np.maximum(q_out, self.q_lo_rad, out=q_out), self.q_hi_rad, out=q_out)
        q_out[self._right] = q_out[self._left]
        if not self.within_limits(q_out, self._last):
            self.limit_violations += 1
        self._last = q_out
        s = float(stiffness)
        if not (0.0 <= s <= 1.0):  # also False for NaN
            s = 1.0
        return JointCommand(time_s=now, q_cmd_rad=q_out.copy(), stiffness=s)

    def within_limits(self, q_cmd_rad: np.ndarray, q_prev_rad: np.ndarray) -> bool:
        """Whether ``q_cmd_rad`` respects the hard position limits and the velocity limit from
        ``q_prev_rad`` (the previous command), with CHECK_TOL_RAD of rounding slack."""
        return command_within_limits(q_cmd_rad, q_prev_rad, self.control_period_s)

    # -- internals -----------------------------------------------------------------------------
    def _couple_and_clamp(self, q: np.ndarray) -> np.ndarray:
        q[self._right] = q[self._left]
        return np.clip(q, self.q_lo_rad, self.q_hi_rad)


def command_within_limits(
    q_cmd_rad: np.ndarray, q_prev_rad: np.ndarray | None, control_period_s: float
) -> bool:
    """True if ``q_cmd_rad`` (24,) is finite, inside ``[Q_MIN_RAD, Q_MAX_RAD]`` and, when
    ``q_prev_rad`` is given, within ``V_MAX_RAD_S * control_period_s`` of it (CHECK_TOL_RAD
    slack for rounding). The definition behind the ``limit_violations`` metric."""
    q = np.asarray(q_cmd_rad, dtype=float)
    if q.shape != (N_JOINTS,) or not np.isfinite(q).all():
        return False
    if (q < _Q_MIN_CHECK_RAD).any() or (q > _Q_MAX_CHECK_RAD).any():
        return False
    if q_prev_rad is not None:
        step = np.abs(q - np.asarray(q_prev_rad, dtype=float))
        if (step > _step_max_check_rad(control_period_s)).any():
            return False
    return True


_Q_MIN_CHECK_RAD = Q_MIN_RAD - CHECK_TOL_RAD
_Q_MAX_CHECK_RAD = Q_MAX_RAD + CHECK_TOL_RAD


@functools.lru_cache(maxsize=8)
def _step_max_check_rad(control_period_s: float) -> np.ndarray:
    """``V_MAX_RAD_S * control_period_s + CHECK_TOL_RAD`` (24,), once per period (read-only)."""
    out = V_MAX_RAD_S * control_period_s + CHECK_TOL_RAD
    out.setflags(write=False)
    return out
