"""Self-collision avoidance: the constraint's math, a kinematic scenario, the controller."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from nao_imitation_env.control.controller import Controller, ControllerConfig
from nao_imitation_env.control.offline import retarget_offline
from nao_imitation_env.evaluation.episode import ClosedLoop
from nao_imitation_env.hqp import (
    DampingTask,
    FixedFrameConstraint,
    FrameTask,
    HierarchicalQP,
    JointPositionLimit,
    JointVelocityLimit,
    KinematicState,
    Level,
)
from nao_imitation_env.hqp.self_collision import Capsule, CollisionPoint, SelfCollisionConstraint
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot import constants as nao_c
from nao_imitation_env.robot.collision_shapes import BODY_GEOMS, nao_self_collision

ARM_BODIES = {"LBicep", "LForeArm", "l_wrist", "RBicep", "RForeArm", "r_wrist"}
LEG_TORSO_BODIES = {"LThigh", "LTibia", "RThigh", "RTibia", "torso"}
LEG_CAPSULES = [BODY_GEOMS.index(g) for g in BODY_GEOMS if g != "torso_shape"]


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def random_q(nao: NaoModel, rng: np.random.Generator) -> np.ndarray:
    q = nao.stand_q()
    lo, hi = nao_c.Q_MIN_RAD, nao_c.Q_MAX_RAD
    q[nao.pin_q_idx] = rng.uniform(lo, hi)
    q[:3] += rng.normal(scale=0.05, size=3)
    quat = pin.Quaternion(pin.exp3(rng.normal(scale=0.3, size=3)))
    q[3:7] = quat.coeffs()
    return q


def test_capsules_come_from_the_mujoco_geoms(nao):
    sc = nao_self_collision(nao)
    thigh = sc.capsules[BODY_GEOMS.index("LThigh_shape")]
    # models/nao_v5.xml: LThigh_shape fromto="0 0 -0.02 0 0 -0.08", size 0.03.
    assert thigh.frame == "LThigh" and thigh.radius_m == pytest.approx(0.03)
    ends = sorted([thigh.start_m, thigh.end_m])
    np.testing.assert_allclose(ends, [[0, 0, -0.08], [0, 0, -0.02]], atol=1e-12)
    # The point spheres sit where MuJoCo puts the geoms: check one against MuJoCo's world pose.
    data = mujoco.MjData(nao.mj_model)
    data.qpos[:] = nao.stand_qpos()
    mujoco.mj_forward(nao.mj_model, data)
    state = KinematicState(nao.pin_model)
    state.update(nao.stand_q())
    gid = mujoco.mj_name2id(nao.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "LThigh_shape")
    a = state.frame_placement(state.frame_id("LThigh")).act(np.array(thigh.start_m))
    b = state.frame_placement(state.frame_id("LThigh")).act(np.array(thigh.end_m))
    np.testing.assert_allclose((a + b) / 2, data.geom_xpos[gid], atol=1e-9)


def test_distance_and_gradient_match_finite_differences(nao):
    sc = nao_self_collision(nao, activation_m=np.inf)
    state = KinematicState(nao.pin_model)
    rng = np.random.default_rng(3)
    eps = 1e-6
    checked = 0
    for _ in range(5):
        q = random_q(nao, rng)
        state.update(q)
        d0 = sc.distances_m(state)
        c, lb, ub = sc.compute(state, 0.02)
        assert c.shape == (sc.n_rows, nao.pin_model.nv) and np.all(np.isposinf(ub))
        np.testing.assert_allclose(lb, -sc.gain * d0 / 0.02)
        fd = np.empty_like(c)
        for k in range(nao.pin_model.nv):
            dv = np.zeros(nao.pin_model.nv)
            dv[k] = eps
            state.update(pin.integrate(nao.pin_model, q, dv))
            plus = sc.distances_m(state)
            state.update(pin.integrate(nao.pin_model, q, -dv))
            fd[:, k] = (plus - sc.distances_m(state)) / (2 * eps)
        state.update(q)
        for row in range(sc.n_rows):
            np.testing.assert_allclose(sc.gradient(state, row), c[row], atol=1e-12)
        np.testing.assert_allclose(c, fd, atol=1e-5)
        checked += sc.n_rows
    assert checked >= 300


def test_distance_of_a_point_to_a_capsule_by_hand():
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "free")
    model.addFrame(pin.Frame("w", joint, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    cap = Capsule("w", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), radius_m=0.1)
    pts = [
        CollisionPoint("w", (0.5, 0.0, 0.5), 0.05),  # beside the segment
        CollisionPoint("w", (0.0, 0.0, 1.3), 0.0),  # beyond the end cap
        CollisionPoint("w", (0.0, 0.05, 0.2), 0.0),  # inside
    ]
    sc = SelfCollisionConstraint(model, pts, [cap], margin_m=0.01)
    state = KinematicState(model)
    state.update(pin.neutral(model))
    np.testing.assert_allclose(
        sc.distances_m(state), [0.5 - 0.15 - 0.01, 0.3 - 0.11, 0.05 - 0.11], atol=1e-12
    )
    # Pairs farther than the activation distance always hold; the rest push outwards.
    _, lb, _ = sc.compute(state, 0.02)
    assert np.isneginf(lb[0]) and np.isneginf(lb[1]) and lb[2] > 0


def test_rows_follow_each_state_they_are_read_from(nao):
    """One constraint read from two kinematic states in turn, each moved between reads, gives
    what a new constraint gives at that configuration (it keeps references into each state's
    placements); pairs beyond the activation distance, and only they, have no bound."""
    sc = nao_self_collision(nao)
    states = [KinematicState(nao.pin_model), KinematicState(nao.pin_model)]
    rng = np.random.default_rng(8)
    for _ in range(3):
        for state in states:
            q = random_q(nao, rng)
            state.update(q)
            fresh_state = KinematicState(nao.pin_model)
            fresh_state.update(q)
            fresh = nao_self_collision(nao)
            c, lb, ub = sc.compute(state, 0.02)
            c_new, lb_new, _ = fresh.compute(fresh_state, 0.02)
            np.testing.assert_array_equal(c, c_new)
            np.testing.assert_array_equal(lb, lb_new)
            d = fresh.distances_m(fresh_state)
            np.testing.assert_array_equal(sc.last_distances_m, d)
            far = d > sc.activation_m
            assert np.all(np.isneginf(lb[far])) and np.all(np.isfinite(lb[~far]))
            assert np.all(np.isposinf(ub))


def hand_into_thigh(nao: NaoModel, with_constraint: bool) -> tuple[float, float]:
    """Torso and feet fixed; the left hand is sent to the middle of the left thigh.

    Returns the smallest gap of the left-arm spheres to the left thigh (beyond radii, m) and
    the final hand error (m)."""
    model = nao.pin_model
    sc = nao_self_collision(nao)
    hand = FrameTask(model, "l_hand", "position", name="left_hand")
    levels = [
        Level(
            "hard",
            tasks=[FixedFrameConstraint(model, "torso")],
            constraints=[
                JointPositionLimit(model, margin_rad=0.02),
                JointVelocityLimit(
                    model,
                    joints=list(nao_c.JOINT_NAMES),
                    v_max=nao_c.V_MAX_RAD_S,
                ),
            ],
        ),
        Level("collision", constraints=[sc] if with_constraint else []),
        Level("hand", tasks=[hand], damping=5e-2),
        Level("regularisation", tasks=[DampingTask(model, 1e-2)]),
    ]
    solver = HierarchicalQP(model, levels, dt=0.02)
    q = nao.stand_q()
    solver.state.update(q)
    levels[0].tasks[0].set_target_from_state(solver.state)
    thigh = sc.capsules[BODY_GEOMS.index("LThigh_shape")]
    mid = (np.array(thigh.start_m) + np.array(thigh.end_m)) / 2
    target = solver.state.frame_placement(solver.state.frame_id("LThigh")).act(mid)
    hand.set_target_position(target)
    thigh_rows = [
        r for r, (i, j) in enumerate(sc.pairs) if j == 0 and sc.points[i].frame[0] in "lL"
    ]
    min_gap = np.inf
    for _ in range(100):
        q = solver.solve(q).q_next
        solver.state.update(q)
        gaps = sc.distances_m(solver.state)[thigh_rows] + sc.margin_m
        min_gap = min(min_gap, float(gaps.min()))
    error = np.linalg.norm(solver.state.frame_placement(hand.frame_id).translation - target)
    return min_gap, float(error)


def test_hand_target_inside_the_thigh_stops_outside_it(nao):
    gap_free, err_free = hand_into_thigh(nao, with_constraint=False)
    gap, err = hand_into_thigh(nao, with_constraint=True)
    # Without the constraint the hand gets as near its target as the arm reaches (about 2 cm),
    # its wrist deep inside the thigh.
    assert err_free < 0.03 and gap_free < -0.02
    # With it the arm stops at the margin (10 mm), within 1 mm, and the hand stays farther off.
    assert gap >= 0.01 - 0.001
    assert err > err_free + 0.01


def test_offline_retarget_keeps_arms_off_the_legs(real_takes_dir, nao):
    take = read_mvnx(real_takes_dir / "test_mocap.mvnx")
    # No preroll: the engagement from ``stand`` onto the take's arms is recorded too; it is what
    # brings the arms nearest the legs.
    result = retarget_offline(take, nao_model=nao, preroll_s=0.0)
    sc = nao_self_collision(nao)
    state = KinematicState(nao.pin_model)
    leg_rows = [r for r, (_, j) in enumerate(sc.pairs) if j in LEG_CAPSULES]
    gaps = []
    for qpos in result.qpos:
        state.update(nao.q_from_qpos(qpos))
        gaps.append(sc.distances_m(state)[leg_rows] + sc.margin_m)
    gaps = np.array(gaps)
    # Every arm sphere (elbow, forearm, wrist, hand) stays outside every leg capsule, and the
    # arms do come near them (the constraint was needed).
    assert gaps.min() > 0.0
    assert gaps.min() < 0.03
    assert result.limit_violations == 0


def arm_contacts(model: mujoco.MjModel, data: mujoco.MjData) -> set[tuple[str, str]]:
    """(arm body, leg/torso/other-arm body) pairs in contact now."""
    hits = set()
    for con in data.contact[: data.ncon]:
        b1, b2 = (
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
            for g in (con.geom1, con.geom2)
        )
        if b2 in ARM_BODIES:
            b1, b2 = b2, b1
        other_arm = b2 in ARM_BODIES and b1[0].lower() != b2[0].lower()
        if b1 in ARM_BODIES and (b2 in LEG_TORSO_BODIES or other_arm):
            hits.add((b1, b2))
    return hits


def closed_loop(nao: NaoModel, take, self_collision: bool) -> tuple[set, dict]:
    loop = ClosedLoop(take, 1.0, 0, nao=nao)
    loop.controller = Controller(
        nao,
        ControllerConfig(
            control_rate_hz=loop.config.control_rate_hz,
            safety=loop.config.safety,
            self_collision=self_collision,
        ),
    )
    hits: set = set()
    try:
        loop.reset()
        while not loop.done:
            loop.tick()
            hits |= arm_contacts(loop.sim.model, loop.sim.data)
        return hits, loop.result("test_mocap", "none")
    finally:
        loop.close()


def test_closed_loop_arm_does_not_hit_the_leg(real_takes_dir, nao):
    take = read_mvnx(real_takes_dir / "test_mocap.mvnx")
    hits_free, record_free = closed_loop(nao, take, self_collision=False)
    hits, record = closed_loop(nao, take, self_collision=True)
    # Without the constraint the left arm runs into the body (the wrist into the thigh, or
    # the forearm into the torso, depending on how it approaches the start pose) and the hand
    # is held back; with it, no arm touches the body and the hand follows better.
    assert hits_free, "without the constraint the arm should touch the body on this take"
    assert hits == set()
    assert record["fell"] is False and record["limit_violations"] == 0
    assert record["hand_error_mm"] < 25.0
    assert record["hand_error_mm"] < record_free["hand_error_mm"]
