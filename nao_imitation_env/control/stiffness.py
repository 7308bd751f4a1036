"""The leg servos' stiffness, estimated on line from how far they give way under load.

A position servo holding a load settles at ``q = q_cmd - tau / kp`` (:mod:`~nao_imitation_env.
control.servo`), so with the commanded angle ``q_cmd``, the measured one ``q`` and the planned
gravity torque ``tau`` of the leg joints the servo's compliance ``c = 1 / kp`` is the
least-squares slope of the error ``e = q_cmd - q`` on ``tau``. Over the ticks it is the ratio of
two exponentially weighted sums,

    c = S_te / S_tt,    S_te <- (1 - a) S_te + a sum_j tau_j e_j,
                        S_tt <- (1 - a) S_tt + a sum_j tau_j^2,                             (1)

``a = dt / T`` for a time constant ``T``, started at the prior compliance with the weight of one
time constant of a reference load, so the estimate starts at the configured ``kp`` and moves
as load is measured. ``e`` compares the measurement with the command sent ``lag_ticks`` ticks
before the last one (a command takes one or two ticks to arrive), and only still joints count:
a joint whose commands since moved by more than ``still_rad``, or that carries under
``min_torque_nm``, is left out, because a moving servo also trails by its lag
``(kd / kp) q_dot``.
The HipYawPitch pair is left out too (one motor for two joints).

Why: the model's leg gain is assumed, the one gain identified on a real NAO is about a third
of it, and a robot's gain also falls as its motors heat. A feedforward with the wrong gain
leaves the stance leg sagging (or over-extended) by ``tau (1/kp_true - 1/kp_assumed)``: the
swing foot scuffs, the body leans, the balance plan is not where the robot is.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.robot.constants import HIP_YAW_PITCH_PAIR, JOINT_NAMES


@dataclass(frozen=True)
class StiffnessEstimateConfig:
    """Settings of :class:`LegStiffnessEstimate`.

    Attributes:
        time_constant_s: ``T`` of eq. (1), s.
        bounds_nm_per_rad: (low, high) the estimate is kept within, N m/rad.
        lag_ticks: how many ticks before the last command the compared one was sent.
        still_rad: the most a joint's commands may move from the compared one to the last for
            the joint to count, rad.
        min_torque_nm: the least planned torque a joint must carry to count, N m.
        reference_torque_nm: the load whose one time constant weighs the prior, N m.
    """

    time_constant_s: float = 0.5
    bounds_nm_per_rad: tuple[float, float] = (10.0, 100.0)
    lag_ticks: int = 2
    still_rad: float = 0.005
    min_torque_nm: float = 0.3
    reference_torque_nm: float = 1.0

    def __post_init__(self) -> None:
        low, high = self.bounds_nm_per_rad
        if not (self.time_constant_s > 0 and 0 < low < high):
            raise ValueError(
                "need time_constant_s > 0 and 0 < low < high bounds, got "
                f"{self.time_constant_s}, {self.bounds_nm_per_rad}"
            )
        if not (self.lag_ticks >= 1 and self.still_rad > 0 and self.min_torque_nm > 0):
            raise ValueError(
                "need lag_ticks >= 1, still_rad > 0 and min_torque_nm > 0, got "
                f"{self.lag_ticks}, {self.still_rad}, {self.min_torque_nm}"
            )


class LegStiffnessEstimate:
    """Eq. (1) for the leg servos, one gain for both legs.

    Args:
        leg_joints: names of the leg joints (of JOINT_NAMES).
        prior_nm_per_rad: the gain the estimate starts at (the configured leg ``kp``).
        dt_s: control period, s.
        config: the estimate's settings.
    """

    def __init__(
        self,
        leg_joints: tuple[str, ...] | list[str],
        prior_nm_per_rad: float,
        dt_s: float,
        config: StiffnessEstimateConfig | None = None,
    ) -> None:
        self.config = config or StiffnessEstimateConfig()
        low, high = self.config.bounds_nm_per_rad
        if not low <= prior_nm_per_rad <= high:
            raise ValueError(
                f"prior leg stiffness {prior_nm_per_rad} N m/rad is outside the bounds "
                f"{self.config.bounds_nm_per_rad}"
            )
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        counted = [n in leg_joints and n not in HIP_YAW_PITCH_PAIR for n in JOINT_NAMES]
        self._joints = np.flatnonzero(counted)
        self._prior_c = 1.0 / prior_nm_per_rad
        self._alpha = min(1.0, dt_s / self.config.time_constant_s)
        self._c_bounds = (1.0 / high, 1.0 / low)
        self._sent: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.config.lag_ticks + 1)
        self.reset()

    def reset(self) -> None:
        """Back to the prior; forget the commands sent."""
        weight = self.config.reference_torque_nm**2
        self._s_tt = weight
        self._s_te = self._prior_c * weight
        self._sent.clear()

    @property
    def kp_nm_per_rad(self) -> float:
        """The estimated leg gain, N m/rad (the prior until load has been measured)."""
        low, high = self._c_bounds
        return 1.0 / min(max(self._s_te / self._s_tt, low), high)

    def sent(self, q_cmd_rad: np.ndarray, torque_nm: np.ndarray) -> None:
        """Record the (24,) command handed to the robot and the (24,) planned torque it holds."""
        j = self._joints
        self._sent.append((np.array(q_cmd_rad, dtype=float)[j], np.array(torque_nm)[j]))

    def measured(self, q_rad: np.ndarray) -> None:
        """Update eq. (1) with the (24,) measured joint angles of this tick."""
        if len(self._sent) < self._sent.maxlen:
            return
        (q_then, tau), newest = self._sent[0], self._sent[-1][0]
        cfg = self.config
        counted = (np.abs(newest - q_then) <= cfg.still_rad) & (np.abs(tau) >= cfg.min_torque_nm)
        error = q_then - np.asarray(q_rad)[self._joints]
        if not (counted.any() and np.all(np.isfinite(error[counted]))):
            return
        tau, error = tau[counted], error[counted]
        a = self._alpha
        self._s_tt = (1.0 - a) * self._s_tt + a * float(tau @ tau)
        self._s_te = (1.0 - a) * self._s_te + a * float(tau @ error)
