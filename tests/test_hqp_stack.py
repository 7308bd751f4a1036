"""The imitation stack of DESIGN.md on NAO, end to end through the scripted stepping motion.

Levels: hard (limits with margin, velocity limits, HipYawPitch coupling, support feet fixed in
6-D), balance (CoM in the shrunk support polygon and at its reference), feet/base, hands/head,
joint tracking, regularisation. Ten seconds at 50 Hz: double support, CoM over the left foot,
right foot lifted and put down, the same on the other side, back to the middle, while the hands
loop, the head turns, the base bobs and the joint targets sway.
"""

from __future__ import annotations

import numpy as np
import pytest

from nao_imitation_env.control.scenario import ScriptedMotion, nao_setup, sample_humanoid_setup
from nao_imitation_env.hqp import HierarchicalQP, KinematicState

DT = 0.02


def run(setup, seconds: float, stepping: bool = True):
    st_ = setup.stack
    solver = HierarchicalQP(setup.model, st_.levels, DT)
    motion = ScriptedMotion(setup, stepping=stepping)
    q = setup.q0.copy()
    after = KinematicState(setup.model)
    log = {
        "phase": [],
        "q": [],
        "v": [],
        "stance_err_m": [],
        "hand_err_m": [],
        "com_margin_m": [],
        "swing_z_m": [],
        "statuses": [],
    }
    for i in range(int(round(seconds / DT))):
        phase = motion.apply(i * DT)
        result = solver.solve(q)
        q = result.q_next
        after.update(q)
        stance = [
            np.linalg.norm(task.error(after)[:3])
            for task, side in ((st_.left_foot_fixed, "left"), (st_.right_foot_fixed, "right"))
            if phase in ("double", side)
        ]
        swing = [
            after.frame_placement(task.frame_id).translation[2]
            for task, side in ((st_.left_foot_fixed, "left"), (st_.right_foot_fixed, "right"))
            if phase not in ("double", side)
        ]
        log["phase"].append(phase)
        log["q"].append(q.copy())
        log["v"].append(result.v.copy())
        log["stance_err_m"].append(max(stance))
        hands = (st_.left_hand.error(after), st_.right_hand.error(after))
        log["hand_err_m"].append(max(np.linalg.norm(e) for e in hands))
        log["com_margin_m"].append(st_.com_polygon.signed_distance_m(after.com_world_m[:2]))
        log["swing_z_m"].append(swing[0] if swing else 0.0)
        log["statuses"].append({d.name: d.status for d in result.levels})
    return {k: np.array(v) if k not in ("statuses", "phase") else v for k, v in log.items()}


@pytest.fixture(scope="module")
def nao_run():
    setup = nao_setup()
    return setup, run(setup, seconds=10.0)


def test_no_joint_ever_leaves_its_limits(nao_run):
    setup, log = nao_run
    st_ = setup.stack
    pos, vel = st_.position_limit, st_.velocity_limit
    q_j = log["q"][:, pos.idx_q]
    lower = setup.model.lowerPositionLimit[pos.idx_q] + pos.margin_rad
    upper = setup.model.upperPositionLimit[pos.idx_q] - pos.margin_rad
    assert np.all(q_j >= lower - 1e-12) and np.all(q_j <= upper + 1e-12)
    assert np.all(np.abs(log["v"][:, vel.indices]) <= vel.v_max + 1e-12)
    a, b = st_.coupling.idx_q
    np.testing.assert_allclose(log["q"][:, a], log["q"][:, b], atol=1e-9)


def test_support_feet_stay_put_and_the_swing_foot_lifts(nao_run):
    setup, log = nao_run
    assert log["stance_err_m"].max() < 1e-3  # the 1 mm, in every support tick
    single = np.array([p != "double" for p in log["phase"]])
    assert single.any() and (~single).any()
    lift = 0.1 * setup.size_m
    assert log["swing_z_m"][single].max() > 0.9 * lift
    assert np.all(log["swing_z_m"][~single] == 0.0)


def test_com_stays_inside_the_shrunk_support_polygon(nao_run):
    _, log = nao_run
    # The polygon is already shrunk by 5 mm; the CoM stays inside it every tick.
    assert log["com_margin_m"].min() > 0.0


def test_hands_follow_their_targets_and_no_level_degrades(nao_run):
    _, log = nao_run
    assert np.mean(log["hand_err_m"]) < 3e-3
    assert np.percentile(log["hand_err_m"], 95) < 1.5e-2
    bad = [s for s in log["statuses"] if {"relaxed", "failed", "invalid"} & set(s.values())]
    assert not bad, bad[:3]


def test_the_same_stack_runs_on_another_humanoid():
    """Nothing in the stack is NAO-specific: pinocchio's sample humanoid, first step."""
    setup = sample_humanoid_setup()
    log = run(setup, seconds=4.0)
    assert log["stance_err_m"].max() < 1e-3 * setup.size_m
    assert log["com_margin_m"].min() > 0.0
    assert np.mean(log["hand_err_m"]) < 3e-3 * setup.size_m
