"""Support phases from foot heights / MVN contacts, with hysteresis; the lift-off gate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao_imitation_env.balance import (
    BalanceInputError,
    LiftOffGate,
    SupportPhase,
    SupportPhaseConfig,
    SupportPhaseDetector,
    SupportPolygon,
    detect_support_phases,
)
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.segments import segment_index

L_ANKLE, L_BALL = segment_index("LeftFoot"), segment_index("LeftToe")
R_ANKLE, R_BALL = segment_index("RightFoot"), segment_index("RightToe")
RAISE_S = 0.15  # time to lift a foot to its height, and to lower it again


def raised_cosine(t: np.ndarray, start: float, end: float, height: float) -> np.ndarray:
    """0 before start, smooth rise to ``height`` over RAISE_S, hold, smooth fall ending at end."""
    up = np.clip((t - start) / RAISE_S, 0.0, 1.0)
    down = np.clip((end - t) / RAISE_S, 0.0, 1.0)
    return height * 0.5 * (1.0 - np.cos(math.pi * np.minimum(up, down)))


def synthetic_take(rate_hz, lifts, duration_s, floor_z=0.1):
    """Feet of a person standing at ``floor_z`` (MVN-like heights: ankle 8 cm, ball 2 cm above it)
    who lifts feet as listed: (foot "left"/"right", start_s, end_s, height_m)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    pos = np.zeros((t.size, 23, 3))
    for ankle, ball, y in ((L_ANKLE, L_BALL, 0.1), (R_ANKLE, R_BALL, -0.1)):
        pos[:, ankle] = [0.0, y, floor_z + 0.08]
        pos[:, ball] = [0.15, y, floor_z + 0.02]
    for foot, start, end, height in lifts:
        dz = raised_cosine(t, start, end, height)
        for seg in (L_ANKLE, L_BALL) if foot == "left" else (R_ANKLE, R_BALL):
            pos[:, seg, 2] += dz
    return t, pos


def runs(phases: np.ndarray) -> tuple[list[int], list[int]]:
    """Run-length encoding: the sequence of phases and the index where each run starts."""
    starts = [0] + [k for k in range(1, len(phases)) if phases[k] != phases[k - 1]]
    return [int(phases[k]) for k in starts], starts


LIFTS = [("right", 1.0, 2.2, 0.08), ("left", 3.0, 4.0, 0.05), ("right", 5.0, 5.6, 0.04)]
EXPECTED = [SupportPhase.DOUBLE, SupportPhase.LEFT, SupportPhase.DOUBLE, SupportPhase.RIGHT,
            SupportPhase.DOUBLE, SupportPhase.LEFT, SupportPhase.DOUBLE]  # fmt: skip


def check_transition_times(t, starts, slack_s=0.0):
    cfg = SupportPhaseConfig()
    for i, (_, start, end, _) in enumerate(LIFTS):
        lift_t, land_t = t[starts[2 * i + 1]], t[starts[2 * i + 2]]
        # Lift-off is seen after the foot starts to rise, within the rise and the dwell.
        assert start < lift_t <= start + RAISE_S + cfg.dwell_s + 0.02 + slack_s
        # Touch-down is seen once the foot has settled: its speed over the window and the dwell.
        assert end - RAISE_S / 2 < land_t <= end + cfg.dwell_s + cfg.speed_window_s + slack_s


@pytest.mark.parametrize("rate_hz", [60, 240])
def test_phases_of_a_clean_synthetic_take(rate_hz):
    t, pos = synthetic_take(rate_hz, LIFTS, 6.5)
    phases = detect_support_phases(t, pos)
    sequence, starts = runs(phases)
    assert sequence == EXPECTED
    check_transition_times(t, starts)


@pytest.mark.parametrize("rate_hz", [60, 240])
def test_jitter_does_not_flip_the_phase(rate_hz):
    t, pos = synthetic_take(rate_hz, LIFTS, 6.5)
    rng = np.random.default_rng(3)
    feet = [L_ANKLE, L_BALL, R_ANKLE, R_BALL]
    # Sensor noise on every foot point, 3 mm RMS...
    pos[:, feet, 2] += rng.normal(0.0, 0.003, (t.size, 4))
    # ...and glitches shorter than the dwell time: 4 cm spikes of one sample and 35 ms bursts,
    # on either foot, while standing and while a foot is up.
    for start in np.arange(0.3, 6.3, 0.45):
        k = int(start * rate_hz)
        foot = feet[int(rng.integers(0, 4))]
        pos[k, foot, 2] += 0.04
        burst = slice(k + rate_hz // 10, k + rate_hz // 10 + max(1, int(0.035 * rate_hz)))
        pos[burst, foot, 2] += 0.025 * (1 if rng.random() < 0.5 else -1)
    phases = detect_support_phases(t, pos)
    sequence, starts = runs(phases)
    assert sequence == EXPECTED
    # A glitch right at a transition delays it by up to its length plus the speed window.
    check_transition_times(t, starts, slack_s=0.035 + SupportPhaseConfig().speed_window_s)


def test_slow_floor_drift_is_followed_only_when_enabled():
    t, pos = synthetic_take(60, [], 20.0)
    pos[:, [L_ANKLE, L_BALL, R_ANKLE, R_BALL], 2] += (0.002 * t)[:, None]  # 4 cm in 20 s
    assert set(detect_support_phases(t, pos)) == {SupportPhase.DOUBLE}
    frozen = SupportPhaseConfig(floor_tracking_s=None)
    assert SupportPhase.DOUBLE in detect_support_phases(t, pos, config=frozen)
    assert len(set(detect_support_phases(t, pos, config=frozen))) == 1  # both feet "lift"
    # With tracking a real lift is still seen during the drift.
    t, pos = synthetic_take(60, [("left", 10.0, 11.0, 0.06)], 20.0)
    pos[:, [L_ANKLE, L_BALL, R_ANKLE, R_BALL], 2] += (0.002 * t)[:, None]
    assert runs(detect_support_phases(t, pos))[0] == [0, 2, 0]


def test_heel_off_keeps_the_foot_down():
    t, pos = synthetic_take(60, [], 3.0)
    pos[:, R_ANKLE, 2] += raised_cosine(t, 1.0, 2.5, 0.06)  # heel rises, ball stays down
    assert set(detect_support_phases(t, pos)) == {SupportPhase.DOUBLE}


def test_both_feet_up_holds_the_phase():
    t, pos = synthetic_take(60, [("right", 1.0, 3.0, 0.08), ("left", 1.5, 2.0, 0.05)], 3.5)
    detector = SupportPhaseDetector()
    phases, airborne = [], []
    for k in range(t.size):
        phases.append(detector.update(t[k], pos[k]))
        airborne.append(detector.airborne)
    assert runs(np.array(phases))[0] == [0, 1, 0]  # the jump in the middle changes nothing
    assert any(airborne)


def test_contacts_decide_when_present():
    t, pos = synthetic_take(60, [], 4.0)  # heights say: both feet down
    contacts = np.ones((t.size, 4), dtype=bool)
    contacts[(t >= 1.0) & (t < 2.0), 2:] = False  # right heel and toe off: left support
    contacts[(t >= 2.5) & (t < 3.5), 0] = False  # left heel off only: toe still down
    contacts[int(0.5 * 60), 0:2] = False  # a one-sample flicker of the left foot
    contacts[int(3.7 * 60), 2:] = False
    phases = detect_support_phases(t, pos, contacts)
    sequence, starts = runs(phases)
    assert sequence == [0, 1, 0]
    assert 1.0 < t[starts[1]] <= 1.0 + 0.05 + 1 / 60 + 1e-9
    detector = SupportPhaseDetector()
    detector.update(0.0, pos[0], contacts[0])
    assert detector.source == "contacts"
    with pytest.raises(BalanceInputError, match="foot_contacts"):
        detector.update(0.1, pos[1], np.ones(3))


def test_bad_frames_are_ignored_and_said_so():
    t, pos = synthetic_take(60, [("right", 1.0, 2.0, 0.08)], 3.0)
    pos[70:73, R_BALL] = np.nan  # while the right foot is up
    detector = SupportPhaseDetector()
    phases = []
    for k in range(t.size):
        phases.append(detector.update(t[k], pos[k]))
        if 70 <= k < 73:
            assert detector.rejected
    assert runs(np.array(phases))[0] == [0, 1, 0]
    # Time going backwards is a rejected frame too; bad shapes are errors.
    assert detector.update(t[5], pos[5]) == SupportPhase.DOUBLE and detector.rejected
    with pytest.raises(BalanceInputError, match="23, 3"):
        detector.update(10.0, pos[0, :20])
    with pytest.raises(BalanceInputError, match="land_height_m < lift_height_m"):
        SupportPhaseConfig(land_height_m=0.04)


def test_given_floor_heights_skip_calibration():
    t, pos = synthetic_take(60, [("left", 0.0, 1.0, 0.05)], 1.5)  # starts with a foot rising
    floor = np.array([0.18, 0.12, 0.18, 0.12])
    phases = detect_support_phases(t, pos, floor_z_m=floor)
    assert runs(phases)[0] == [0, 2, 0]
    detector = SupportPhaseDetector()
    detector.update(0.0, pos[0])
    assert not detector.calibrated  # still measuring its floor during the first 0.1 s


def test_real_takes_stand_in_double_support(real_takes):
    # The shared takes never lift a foot (SOURCES.md); their foot jitter must not flip anything.
    for path in real_takes:
        take = read_mvnx(path)
        if take.times.shape[0] < 10:
            continue
        phases = detect_support_phases(take.times, take.positions, take.foot_contacts)
        assert set(phases.tolist()) == {SupportPhase.DOUBLE}, path.name


# -- lift-off gate ------------------------------------------------------------------------------
LEFT_SOLE = SupportPolygon.from_foot("left", np.array([0.0, 0.05, 0.0]))
RIGHT_SOLE = SupportPolygon.from_foot("right", np.array([0.0, -0.05, 0.0]))
OVER_LEFT = LEFT_SOLE.centroid_m
OVER_RIGHT = RIGHT_SOLE.centroid_m


def test_gate_waits_for_the_com_over_the_stance_foot():
    gate = LiftOffGate(margin_m=0.02)
    middle = np.array([0.03, 0.0])
    decision = gate.update(SupportPhase.LEFT, middle, LEFT_SOLE, RIGHT_SOLE)
    assert decision.phase == SupportPhase.DOUBLE and decision.waiting
    assert decision.com_target == SupportPhase.LEFT
    # Over the sole but only 1 cm from its inner edge (y = 0.012): still not deep enough.
    near_edge = np.array([0.03, 0.022])
    assert LEFT_SOLE.contains(near_edge)
    assert gate.update(SupportPhase.LEFT, near_edge, LEFT_SOLE, RIGHT_SOLE).waiting
    # CoM deep enough but the DCM still heading out (a moving CoM): wait.
    decision = gate.update(
        SupportPhase.LEFT, OVER_LEFT, LEFT_SOLE, RIGHT_SOLE, dcm_m=np.array([0.03, 0.0])
    )
    assert decision.waiting
    decision = gate.update(SupportPhase.LEFT, OVER_LEFT, LEFT_SOLE, RIGHT_SOLE, dcm_m=OVER_LEFT)
    assert decision == type(decision)(SupportPhase.LEFT)
    assert gate.phase == SupportPhase.LEFT


def test_gate_lands_before_switching_feet():
    gate = LiftOffGate(margin_m=0.02, touchdown_height_m=0.002)
    gate.reset(SupportPhase.LEFT)
    # The human jumps straight to the other foot: the robot's right foot must land first.
    d = gate.update(SupportPhase.RIGHT, OVER_LEFT, LEFT_SOLE, RIGHT_SOLE, swing_foot_height_m=0.01)
    assert d.phase == SupportPhase.LEFT and d.landing
    d = gate.update(SupportPhase.RIGHT, OVER_LEFT, LEFT_SOLE, RIGHT_SOLE, swing_foot_height_m=0.0)
    assert d.phase == SupportPhase.DOUBLE and d.waiting and d.com_target == SupportPhase.RIGHT
    d = gate.update(SupportPhase.RIGHT, OVER_RIGHT, LEFT_SOLE, RIGHT_SOLE)
    assert d.phase == SupportPhase.RIGHT and not d.waiting
    # Back to double support: at once (no swing height given).
    assert gate.update(SupportPhase.DOUBLE, OVER_RIGHT, LEFT_SOLE, RIGHT_SOLE).phase == 0
    with pytest.raises(BalanceInputError):
        LiftOffGate(margin_m=-1.0)
