"""Receding-horizon least squares on the LIPM: the ZMP that best tracks a window of future CoM
references (the preview mode of the balance filter).

Per axis, with the state ``x_0 = (c_0, c_dot_0)`` now, references ``r_0 .. r_N`` at the next
``N`` control ticks (``r_0`` now), and ZMPs ``p_0 .. p_{N-1}`` held over each step
(``x_{j+1} = A x_j + B p_j``, exact, see :func:`~nao_imitation_env.balance.lipm.lipm_transition`),
minimise

    J = sum_{j=1..N} (c_j - r_j)^2 + rho sum_{j=0..N-1} (p_j - c_j)^2 + w_T (xi_N - r_N)^2

where ``xi_N = c_N + c_dot_N / omega`` is the DCM at the horizon (its terminal cost keeps the
unstable mode bounded past the window) and ``rho (p_j - c_j)^2 = rho (z_c / g)^2 c_ddot_j^2``
penalises CoM acceleration, keeping the ZMP near the CoM. ``J`` is quadratic in
``P = (p_0 .. p_{N-1})``; its minimiser is linear in ``x_0`` and the references, and only its
first element is kept (receding horizon):

    p_0 = k_x . x_0 + k_r . (r_0 .. r_N)

The gains depend only on (dt, omega, N, rho, w_T) and are computed once. The ZMP bounds are not
in this least squares: the balance filter clamps ``p_0`` and applies its DCM guard afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from nao_imitation_env.balance.lipm import lipm_transition


@dataclass(frozen=True)
class PreviewGains:
    """First-step gains of the preview least squares: ``p_0 = k_x . (c, c_dot) + k_r . r``.

    Attributes:
        state_gain: (2,) ``k_x`` on (c_m, c_dot_m_s).
        reference_gain: (N + 1,) ``k_r`` on the references r_0 (now) .. r_N.
    """

    state_gain: np.ndarray
    reference_gain: np.ndarray

    @property
    def horizon(self) -> int:
        return self.reference_gain.shape[0] - 1


@lru_cache(maxsize=16)
def preview_gains(
    dt_s: float, omega_rad_s: float, horizon: int, zmp_weight: float, terminal_weight: float
) -> PreviewGains:
    """Gains of the preview least squares for one control period (cached per argument set)."""
    if horizon < 1:
        raise ValueError(f"preview horizon must be >= 1 step, got {horizon}")
    a, b = lipm_transition(dt_s, omega_rad_s)
    n = horizon
    # Rows j = 1..N: x_j = A^j x_0 + sum_{i<j} A^(j-1-i) B p_i.
    powers = [np.eye(2)]
    for _ in range(n):
        powers.append(a @ powers[-1])
    sx = np.array([powers[j][0] for j in range(1, n + 1)])  # (N, 2): c_j from x_0
    su = np.zeros((n, n))
    for j in range(1, n + 1):
        for i in range(j):
            su[j - 1, i] = (powers[j - 1 - i] @ b)[0]
    dcm = np.array([1.0, 1.0 / omega_rad_s])
    tx = dcm @ powers[n]  # (2,)
    tu = np.array([dcm @ (powers[n - 1 - i] @ b) for i in range(n)])  # (N,)
    # ZMP minus CoM at ticks 0..N-1: P - (c_0..c_{N-1}) = M P - S0 x_0.
    s0 = np.vstack([np.array([[1.0, 0.0]]), sx[:-1]])
    m = np.eye(n) - np.vstack([np.zeros((1, n)), su[:-1]])
    hess = su.T @ su + zmp_weight * (m.T @ m) + terminal_weight * np.outer(tu, tu)
    first = np.linalg.solve(hess, np.eye(n)[0])  # first row of H^-1 (H symmetric)
    k_r = np.zeros(n + 1)
    k_r[1:] += first @ su.T
    k_r[-1] += terminal_weight * float(first @ tu)
    k_x = -(first @ su.T @ sx + terminal_weight * float(first @ tu) * tx)
    k_x += zmp_weight * (first @ m.T @ s0)
    k_x.flags.writeable = False
    k_r.flags.writeable = False
    return PreviewGains(state_gain=k_x, reference_gain=k_r)
