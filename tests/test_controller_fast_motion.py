"""The controller's balance settings under fast motion: the CoM reference is low-passed, not
followed with its own speed, so a take played faster is carried by the balance.

Real components: the LIPM balance filter, and a real take (bending_down) in closed loop in
MuJoCo with the analytic controller.
"""

from __future__ import annotations

import numpy as np
import pytest

from nao_imitation_env.balance import (
    BalanceFilter,
    BalanceFilterConfig,
    SupportPhase,
    SupportPolygon,
)
from nao_imitation_env.control.controller import ControllerConfig, closed_loop_balance_config
from nao_imitation_env.evaluation.episode import run_episode
from nao_imitation_env.retarget.geometry import smoothstep

DT_S = 0.02
DOUBLE = SupportPolygon.from_feet(
    SupportPhase.DOUBLE, np.array([0.0, 0.05, 0.0]), np.array([0.0, -0.05, 0.0]), frame="support"
)


def bend_reference(duration_s: float, amplitude_m: float = 0.05) -> np.ndarray:
    """(N, 2) a forward CoM excursion and back over ``duration_s`` (smoothstep out, hold a
    quarter, smoothstep back), then 1 s at rest: the shape of a bend."""
    t = np.arange(0.0, duration_s + 1.0, DT_S)
    q = duration_s / 4.0
    x = amplitude_m * np.array(
        [smoothstep(s, 0.0, 1.5 * q) - smoothstep(s, 2.5 * q, 4.0 * q) for s in t]
    )
    return np.stack([x, np.zeros_like(x)], axis=1)


def peak_com_speed_m_s(config: BalanceFilterConfig, reference: np.ndarray) -> float:
    filt = BalanceFilter(config)
    filt.reset(reference[0])
    outs = [filt.step(r, DOUBLE, DT_S) for r in reference]
    assert all(DOUBLE.contains(o.zmp_m) for o in outs)
    return max(float(np.linalg.norm(o.com_velocity_m_s)) for o in outs)


def test_controller_default_is_the_closed_loop_balance_config():
    config = ControllerConfig()
    assert config.balance == closed_loop_balance_config()
    assert not config.balance.velocity_feedforward


def test_a_faster_bend_speeds_the_com_up_less_than_the_reference():
    """Playing the same bend 2x faster doubles the reference's speed; the planned CoM's peak
    speed grows by clearly less (the reactive law low-passes it): about 15 %, where with the
    reference-velocity feedforward it grew by about half."""
    slow, fast = bend_reference(1.2), bend_reference(0.6)
    closed_loop = closed_loop_balance_config()
    ratio = peak_com_speed_m_s(closed_loop, fast) / peak_com_speed_m_s(closed_loop, slow)
    feedforward = BalanceFilterConfig(
        velocity_feedforward=True, tracking_frequency_rad_s=closed_loop.tracking_frequency_rad_s
    )
    ratio_ff = peak_com_speed_m_s(feedforward, fast) / peak_com_speed_m_s(feedforward, slow)
    assert ratio < 1.3
    assert ratio < ratio_ff - 0.2


def test_slow_reference_is_still_followed_to_rest():
    """No feedforward does not mean a lasting offset: a slow move ends on its reference."""
    ref = bend_reference(4.0)
    ref[len(ref) // 2 :] = ref[len(ref) // 2]  # go out and stay
    filt = BalanceFilter(closed_loop_balance_config())
    filt.reset(ref[0])
    out = [filt.step(r, DOUBLE, DT_S) for r in ref][-1]
    np.testing.assert_allclose(out.com_m, ref[-1], atol=1e-3)


def test_fast_bend_does_not_tip_the_robot(real_takes_dir):
    """bending_down (hips flexed to about 36 deg) at 1.5x tipped the robot over its toes with
    the reference-velocity feedforward (torso over 50 deg at 1.6 s)."""
    take = real_takes_dir / "bending_down.mvnx"
    if not take.exists():
        pytest.skip(f"{take} is not there")
    tilts = []
    record = run_episode(
        take, speed=1.5, seed=0, on_tick=lambda loop: tilts.append(loop.truth.torso_tilt_rad)
    )
    assert not record["fell"], record["fall_reason"]
    assert np.degrees(max(tilts)) < 40.0
    assert record["hand_error_mm"] < 25.0
