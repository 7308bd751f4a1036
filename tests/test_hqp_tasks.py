"""HQP tasks and constraints: Jacobians against finite differences, signs and gains, bad input.

Finite differences move the configuration along the tangent space with ``pin.integrate`` (the
same convention as the solver's step), on NAO (``models/nao_v5.xml``) and on pinocchio's
sample humanoid, at random configurations.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nao_imitation_env.control.scenario import nao_setup, sample_humanoid_setup
from nao_imitation_env.hqp import (
    ComPolygonConstraint,
    ComTask,
    DampingTask,
    FixedFrameConstraint,
    FrameTask,
    HqpError,
    InvalidTargetError,
    JointCoupling,
    JointPositionLimit,
    JointTask,
    JointVelocityLimit,
    KinematicState,
    PostureTask,
    UnknownFrameError,
    UnknownJointError,
    halfspaces_from_vertices,
)

EPS = 1e-6
DT = 0.02


@pytest.fixture(scope="module", params=["nao", "sample_humanoid"])
def setup(request):
    return nao_setup() if request.param == "nao" else sample_humanoid_setup()


def random_q(setup, rng: np.random.Generator, spread: float = 0.3) -> np.ndarray:
    """Standing pose with every 1-DoF joint moved at random (within limits), base moved too."""
    model = setup.model
    q = setup.q0.copy()
    v = np.zeros(model.nv)
    v[:6] = rng.uniform(-0.2, 0.2, 6)
    q = pin.integrate(model, q, v)
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    q[7:] = np.clip(q[7:] + rng.uniform(-spread, spread, model.nq - 7), lo, hi)
    return q


def fd_error_jacobian(model, q, error_fn) -> np.ndarray:
    """Central differences of ``error_fn`` along each tangent direction: approximates -J."""
    state = KinematicState(model)
    cols = []
    for k in range(model.nv):
        dv = np.zeros(model.nv)
        dv[k] = EPS
        state.update(pin.integrate(model, q, dv))
        plus = np.array(error_fn(state))
        state.update(pin.integrate(model, q, -dv))
        minus = np.array(error_fn(state))
        cols.append((plus - minus) / (2 * EPS))
    return np.column_stack(cols)


def assert_task_jacobian(setup, task, q) -> None:
    """``d error / dt = -J v``, checked where the error is zero (target = current value)."""
    state = KinematicState(setup.model)
    state.update(q)
    jac = np.array(task.jacobian(state))
    fd = -fd_error_jacobian(setup.model, q, task.error)
    assert jac.shape == (task.n_rows, setup.model.nv)
    np.testing.assert_allclose(jac, fd, atol=1e-6 * max(1.0, np.abs(jac).max()))


@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=6, deadline=None)
def test_frame_task_jacobians_match_finite_differences(setup, seed):
    rng = np.random.default_rng(seed)
    q = random_q(setup, rng)
    state = KinematicState(setup.model)
    state.update(q)
    st_ = setup.stack
    for frame_task in (st_.left_hand, st_.head_orientation, st_.base_height):
        frame = frame_task.frame
        for mode in ("pose", "position", "orientation"):
            task = FrameTask(setup.model, frame, mode)
            task.set_target_from_state(state)
            assert_task_jacobian(setup, task, q)
    fixed = FixedFrameConstraint(setup.model, st_.left_foot_fixed.frame)
    fixed.set_target_from_state(state)
    assert_task_jacobian(setup, fixed, q)


@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=6, deadline=None)
def test_com_and_joint_task_jacobians_match_finite_differences(setup, seed):
    rng = np.random.default_rng(seed)
    q = random_q(setup, rng)
    state = KinematicState(setup.model)
    state.update(q)
    for axes in ("xy", "xyz"):
        com = ComTask(axes)
        com.set_target_from_state(state)
        assert_task_jacobian(setup, com, q)
    joints = setup.stack.joints
    task = JointTask(setup.model, joints.joints)
    task.set_target(q[task.idx_q])
    assert_task_jacobian(setup, task, q)
    posture = PostureTask(setup.model)
    posture.set_target(q)
    assert_task_jacobian(setup, posture, q)
    a, b = setup.stack.coupling.joints
    coupling = JointCoupling(setup.model, a, b)
    # Its error is q_b - q_a, zero or not: the Jacobian is exact everywhere.
    assert_task_jacobian(setup, coupling, q)


@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=6, deadline=None)
def test_constraint_rows_match_finite_differences(setup, seed):
    """For ``C v <= ub`` with ``ub = (b - g(q)) / dt``: ``C = dg/dq``, so ``d ub = -C dq / dt``."""
    rng = np.random.default_rng(seed)
    q = random_q(setup, rng)
    model = setup.model
    state = KinematicState(model)
    state.update(q)
    polygon = ComPolygonConstraint(max_halfspaces=6)
    com = state.com_world_m[:2]
    square = com + 0.05 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
    polygon.set_vertices(square)
    mat, lower, upper = polygon.compute(state, DT)
    assert np.all(np.isneginf(lower)) and np.all(np.isposinf(upper[4:]))  # 4 edges + padding
    fd = fd_error_jacobian(model, q, lambda s: polygon.compute(s, DT)[2][:4] * DT)
    np.testing.assert_allclose(mat[:4], -fd, atol=1e-6)
    np.testing.assert_array_equal(mat[4:], 0.0)

    limit = JointPositionLimit(model, margin_rad=0.01)
    _, _, upper = limit.compute(state, DT)
    fd = fd_error_jacobian(model, q, lambda s: limit.compute(s, DT)[2] * DT)
    np.testing.assert_allclose(limit.compute(state, DT)[0], -fd, atol=1e-6)
    assert upper.shape == (len(limit.joints),)


def test_frame_task_step_removes_the_gain_fraction_of_the_error(setup):
    """One least-squares step ``v = J^+ e`` leaves ``(1 - gain)`` of a small error."""
    rng = np.random.default_rng(3)
    q = random_q(setup, rng)
    state = KinematicState(setup.model)
    state.update(q)
    for gain in (1.0, 0.5):
        task = FrameTask(setup.model, setup.stack.left_hand.frame, "pose", gain=gain)
        offset = pin.exp6(rng.uniform(-1e-3, 1e-3, 6))
        task.set_target(state.frame_placement(task.frame_id) * offset)
        err0 = task.error(state)
        jac, rhs = task.compute(state, DT)
        v = np.linalg.lstsq(jac, rhs, rcond=None)[0]
        after = KinematicState(setup.model)
        after.update(pin.integrate(setup.model, q, v * DT))
        tol = 1e-3 * np.abs(err0).max()
        np.testing.assert_allclose(task.error(after), (1 - gain) * err0, atol=tol)


def test_frame_task_compute_reads_each_state_it_is_given(setup):
    """``compute`` is ``(J, gain * error / dt)`` at the state passed, for tasks read from two
    states in turn, each moved between reads (a task keeps a reference into each state's
    placements): ``J`` the frame's Jacobian there, ``error = (p* - p, log3(R* R^T))``."""
    rng = np.random.default_rng(12)
    model = setup.model
    frame = setup.stack.left_hand.frame
    target = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    modes = ("pose", "position", "orientation")
    tasks = [FrameTask(model, frame, mode, gain=0.5) for mode in modes]
    tasks.append(FixedFrameConstraint(model, frame, gain=0.5))
    rows = (slice(0, 6), slice(0, 3), slice(3, 6), slice(0, 6))
    for task in tasks:
        task.set_target(target)
    states = [KinematicState(model), KinematicState(model)]
    for _ in range(3):
        for state in states:
            q = random_q(setup, rng)
            state.update(q)
            fresh = KinematicState(model)
            fresh.update(q)
            placement = fresh.frame_placement(tasks[0].frame_id)
            error = np.concatenate(
                [
                    target.translation - placement.translation,
                    pin.log3((target * placement.inverse()).rotation),
                ]
            )
            jac_frame = fresh.frame_jacobian(tasks[0].frame_id)
            for task, r in zip(tasks, rows, strict=True):
                jac, rhs = task.compute(state, DT)
                np.testing.assert_array_equal(jac, jac_frame[r])
                np.testing.assert_allclose(rhs, 0.5 / DT * error[r], rtol=1e-12, atol=1e-9)
                np.testing.assert_allclose(task.error(state), error[r], rtol=1e-12, atol=1e-11)


def test_joint_task_is_least_squares_on_next_angles():
    """``J v = e`` with gain 1 lands exactly on q_des (the corrected thesis eq. 4.33)."""
    setup = sample_humanoid_setup()
    model = setup.model
    names = ["larm_elbow_joint", "rleg_elbow_joint"]
    task = JointTask(model, names, weight=[1.0, 0.3])
    state = KinematicState(model)
    state.update(setup.q0)
    q_des = setup.q0[task.idx_q] + np.array([0.1, -0.05])
    task.set_target(q_des)
    jac, rhs = task.compute(state, DT)
    v = jac.T @ rhs  # the rows select distinct velocity entries
    q_next = pin.integrate(model, setup.q0, v * DT)
    np.testing.assert_allclose(q_next[task.idx_q], q_des, atol=1e-12)
    np.testing.assert_array_equal(task.weight, [1.0, 0.3])


def test_joint_limits_bound_the_next_configuration():
    setup = sample_humanoid_setup()
    model = setup.model
    state = KinematicState(model)
    q = setup.q0.copy()
    state.update(q)
    pos = JointPositionLimit(model, margin_rad=0.05)
    lo, hi = pos.bounds(state, DT)
    q_lo = q[pos.idx_q] + lo * DT
    q_hi = q[pos.idx_q] + hi * DT
    np.testing.assert_allclose(q_lo, model.lowerPositionLimit[pos.idx_q] + 0.05)
    np.testing.assert_allclose(q_hi, model.upperPositionLimit[pos.idx_q] - 0.05)
    vel = JointVelocityLimit(model, scale=0.5)
    lo, hi = vel.bounds(state, DT)
    np.testing.assert_allclose(hi, 0.5 * model.velocityLimit[vel.indices])
    np.testing.assert_allclose(lo, -hi)
    # The free-flyer is not a 1-DoF joint: no bound on the base velocity.
    assert set(pos.indices) == set(vel.indices) and min(pos.indices) == 6


def test_damping_task_penalises_the_whole_velocity():
    model = sample_humanoid_setup().model
    task = DampingTask(model, weight=0.1)
    state = KinematicState(model)
    state.update(pin.neutral(model))
    jac, rhs = task.compute(state, DT)
    np.testing.assert_array_equal(jac, np.eye(model.nv))
    np.testing.assert_array_equal(rhs, 0.0)


def test_polygon_halfspaces_contain_their_hull_and_shrink_by_the_margin():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.1, 0.1, (12, 2))
    a, b = halfspaces_from_vertices(points)
    assert np.all(a @ points.T <= b[:, None] + 1e-12)  # every point inside or on an edge
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0)
    a2, b2 = halfspaces_from_vertices(points, margin_m=0.01)
    np.testing.assert_allclose(b - b2, 0.01)
    polygon = ComPolygonConstraint()
    polygon.set_vertices(np.array([[0.0, 0.0], [0.2, 0.0], [0.2, 0.1], [0.0, 0.1]]))
    assert polygon.signed_distance_m(np.array([0.1, 0.05])) == pytest.approx(0.05)
    assert polygon.signed_distance_m(np.array([0.3, 0.05])) == pytest.approx(-0.1)


def test_polygon_set_again_from_the_same_vertices_keeps_its_halfspaces():
    square = np.array([[0.0, 0.0], [0.2, 0.0], [0.2, 0.1], [0.0, 0.1]])
    polygon = ComPolygonConstraint()
    polygon.set_vertices(square, margin_m=0.01)
    a, b = polygon.halfspaces
    polygon.set_vertices(square.copy(), margin_m=0.01)  # a double-support tick: same support
    np.testing.assert_array_equal(polygon.halfspaces[1], b)
    polygon.set_vertices(square, margin_m=0.02)  # a new margin is a new polygon
    np.testing.assert_allclose(polygon.halfspaces[1], b - 0.01)
    polygon.set_vertices(square + [0.05, 0.0], margin_m=0.02)  # so are new points
    assert polygon.signed_distance_m(np.array([0.15, 0.05])) == pytest.approx(0.03)
    # Half-spaces set directly replace the vertices' polygon; setting those vertices again
    # brings it back.
    polygon.set_halfspaces(np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]]), np.ones(3))
    polygon.set_vertices(square, margin_m=0.01)
    np.testing.assert_array_equal(polygon.halfspaces[0], a)
    np.testing.assert_array_equal(polygon.halfspaces[1], b)
    with pytest.raises(InvalidTargetError, match="finite"):
        polygon.set_vertices(np.where(square == 0.2, np.nan, square), margin_m=0.01)
    np.testing.assert_array_equal(polygon.halfspaces[1], b)  # the old polygon is kept


@pytest.mark.parametrize(
    "bad",
    [np.array([0.0, np.nan, 0.0]), np.array([np.inf, 0.0, 0.0]), np.zeros(2)],
    ids=["nan", "inf", "shape"],
)
def test_bad_targets_raise_and_keep_the_old_target(bad):
    model = sample_humanoid_setup().model
    task = FrameTask(model, "larm_effector_body", "position")
    task.set_target_position(np.array([0.1, 0.2, 0.3]))
    with pytest.raises(InvalidTargetError, match="target position"):
        task.set_target_position(bad)
    np.testing.assert_array_equal(task.target.translation, [0.1, 0.2, 0.3])


def test_bad_configuration_and_names_raise_clear_errors():
    model = sample_humanoid_setup().model
    with pytest.raises(UnknownFrameError, match="no_such_frame"):
        FrameTask(model, "no_such_frame")
    with pytest.raises(UnknownJointError, match="no_such_joint"):
        JointTask(model, ["no_such_joint"])
    with pytest.raises(UnknownJointError, match="1-DoF"):
        JointTask(model, ["root_joint"])
    with pytest.raises(HqpError, match="gain"):
        ComTask(gain=1.5)
    with pytest.raises(HqpError, match="weight"):
        ComTask(weight=[1.0, -1.0])
    with pytest.raises(InvalidTargetError, match="rotation matrix"):
        FrameTask(model, "head2_body", "orientation").set_target_rotation(2 * np.eye(3))
    with pytest.raises(InvalidTargetError, match="no polygon"):
        ComPolygonConstraint().set_vertices(np.array([[0, 0], [0.01, 0], [0, 0.01]]), 0.05)
    with pytest.raises(HqpError, match="margin"):
        JointPositionLimit(model, margin_rad=4.0)
    state = KinematicState(model)
    bad_q = pin.neutral(model)
    bad_q[9] = np.nan
    with pytest.raises(HqpError, match="non-finite"):
        state.update(bad_q)


def test_state_updated_back_and_forth_matches_a_fresh_one(setup):
    """An update with the previous configuration keeps the kinematics; a new one recomputes
    them (placements, Jacobians and the CoM agree with a fresh state's)."""
    rng = np.random.default_rng(5)
    q_a, q_b = random_q(setup, rng), random_q(setup, rng)
    state = KinematicState(setup.model)
    fid = setup.model.nframes - 1
    for q in (q_a, q_a, q_b, q_b, q_a):
        state.update(q.copy())
        fresh = KinematicState(setup.model)
        fresh.update(q)
        np.testing.assert_array_equal(
            state.frame_placement(fid).homogeneous, fresh.frame_placement(fid).homogeneous
        )
        np.testing.assert_array_equal(state.frame_jacobian(fid), fresh.frame_jacobian(fid))
        np.testing.assert_array_equal(state.com_world_m, fresh.com_world_m)
        np.testing.assert_array_equal(state.com_jacobian, fresh.com_jacobian)
