"""LIPM relations on analytic trajectories, the exact step, and the preview gains."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_imitation_env.balance import (
    capture_point,
    com_acceleration,
    natural_frequency,
    zmp_from_com,
    zmp_from_com_trajectory,
)
from nao_imitation_env.balance.lipm import lipm_step, lipm_transition
from nao_imitation_env.balance.preview import preview_gains

Z_C = 0.26
G = 9.81
OMEGA = math.sqrt(G / Z_C)


def test_natural_frequency():
    assert natural_frequency(Z_C) == pytest.approx(OMEGA)
    assert natural_frequency(0.25, 10.0) == pytest.approx(math.sqrt(40.0))
    with pytest.raises(ValueError):
        natural_frequency(0.0)


def test_zmp_of_a_sinusoid():
    # c = A sin(w t)  =>  c_ddot = -w^2 c  =>  p = c (1 + z_c w^2 / g): the ZMP swings wider
    # than the CoM, in phase, the faster the sway.
    t = np.linspace(0.0, 2.0, 401)
    amp, w = 0.03, 2.0 * math.pi * 0.8
    com = np.stack([amp * np.sin(w * t), 0.5 * amp * np.cos(w * t)], axis=1)
    acc = -(w**2) * com
    expected = com * (1.0 + Z_C * w**2 / G)
    np.testing.assert_allclose(zmp_from_com(com, acc, Z_C, G), expected, atol=1e-15)
    np.testing.assert_allclose(com_acceleration(com, expected, Z_C, G), acc, atol=1e-12)
    # Sampled trajectory: the second difference is accurate to O(dt^2).
    sampled = zmp_from_com_trajectory(com, t, Z_C, G)
    dt = t[1] - t[0]
    bound = amp * (Z_C / G) * w**4 * dt**2 / 12.0 * 1.01
    assert np.max(np.abs(sampled[1:-1] - expected[1:-1])) <= bound
    # Uneven steps h1, h2: the three-point formula is first order, error (h2 - h1) / 3 * jerk.
    uneven = np.sort(np.concatenate([t, t[:-1] + 0.3 * dt]))
    com_u = np.stack([amp * np.sin(w * uneven), 0.5 * amp * np.cos(w * uneven)], axis=1)
    exp_u = com_u * (1.0 + Z_C * w**2 / G)
    err = np.abs(zmp_from_com_trajectory(com_u, uneven, Z_C, G)[1:-1] - exp_u[1:-1])
    assert np.max(err) <= (Z_C / G) * (0.4 * dt / 3.0) * amp * w**3 * 1.05
    with pytest.raises(ValueError):
        zmp_from_com_trajectory(com[:2], t[:2], Z_C)
    with pytest.raises(ValueError):
        zmp_from_com_trajectory(com, t[::-1], Z_C)


def test_constant_acceleration_has_a_constant_offset_zmp():
    t = np.linspace(0.0, 1.0, 51)
    com = np.stack([0.5 * 0.4 * t**2, np.zeros_like(t)], axis=1)
    zmp = zmp_from_com_trajectory(com, t, Z_C, G)
    np.testing.assert_allclose(zmp[:, 0], com[:, 0] - Z_C / G * 0.4, atol=1e-12)


def rk4(com, vel, zmp, dt, steps):
    """Reference integration of c_ddot = omega^2 (c - p)."""
    h = dt / steps
    x = np.concatenate([com, vel])

    def f(x):
        return np.concatenate([x[2:], OMEGA**2 * (x[:2] - zmp)])

    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:2], x[2:]


@pytest.mark.parametrize("dt", [0.01, 0.02, 0.1])
def test_exact_step_matches_integration(dt):
    com, vel, zmp = np.array([0.02, -0.01]), np.array([0.1, 0.05]), np.array([-0.01, 0.03])
    c1, v1 = lipm_step(com, vel, zmp, dt, OMEGA)
    c_ref, v_ref = rk4(com, vel, zmp, dt, 2000)
    np.testing.assert_allclose(c1, c_ref, atol=1e-12)
    np.testing.assert_allclose(v1, v_ref, atol=1e-11)
    a, b = lipm_transition(dt, OMEGA)
    np.testing.assert_allclose(a @ np.array([com[0], vel[0]]) + b * zmp[0], [c1[0], v1[0]])


def test_dcm_diverges_from_the_zmp_and_the_com_follows_it():
    com, vel = np.array([0.0, 0.0]), np.array([0.12, -0.06])
    xi = capture_point(com, vel, Z_C, G)
    np.testing.assert_allclose(xi, com + vel / OMEGA)
    # ZMP on the DCM: the DCM stays put and the CoM converges to it.
    c, v = com, vel
    for _ in range(100):
        c, v = lipm_step(c, v, xi, 0.02, OMEGA)
        np.testing.assert_allclose(capture_point(c, v, Z_C, G), xi, atol=1e-12)
    np.testing.assert_allclose(c, xi, atol=1e-6)
    # ZMP elsewhere: xi(t) - p = e^(omega t) (xi(0) - p).
    p = np.array([0.005, 0.0])
    c1, v1 = lipm_step(com, vel, p, 0.3, OMEGA)
    np.testing.assert_allclose(capture_point(c1, v1, Z_C, G) - p, math.exp(OMEGA * 0.3) * (xi - p))


@pytest.mark.parametrize("dt", [0.01, 0.02])
def test_preview_gains_hold_a_standing_com_and_anticipate(dt):
    n = round(0.6 / dt)
    gains = preview_gains(dt, OMEGA, n, 0.1, 10.0)
    assert gains.horizon == n
    # At rest on the reference, all references equal: the ZMP stays under the CoM.
    assert gains.state_gain[0] + gains.reference_gain.sum() == pytest.approx(1.0, abs=1e-9)
    # A reference step 0.1 s ahead in +x moves the ZMP back now (to push the CoM forward).
    refs = np.zeros(n + 1)
    refs[round(0.1 / dt) :] = 0.05
    p0 = gains.state_gain @ np.zeros(2) + gains.reference_gain @ refs
    assert p0 < 0.0
    with pytest.raises(ValueError):
        preview_gains(dt, OMEGA, 0, 0.1, 10.0)
