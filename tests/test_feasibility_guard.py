"""Fast single-leg motion in closed loop: the feasibility guard keeps NAO up and says what it gave
up; and the guard's own rules (bounded swing, put-down, reach cone) on their own."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import PROJECT_ROOT

from nao_imitation_env.balance.support_polygon import SupportPolygon
from nao_imitation_env.control.feasibility import FeasibilityConfig, SwingGuard
from nao_imitation_env.evaluation.episode import ClosedLoop
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.robot import NaoModel

DEMO = PROJECT_ROOT / "mocap" / "demo"


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def play(nao: NaoModel, stem: str, speed: float, seed: int = 0):
    """Run the bundled take; return the loop and the per-tick soles (T, 2, 3) and foot forces."""
    loop = ClosedLoop(read_mvnx(DEMO / f"{stem}.mvnx"), speed, seed, nao=nao)
    loop.reset()
    soles, forces = [], []
    while not loop.done:
        truth = loop.tick()
        soles.append(truth.sole_world_m.copy())
        forces.append(truth.foot_force_n.copy())
    return loop, np.array(soles), np.array(forces)


@pytest.mark.parametrize("stem", ["kick_fast", "knee_raise_fast"])
def test_a_fast_single_leg_motion_is_done_as_far_as_it_is_feasible(nao, stem):
    loop, soles, forces = play(nao, stem, 1.0)
    record = loop.result(stem, "none")
    assert not record["fell"], record["fall_reason"]
    assert record["limit_violations"] == 0
    # The left (stance) foot stays where it stood (the kick's sole turns a little as the leg
    # swings back down: about 5 mm at the sole's centre).
    assert record["stance_slip_mm"] < 6.0
    # The right foot follows the human up, as far as the guard lets it (the human's ankle goes
    # to hip height; NAO's foot rises several centimetres), and comes back down on the floor.
    assert soles[:, 1, 2].max() > 0.06
    assert np.all(np.abs(soles[-1, :, 2]) < 0.005) and np.all(forces[-1] > 5.0)
    # The guard acted and says so.
    assert record["guard_events"] >= 1 and record["swing_limited_s"] > 0.1
    assert record["foot_error_mm"] is not None


def test_a_kick_twice_as_fast_as_a_person_ends_with_the_foot_down_and_the_robot_standing(nao):
    loop, soles, forces = play(nao, "kick_fast", 2.0, seed=1)
    record = loop.result("kick_fast", "none")
    assert not record["fell"], record["fall_reason"]
    assert record["limit_violations"] == 0
    # Standing on both feet at the end of the settle time, both loaded, torso upright.
    assert np.all(np.abs(soles[-1, :, 2]) < 0.005) and np.all(forces[-1] > 5.0)
    assert math.degrees(loop.truth.torso_tilt_rad) < 15.0
    assert record["guard_events"] >= 1 and record["swing_limited_s"] > 0.0


def test_a_slow_single_leg_stance_is_left_alone(nao):
    loop, _, _ = play(nao, "single_leg_stance_left", 1.0)
    record = loop.result("single_leg_stance_left", "none")
    assert not record["fell"]
    assert record["guard_events"] == 0 and record["swing_limited_s"] == 0.0
    assert record["foot_error_mm"] < 5.0


# -- the guard's rules on their own ------------------------------------------------------------
DT = 0.02


def started_guard(config: FeasibilityConfig | None = None) -> SwingGuard:
    guard = SwingGuard(config or FeasibilityConfig(), DT)
    guard.begin(pin.SE3(np.eye(3), np.array([0.0, -0.05, 0.0])))
    return guard


def test_the_swing_target_moves_within_its_speed_and_acceleration_bounds():
    cfg = FeasibilityConfig()
    guard = started_guard(cfg)
    far = np.array([0.1, -0.05, 0.15])  # where a person's foot already is
    path = [guard.target(far, margin_m=0.05, tilt_excess_rad=0.0).copy() for _ in range(40)]
    path = np.array([[0.0, -0.05, 0.0], *path])
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / DT
    assert speed.max() <= cfg.swing_speed_m_s + 1e-9
    assert np.abs(np.diff(speed)).max() / DT <= cfg.swing_accel_m_s2 + 1e-6
    assert speed[0] < 0.2  # it starts at rest, not with a snap to the human's foot
    np.testing.assert_allclose(path[-1], far, atol=2e-3)  # and gets there


def test_the_swing_is_held_at_the_edge_and_put_down_beyond_it():
    cfg = FeasibilityConfig()
    guard = started_guard(cfg)
    for _ in range(10):
        guard.target(np.array([0.05, -0.05, 0.1]), margin_m=0.05, tilt_excess_rad=0.0)
    up = guard.position_m.copy()
    # At the stop margin the target slows to a halt.
    for _ in range(20):
        guard.target(np.array([0.1, -0.05, 0.2]), margin_m=cfg.stop_margin_m, tilt_excess_rad=0.0)
    held = guard.position_m.copy()
    guard.target(np.array([0.1, -0.05, 0.2]), margin_m=cfg.stop_margin_m, tilt_excess_rad=0.0)
    assert np.linalg.norm(guard.position_m - held) < 1e-9 and guard.limited
    assert held[2] > up[2]  # it had moved on while it could
    # Beyond the down margin the foot goes back to where it lifted, and the guard says so.
    for _ in range(60):
        guard.target(np.array([0.1, -0.05, 0.2]), margin_m=-0.05, tilt_excess_rad=0.0)
        guard.account(guard.limited)
        if guard.is_down():
            break
    assert guard.putting_down and guard.is_down()
    np.testing.assert_allclose(guard.position_m, [0.0, -0.05, 0.0], atol=3e-3)
    assert guard.guard_events == 1 and guard.swing_limited_s > 0.0
    # Once down it stays down until the capture point has been back inside for recover_s.
    sole = SupportPolygon.from_foot("left", np.zeros(3), frame="world")
    centre = sole.centroid_m
    ticks = [guard.lift_allowed(sole, centre) for _ in range(round(cfg.recover_s / DT))]
    assert not any(ticks[:-1]) and ticks[-1]


def test_a_foot_coming_down_waits_above_the_floor_while_it_moves_sideways():
    cfg = FeasibilityConfig()
    floor = np.array([0.0, -0.05, 0.0])

    def landing(sideways_m_s: float) -> tuple[int, list[float], bool]:
        """Ticks to the floor from 30 mm up, the target heights, and the ticks limited."""
        guard = started_guard(cfg)
        for _ in range(15):
            guard.target(np.array([0.0, -0.05, 0.03]), margin_m=0.05, tilt_excess_rad=0.0)
        heights, limited = [], 0
        for tick in range(1, 60):
            guard.target(floor, 0.05, 0.0, swing_speed_m_s=sideways_m_s)
            heights.append(float(guard.position_m[2]))
            limited += guard.limited
            if not guard.is_airborne():
                return tick, heights, limited
        raise AssertionError("never landed")

    still_ticks, still, still_limited = landing(0.0)
    moving_ticks, moving, moving_limited = landing(0.3)
    # Moving sideways, it holds at the hover height for land_wait_s, then lands anyway.
    hold = round(cfg.land_wait_s / DT)
    assert moving.count(cfg.land_hover_m) == hold
    assert moving_ticks >= hold + 3  # came down to it, held, and on to the floor
    assert min(still) < cfg.land_hover_m and still_ticks < moving_ticks
    assert moving_limited >= still_limited + hold  # the wait counts as swing_limited_s
    # Below the speed bound it is not held at all.
    assert landing(0.9 * cfg.land_speed_m_s)[0] == still_ticks


def test_the_swing_slows_and_holds_as_the_measured_cop_nears_the_sole_edge():
    cfg = FeasibilityConfig()
    guard = SwingGuard(cfg, DT)
    free, stop = cfg.cop_free_margin_m, cfg.cop_stop_margin_m
    assert guard.factor(0.05, free) == 1.0 and guard.factor(0.05, None) == 1.0
    assert guard.factor(0.05, stop) == 0.0 and guard.factor(0.05, stop - 0.01) == 0.0
    assert guard.factor(0.05, 0.5 * (free + stop)) == pytest.approx(0.5)
    # The smaller of the capture point's and the centre of pressure's factors.
    dcm_half = 0.5 * (cfg.free_margin_m + cfg.stop_margin_m)
    assert guard.factor(dcm_half, free) == pytest.approx(0.5)
    assert guard.factor(None, stop) == 0.0


def test_a_tilting_robot_puts_the_foot_down():
    guard = started_guard()
    guard.target(np.array([0.0, -0.05, 0.1]), margin_m=0.05, tilt_excess_rad=math.radians(12))
    assert guard.putting_down


def test_a_target_above_what_the_upright_leg_reaches_is_lowered_into_its_cone():
    cfg = FeasibilityConfig()
    guard = SwingGuard(cfg, DT)
    hip = np.array([0.0, -0.05, 0.2])
    kick = np.array([0.2, -0.05, 0.22])  # a person's kick: the foot above the hip
    low = guard.reachable(kick, hip)
    d = low - hip
    assert math.atan2(math.hypot(d[0], d[1]), -d[2]) == pytest.approx(cfg.swing_elevation_max_rad)
    assert np.linalg.norm(d) <= cfg.swing_reach_m + 1e-12 and d[0] > 0 and guard.lowered
    # A target below the hip inside the cone is the human's, unchanged.
    step = np.array([0.03, -0.05, 0.03])
    np.testing.assert_allclose(guard.reachable(step, hip), step, atol=1e-12)
    assert not guard.lowered


def test_the_orientation_box_bounds_the_torso_tilt_yaw_and_turning_rate(nao):
    from nao_imitation_env.hqp.state import KinematicState
    from nao_imitation_env.hqp.tilt_box import TiltBoxConstraint

    model = nao.pin_model
    box = TiltBoxConstraint(model, "torso", max_rad=0.1, max_yaw_rad=0.05, max_rate_rad_s=1.0)
    state = KinematicState(model)
    state.update(nao.stand_q())
    jac, lb, ub = box.compute(state, DT)
    assert np.all(np.isinf(lb)) and np.all(np.isinf(ub))  # disabled: always holds
    box.enabled = True
    upright = state.frame_placement(box.frame_id).rotation
    box.set_target_rotation(upright)
    jac, lb, ub = box.compute(state, DT)
    np.testing.assert_allclose(jac, state.frame_jacobian(box.frame_id)[3:])
    np.testing.assert_allclose([lb, ub], [[-1.0] * 3, [1.0] * 3])  # inside: the rate binds
    # Target pitched 0.3 rad: the torso, 0.2 rad outside the box, must turn back at the bounded
    # rate and may not turn away.
    box.set_target_rotation(pin.utils.rpyToMatrix(0.0, 0.3, 0.0) @ upright)
    _, lb, ub = box.compute(state, DT)
    assert lb[1] == pytest.approx(1.0) and ub[1] == pytest.approx(1.0)
    # Yawed 0.06 rad (just outside the 0.05 box): back by 0.01 rad within the step, at most.
    box.set_target_rotation(pin.utils.rpyToMatrix(0.0, 0.0, 0.06) @ upright)
    _, lb, ub = box.compute(state, DT)
    assert lb[2] == pytest.approx(0.01 / DT) and ub[2] == pytest.approx(1.0)
    np.testing.assert_allclose([lb[:2], ub[:2]], [[-1.0, -1.0], [1.0, 1.0]], atol=1e-9)


@pytest.mark.parametrize("command", ["run", "evaluate"])
def test_a_negative_settle_time_is_refused_on_the_command_line(command, tmp_path):
    import subprocess
    import sys

    args = [sys.executable, "-m", "nao_imitation_env.cli", command, str(DEMO / "stamp.mvnx")]
    args += ["--settle", "-1"] + (["--out", str(tmp_path)] if command == "evaluate" else [])
    result = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "--settle -1.0: must be a number of seconds >= 0" in result.stderr + result.stdout
    assert "Traceback" not in result.stderr
