"""The linear inverted pendulum model (LIPM) on the floor plane.

With the CoM at constant height ``z_c`` above the floor, the horizontal CoM ``c`` (m) and the
zero moment point ``p`` (m) are related by

    c_ddot = (g / z_c) (c - p) = omega^2 (c - p),        omega = sqrt(g / z_c)   (rad/s)
    p = c - (z_c / g) c_ddot

(the thesis's eq. 4.29 has this the wrong way round; see DESIGN.md). The divergent component of
motion (DCM, also "capture point") ``xi = c + c_dot / omega`` obeys ``xi_dot = omega (xi - p)``:
it runs away from the ZMP, while ``c_dot = omega (xi - c)`` makes the CoM follow the DCM.

With the ZMP held constant over a step ``dt`` the solution is exact:

    c(dt)     = p + (c - p) cosh(omega dt) + (c_dot / omega) sinh(omega dt)
    c_dot(dt) = omega (c - p) sinh(omega dt) + c_dot cosh(omega dt)
    xi(dt)    = p + e^(omega dt) (xi - p)

All functions work on the last axis of size 2 (x, y) and broadcast over leading axes.
"""

from __future__ import annotations

import math

import numpy as np

#: Standard gravity, m/s^2.
GRAVITY_M_S2 = 9.81


def natural_frequency(com_height_m: float, gravity_m_s2: float = GRAVITY_M_S2) -> float:
    """``omega = sqrt(g / z_c)`` in rad/s."""
    if not (com_height_m > 0.0 and gravity_m_s2 > 0.0):
        raise ValueError(f"com height and gravity must be > 0, got {com_height_m}, {gravity_m_s2}")
    return math.sqrt(gravity_m_s2 / com_height_m)


def zmp_from_com(
    com_m: np.ndarray,
    com_acceleration_m_s2: np.ndarray,
    com_height_m: float,
    gravity_m_s2: float = GRAVITY_M_S2,
) -> np.ndarray:
    """``p = c - (z_c / g) c_ddot``."""
    return np.asarray(com_m, dtype=float) - (com_height_m / gravity_m_s2) * np.asarray(
        com_acceleration_m_s2, dtype=float
    )


def com_acceleration(
    com_m: np.ndarray, zmp_m: np.ndarray, com_height_m: float, gravity_m_s2: float = GRAVITY_M_S2
) -> np.ndarray:
    """``c_ddot = (g / z_c) (c - p)``."""
    return (gravity_m_s2 / com_height_m) * (
        np.asarray(com_m, dtype=float) - np.asarray(zmp_m, dtype=float)
    )


def capture_point(
    com_m: np.ndarray,
    com_velocity_m_s: np.ndarray,
    com_height_m: float,
    gravity_m_s2: float = GRAVITY_M_S2,
) -> np.ndarray:
    """The DCM / instantaneous capture point ``xi = c + c_dot / omega``."""
    omega = natural_frequency(com_height_m, gravity_m_s2)
    return np.asarray(com_m, dtype=float) + np.asarray(com_velocity_m_s, dtype=float) / omega


def lipm_step(
    com_m: np.ndarray,
    com_velocity_m_s: np.ndarray,
    zmp_m: np.ndarray,
    dt_s: float,
    omega_rad_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact LIPM state after ``dt_s`` with the ZMP held at ``zmp_m``: ``(com, com_velocity)``."""
    ch, sh = math.cosh(omega_rad_s * dt_s), math.sinh(omega_rad_s * dt_s)
    p = np.asarray(zmp_m, dtype=float)
    e = np.asarray(com_m, dtype=float) - p
    v = np.asarray(com_velocity_m_s, dtype=float)
    return p + e * ch + v * (sh / omega_rad_s), e * (omega_rad_s * sh) + v * ch


def lipm_transition(dt_s: float, omega_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis discrete model ``x' = A x + B p`` for the state ``x = (c, c_dot)`` and a ZMP ``p``
    held over ``dt_s``: ``A`` (2, 2), ``B`` (2,)."""
    ch, sh = math.cosh(omega_rad_s * dt_s), math.sinh(omega_rad_s * dt_s)
    a = np.array([[ch, sh / omega_rad_s], [omega_rad_s * sh, ch]])
    b = np.array([1.0 - ch, -omega_rad_s * sh])
    return a, b


def zmp_from_com_trajectory(
    com_m: np.ndarray,
    time_s: np.ndarray,
    com_height_m: float,
    gravity_m_s2: float = GRAVITY_M_S2,
) -> np.ndarray:
    """ZMP (T, 2) of a sampled CoM trajectory (T, 2) at times (T,), by ``p = c - (z_c/g) c_ddot``
    with the three-point second difference (valid for uneven steps). The two end samples, which
    have no second difference, take their neighbour's acceleration. Needs T >= 3."""
    c = np.asarray(com_m, dtype=float)
    t = np.asarray(time_s, dtype=float)
    if c.ndim != 2 or c.shape[0] < 3 or t.shape != (c.shape[0],):
        raise ValueError(f"need com (T >= 3, d) and time (T,), got {c.shape} and {t.shape}")
    h = np.diff(t)
    if np.any(h <= 0.0):
        raise ValueError("time must be strictly increasing")
    slope = np.diff(c, axis=0) / h[:, None]
    acc = np.empty_like(c)
    acc[1:-1] = 2.0 * np.diff(slope, axis=0) / (h[1:] + h[:-1])[:, None]
    acc[0], acc[-1] = acc[1], acc[-2]
    return zmp_from_com(c, acc, com_height_m, gravity_m_s2)
