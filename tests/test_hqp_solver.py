"""The strict hierarchical QP: priorities, hard limits, degradation, convergence.

Problems are random configurations of pinocchio's sample humanoid and of NAO with random
targets (reachable: taken from another random configuration; or extreme: far away, NaN-free).
The priority checks use an independent formulation: each level solved in the full velocity
space by piqp with the higher levels' rows as equality constraints, no null-space basis.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import piqp
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import LinearConstraint, minimize

from nao_imitation_env.control.scenario import nao_setup, sample_humanoid_setup
from nao_imitation_env.hqp import (
    FrameTask,
    HierarchicalQP,
    HqpError,
    JointPositionLimit,
    JointVelocityLimit,
    KinematicState,
    Level,
    Task,
)
from nao_imitation_env.hqp.stacking import StackedLevel
from nao_imitation_env.hqp.task import BoxConstraint
from nao_imitation_env.hqp.weighted import WeightedQP

DT = 0.02


@pytest.fixture(scope="module")
def sample():
    return sample_humanoid_setup()


@pytest.fixture(scope="module")
def nao():
    return nao_setup()


def random_q(setup, rng, spread=0.3):
    model = setup.model
    v = np.zeros(model.nv)
    v[:6] = rng.uniform(-0.1, 0.1, 6)
    q = pin.integrate(model, setup.q0, v)
    lo = model.lowerPositionLimit[7:] + 0.03
    hi = model.upperPositionLimit[7:] - 0.03
    q[7:] = np.clip(q[7:] + rng.uniform(-spread, spread, model.nq - 7), lo, hi)
    a, b = setup.stack.coupling.idx_q  # a coupled pair starts coupled
    q[b] = q[a]
    return q


def square(centre_xy, half_side_m):
    """(4, 2) corners of an axis-aligned square."""
    return centre_xy + half_side_m * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])


def set_targets_from(setup, q_target, q_now, phase="double"):
    """Targets of every task from the kinematics at ``q_target``; feet fixed where they are."""
    st_ = setup.stack
    now, tgt = KinematicState(setup.model), KinematicState(setup.model)
    now.update(q_now)
    tgt.update(q_target)
    st_.set_support(phase)
    st_.left_foot_fixed.set_target_from_state(now)
    st_.right_foot_fixed.set_target_from_state(now)
    for task in (
        st_.left_foot_swing,
        st_.right_foot_swing,
        st_.base_height,
        st_.base_orientation,
        st_.left_hand,
        st_.right_hand,
        st_.head_orientation,
        st_.com,
    ):
        task.set_target_from_state(tgt)
    st_.joints.set_target(q_target[st_.joints.idx_q])
    st_.posture.set_target(q_target)
    st_.com_polygon.set_vertices(square(now.com_world_m[:2], 0.3 * setup.size_m))


def level_values(setup, levels, q, v):
    """Per level: weighted task residual and inequality violation of velocity ``v`` at ``q``."""
    state = KinematicState(setup.model)
    state.update(q)
    out = []
    for k, level in enumerate(levels):
        cons = [c for c in level.constraints if not (k == 0 and isinstance(c, BoxConstraint))]
        stack = StackedLevel(level.tasks, cons, setup.model.nv, level.name)
        assert stack.evaluate(state, DT)
        res = np.linalg.norm(stack.weight * (stack.jac @ v - stack.rhs))
        cv = stack.con @ v
        viol = np.linalg.norm(np.maximum(np.maximum(stack.lower - cv, cv - stack.upper), 0.0))
        out.append((res, viol))
    return out


def hard_bounds(solver):
    lo = np.full(solver.model.nv, -np.inf)
    hi = np.full(solver.model.nv, np.inf)
    lo[solver.box_indices], hi[solver.box_indices] = solver.box_lower, solver.box_upper
    return lo, hi


def objective(y, p, c):
    return 0.5 * y @ p @ y + c @ y


def reference_lexicographic(setup, levels, q, damping, eps=1e-8):
    """Each level as a QP (piqp, always: no closed form), higher equalities eliminated with a
    null-space basis from numpy's SVD (not the solver's pivoted QR)."""
    model, nv = setup.model, setup.model.nv
    state = KinematicState(model)
    state.update(q)
    solver = HierarchicalQP(model, levels, DT, damping=damping)
    solver.solve(q)
    lo, hi = hard_bounds(solver)
    v = np.clip(np.zeros(nv), lo, hi)
    basis = np.eye(nv)
    in_rows, in_lo, in_hi = [], [], []
    results = []
    for k, level in enumerate(levels):
        cons = [c for c in level.constraints if not (k == 0 and isinstance(c, BoxConstraint))]
        stack = StackedLevel(level.tasks, cons, nv, level.name)
        stack.evaluate(state, DT)
        a = stack.weight[:, None] * stack.jac
        b = stack.weight * stack.rhs
        lam2 = max(eps, (0.0 if k == 0 else (level.damping or damping)) ** 2)
        active = np.isfinite(stack.lower) | np.isfinite(stack.upper)
        c_own, l_own, u_own = stack.con[active], stack.lower[active], stack.upper[active]
        n_z, n_s = basis.shape[1], int(active.sum())
        a_z = a @ basis
        p = np.zeros((n_z + n_s, n_z + n_s))
        p[:n_z, :n_z] = a_z.T @ a_z + lam2 * np.eye(n_z)
        p[n_z:, n_z:] = np.diag(stack.slack_weight[active] ** 2 + eps)
        c = np.zeros(n_z + n_s)
        c[:n_z] = -a_z.T @ (b - a @ v)
        rows = [np.hstack([basis, np.zeros((nv, n_s))])]
        h_l, h_u = [lo - v], [hi - v]
        for r, rl, ru in zip(in_rows, in_lo, in_hi, strict=True):
            rows.append(np.hstack([r @ basis, np.zeros((len(rl), n_s))]))
            h_l.append(rl - r @ v)
            h_u.append(ru - r @ v)
        g = np.vstack(rows)
        h_l, h_u = np.minimum(np.concatenate(h_l), 0.0), np.maximum(np.concatenate(h_u), 0.0)
        keep = (np.abs(g).max(axis=1) > 1e-12) & (np.isfinite(h_l) | np.isfinite(h_u))
        g, h_l, h_u = g[keep], h_l[keep], h_u[keep]
        if n_s:
            g = np.vstack([g, np.hstack([c_own @ basis, -np.eye(n_s)])])
            h_l = np.concatenate([h_l, l_own - c_own @ v])
            h_u = np.concatenate([h_u, u_own - c_own @ v])
        qp = piqp.DenseSolver()
        qp.settings.eps_abs = 1e-10
        qp.settings.eps_rel = 1e-11
        qp.settings.eps_duality_gap_abs = 1e-8  # degenerate levels stall on the gap only
        qp.settings.max_iter = 300
        qp.settings.preconditioner_iter = 0
        qp.setup(p, c, None, None, g, h_l, h_u)
        status = qp.solve()
        x = qp.result.x
        x0 = np.zeros(n_z + n_s)
        if n_s:
            x0[n_z:] = c_own @ v - np.clip(c_own @ v, l_own, u_own)
        usable = status in (piqp.PIQP_SOLVED, piqp.PIQP_MAX_ITER_REACHED) and (
            qp.result.info.primal_res < 1e-8 and objective(x, p, c) <= objective(x0, p, c) + 1e-9
        )
        if not usable:  # piqp stalls on some degenerate levels: a slow, sure solver instead
            x = minimize(
                objective,
                x0,
                args=(p, c),
                jac=lambda y, p_, c_: p_ @ y + c_,
                method="trust-constr",
                constraints=[LinearConstraint(g, h_l, h_u)],
                options={"maxiter": 5000},
            ).x
        v = v + basis @ x[:n_z]
        results.append(np.linalg.norm(a @ v - b))
        if n_s:
            cv = c_own @ v
            in_rows.append(c_own)
            in_lo.append(np.minimum(l_own, cv))
            in_hi.append(np.maximum(u_own, cv))
        _, sv, vt = np.linalg.svd(a_z)
        rank = int(np.sum(sv > 1e-7 * sv[0])) if sv.size and sv[0] > 0 else 0
        basis = basis @ vt[rank:].T
    return results


@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=15, deadline=None)
def test_lower_levels_never_worsen_higher_ones(sample, seed):
    """The full hierarchy keeps every level's residual and violation of the truncated one."""
    rng = np.random.default_rng(seed)
    q = random_q(sample, rng)
    set_targets_from(sample, random_q(sample, rng), q, phase=rng.choice(["double", "left"]))
    levels = sample.stack.levels
    full_v = HierarchicalQP(sample.model, levels, DT).solve(q).v
    full = level_values(sample, levels, q, full_v)
    for k in range(len(levels) - 1):
        part_v = HierarchicalQP(sample.model, levels[: k + 1], DT).solve(q).v
        part = level_values(sample, levels, q, part_v)
        for j in range(k + 1):
            assert full[j][0] <= part[j][0] + 1e-6 * (1 + part[j][0]), (k, j)
            assert full[j][1] <= part[j][1] + 1e-6, (k, j)


@given(seed=st.integers(0, 2**31 - 1), phase=st.sampled_from(["double", "left", "right"]))
@settings(max_examples=10, deadline=None)
def test_nao_lower_levels_never_worsen_higher_ones_at_the_bounds(nao, seed, phase):
    """NAO with a hand and the CoM asked far away: levels end on their bounds (active-set
    solves, warm-started by the previous one), and still no lower level worsens a higher one."""
    rng = np.random.default_rng(seed)
    q = random_q(nao, rng)
    set_targets_from(nao, random_q(nao, rng, spread=0.6), q, phase=phase)
    st_ = nao.stack
    st_.right_hand.set_target_position(st_.right_hand.target.translation + rng.uniform(-1, 1, 3))
    st_.com.set_target(st_.com.target_world_m + rng.uniform(-0.05, 0.05, 2))
    levels = st_.levels
    solver = HierarchicalQP(nao.model, levels, DT)
    solver.solve(q)  # the second solve starts from this one's working sets
    result = solver.solve(q)
    assert "active_set" in [d.method for d in result.levels]
    full = level_values(nao, levels, q, result.v)
    lo, hi = hard_bounds(solver)
    assert np.all((result.v >= lo) & (result.v <= hi)) and np.isfinite(result.v).all()
    for k in range(len(levels) - 1):
        part_v = HierarchicalQP(nao.model, levels[: k + 1], DT).solve(q).v
        part = level_values(nao, levels, q, part_v)
        for j in range(k + 1):
            assert full[j][0] <= part[j][0] + 1e-6 * (1 + part[j][0]), (k, j)
            assert full[j][1] <= part[j][1] + 1e-6, (k, j)


@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=10, deadline=None)
def test_levels_match_an_independent_lexicographic_solve(sample, seed):
    """Residual per level equals that of the v-space reference (equality-constrained piqp)."""
    rng = np.random.default_rng(seed)
    q = random_q(sample, rng)
    set_targets_from(sample, random_q(sample, rng, spread=0.6), q)
    levels = sample.stack.levels[:5]
    result = HierarchicalQP(sample.model, levels, DT).solve(q)
    mine = [res for res, _ in level_values(sample, levels, q, result.v)]
    ref = reference_lexicographic(sample, levels, q, damping=1e-2)
    for k, (a, b) in enumerate(zip(mine, ref, strict=True)):
        assert a == pytest.approx(b, rel=2e-3, abs=1e-5), (k, result.levels[k])


@pytest.mark.parametrize("robot", ["nao", "sample"])
@pytest.mark.parametrize("seed", range(4))
def test_active_set_levels_match_an_independent_lexicographic_solve(robot, seed, nao, sample):
    """Random configurations with a hand target out of reach push joints to their velocity
    and position bounds: levels go to the active-set method, and every level's residual is
    the one of the reference (each level by piqp with tight tolerances)."""
    setup = nao if robot == "nao" else sample
    rng = np.random.default_rng(seed)
    q = random_q(setup, rng)
    set_targets_from(setup, random_q(setup, rng, spread=0.6), q)
    hand = setup.stack.left_hand
    hand.set_target_position(hand.target.translation + rng.uniform(-0.5, 0.5, 3) * setup.size_m)
    levels = setup.stack.levels[:5]
    result = HierarchicalQP(setup.model, levels, DT).solve(q)
    assert "active_set" in [d.method for d in result.levels]
    mine = [res for res, _ in level_values(setup, levels, q, result.v)]
    ref = reference_lexicographic(setup, levels, q, damping=1e-2)
    for k, (a, b) in enumerate(zip(mine, ref, strict=True)):
        assert a == pytest.approx(b, rel=2e-3, abs=1e-5), (k, result.levels[k])


@pytest.mark.parametrize("seed", range(3))
def test_piqp_fallback_gives_the_active_set_optimum(seed, nao):
    """With the active-set method switched off, every level that needs a QP is solved by piqp
    (the fallback path): the same velocity, the same per-level residuals."""
    rng = np.random.default_rng(seed)
    q = random_q(nao, rng)
    set_targets_from(nao, random_q(nao, rng, spread=0.6), q)
    hand = nao.stack.left_hand
    hand.set_target_position(hand.target.translation + rng.uniform(-0.5, 0.5, 3) * nao.size_m)
    levels = nao.stack.levels
    exact = HierarchicalQP(nao.model, levels, DT).solve(q)
    fallback = HierarchicalQP(nao.model, levels, DT, active_set_max_iter=0).solve(q)
    assert "active_set" in [d.method for d in exact.levels]
    assert "qp" in [d.method for d in fallback.levels]
    assert not fallback.degraded
    # Equal to piqp's tolerance (the lowest levels are weakly damped: piqp's small errors
    # there move v by up to ~1e-3 of its size).
    assert np.linalg.norm(fallback.v - exact.v) <= 1e-3 * np.linalg.norm(exact.v)
    for a, b in zip(fallback.levels, exact.levels, strict=True):
        assert a.status == b.status, (a, b)
        assert a.residual == pytest.approx(b.residual, rel=1e-4, abs=1e-6, nan_ok=True), (a, b)


def test_strict_beats_weighted_on_a_conflict(sample):
    """Two levels want the same hand at different places: strict keeps the higher one exactly,
    one weighted QP gives some of it away."""
    model = sample.model
    state = KinematicState(model)
    state.update(sample.q0)
    hand = state.frame_placement(model.getFrameId("larm_effector_body")).translation
    high = FrameTask(model, "larm_effector_body", "position", name="high")
    low = FrameTask(model, "larm_effector_body", "position", name="low")
    high.set_target_position(hand + [0.02, 0.0, 0.0])
    low.set_target_position(hand + [0.0, 0.02, 0.0])
    limits = [JointPositionLimit(model, 0.02), JointVelocityLimit(model)]
    levels = [Level("hard", constraints=limits), Level("high", [high]), Level("low", [low])]
    strict = HierarchicalQP(model, levels, DT).solve(sample.q0)
    weighted = WeightedQP(model, levels, DT, level_weights=[1.0, 1.0, 0.1]).solve(sample.q0)
    jac, rhs = high.compute(state, DT)
    assert np.linalg.norm(jac @ strict.v - rhs) < 1e-4 * np.linalg.norm(rhs)
    assert np.linalg.norm(jac @ weighted.v - rhs) > 1e-2 * np.linalg.norm(rhs)
    assert not strict.degraded and not weighted.degraded


def far_rotation(rng):
    return pin.exp3(rng.uniform(-np.pi, np.pi, 3))


@given(seed=st.integers(0, 2**31 - 1), outside=st.booleans())
@settings(max_examples=25, deadline=None)
def test_hard_limits_hold_for_extreme_targets(nao, seed, outside):
    """Far, contradictory targets: limits, velocity limits and the coupling still hold."""
    rng = np.random.default_rng(seed)
    model, st_ = nao.model, nao.stack
    q = random_q(nao, rng, spread=1.0)
    lo_q, hi_q = model.lowerPositionLimit, model.upperPositionLimit
    margin = st_.position_limit.margin_rad
    if outside:  # some joints start inside the margin band or past the limit itself
        idx = rng.choice(st_.position_limit.idx_q, 4, replace=False)
        q[idx] = np.where(rng.random(4) < 0.5, lo_q[idx] - 0.01, hi_q[idx] - 0.005)
        a, b = st_.coupling.idx_q
        q[b] = q[a]
    set_targets_from(nao, q, q, phase=rng.choice(["double", "left", "right"]))
    st_.left_hand.set_target_position(rng.uniform(-5, 5, 3))
    st_.right_hand.set_target_position(rng.uniform(-5, 5, 3))
    st_.head_orientation.set_target_rotation(far_rotation(rng))
    st_.base_orientation.set_target_rotation(far_rotation(rng))
    st_.base_height.set_target_position(rng.uniform(-2, 2, 3))
    st_.left_foot_swing.set_target(pin.SE3(far_rotation(rng), rng.uniform(-1, 1, 3)))
    st_.com.set_target(rng.uniform(-1, 1, 2))
    st_.joints.set_target(rng.uniform(-10, 10, len(st_.joints.joints)))
    solver = HierarchicalQP(model, st_.levels, DT)
    result = solver.solve(q)
    v, q_next = result.v, result.q_next
    assert np.isfinite(v).all() and np.isfinite(q_next).all()
    vel = st_.velocity_limit
    assert np.all(np.abs(v[vel.indices]) <= vel.v_max + 1e-12)
    pos = st_.position_limit
    qj, qn = q[pos.idx_q], q_next[pos.idx_q]
    inside = (qj >= lo_q[pos.idx_q] + margin) & (qj <= hi_q[pos.idx_q] - margin)
    assert np.all(qn[inside] >= lo_q[pos.idx_q][inside] + margin - 1e-12)
    assert np.all(qn[inside] <= hi_q[pos.idx_q][inside] - margin + 1e-12)
    # A joint outside its band moves back towards it (at most at its velocity limit).
    below = qj < lo_q[pos.idx_q] + margin
    above = qj > hi_q[pos.idx_q] - margin
    assert np.all(qn[below] > qj[below]) and np.all(qn[above] < qj[above])
    a, b = st_.coupling.idx_q  # exact up to piqp's tolerance when the hard level needs a QP
    assert q_next[a] == pytest.approx(q_next[b], abs=1e-8)
    # The support feet do not move (to first order: velocities at their limits make the
    # integrated step drift by (v dt)^2 terms, which the next tick's hard level removes).
    if result.level("hard").status == "solved":
        state = KinematicState(model)
        state.update(q)
        for foot, phase in ((st_.left_foot_fixed, "left"), (st_.right_foot_fixed, "right")):
            if st_.support in ("double", phase):
                jac, rhs = foot.compute(state, DT)
                assert np.linalg.norm(jac @ v - rhs) < 1e-5  # the hard tolerance: 0.2 um per step


def test_infeasible_hard_level_degrades_and_says_so(nao):
    """A support foot 1 m away cannot be reached within the velocity limits."""
    st_ = nao.stack
    q = nao.q0.copy()
    set_targets_from(nao, q, q)
    far = st_.left_foot_fixed.target
    st_.left_foot_fixed.set_target(pin.SE3(far.rotation, far.translation + [1.0, 0.0, 0.0]))
    solver = HierarchicalQP(nao.model, st_.levels, DT)
    result = solver.solve(q)
    hard = result.level("hard")
    assert hard.status == "relaxed" and hard.residual > 1.0
    assert result.degraded and not result.fallback
    lo, hi = hard_bounds(solver)
    assert np.all((result.v >= lo) & (result.v <= hi)) and np.isfinite(result.v).all()
    # It still moves the foot as far as the limits allow, towards the target.
    before, after = KinematicState(nao.model), KinematicState(nao.model)
    before.update(q)
    after.update(result.q_next)
    assert np.linalg.norm(st_.left_foot_fixed.error(after)[:3]) < 1.0 - 1e-3


def test_polygon_out_of_reach_relaxes_the_balance_level(nao):
    st_ = nao.stack
    q = nao.q0.copy()
    set_targets_from(nao, q, q)
    state = KinematicState(nao.model)
    state.update(q)
    com = state.com_world_m[:2]
    st_.com_polygon.set_vertices(square(com + [1.0, 0.0], 0.01))
    result = HierarchicalQP(nao.model, st_.levels, DT).solve(q)
    balance = result.level("balance")
    assert balance.status == "relaxed" and balance.slack_norm > 1.0
    assert balance.method in ("active_set", "qp")
    assert result.degraded and np.isfinite(result.v).all()
    after = KinematicState(nao.model)
    after.update(result.q_next)
    assert np.linalg.norm(after.com_world_m[:2] - com - [1.0, 0.0]) < 1.0  # moved towards it


class SensorTask(Task):
    """A task fed by a sensor reading that can be NaN (as a broken IMU would give)."""

    def __init__(self, nv: int, reading: float) -> None:
        self.reading = reading
        self._jac = np.zeros((1, nv))
        self._jac[0, 0] = 1.0
        super().__init__(1, 1.0, 1.0, "sensor")

    def error(self, state):
        return np.array([self.reading])

    def jacobian(self, state):
        return self._jac


def test_nan_from_a_task_skips_its_level_only(sample):
    st_ = sample.stack
    q = sample.q0.copy()
    set_targets_from(sample, q, q)
    levels = list(st_.levels)
    levels.insert(3, Level("sensor", [SensorTask(sample.model.nv, np.nan)]))
    result = HierarchicalQP(sample.model, levels, DT).solve(q)
    assert result.level("sensor").status == "invalid"
    assert result.degraded and np.isfinite(result.v).all()
    assert result.level("hands_head").status == "solved"


def test_failed_qp_keeps_the_higher_levels_solution(sample):
    """When neither the active-set method (here allowed no iteration) nor piqp (here refusing
    ``max_iter=0``) gives an answer, a level that needs a QP fails: it keeps the solution of
    the levels above (held there for the levels below)."""
    st_ = sample.stack
    q = sample.q0.copy()
    set_targets_from(sample, q, q)
    st_.left_hand.set_target_position(st_.left_hand.target.translation + [0.0, 0.0, 3.0])
    capped = HierarchicalQP(
        sample.model, st_.levels, DT, active_set_max_iter=0, qp_settings={"max_iter": 0}
    )
    result = capped.solve(q)
    hands = result.level("hands_head")
    assert hands.method == "qp" and hands.status == "failed"
    assert result.degraded and not result.fallback and np.isfinite(result.v).all()
    above = HierarchicalQP(sample.model, st_.levels[:3], DT).solve(q)
    got = level_values(sample, st_.levels[:4], q, result.v)
    want = level_values(sample, st_.levels[:4], q, above.v)
    np.testing.assert_allclose(got, want, atol=1e-7)  # levels 0-2 and the failed level 3
    lo, hi = hard_bounds(capped)
    assert np.all((result.v >= lo) & (result.v <= hi))


def test_bad_configuration_raises_and_the_solver_keeps_working(sample):
    st_ = sample.stack
    q = sample.q0.copy()
    set_targets_from(sample, q, q)
    solver = HierarchicalQP(sample.model, st_.levels, DT)
    bad = q.copy()
    bad[10] = np.nan
    with pytest.raises(HqpError, match="non-finite"):
        solver.solve(bad)
    with pytest.raises(HqpError, match="shape"):
        solver.solve(q[:-1])
    result = solver.solve(q)
    assert not result.degraded and np.allclose(result.v, 0.0, atol=1e-9)


@pytest.mark.parametrize("robot", ["nao", "sample"])
def test_iterating_reaches_a_hand_target_while_balance_holds(robot, nao, sample):
    """A reachable hand target (4 cm away) is reached; feet and CoM (higher) never give way."""
    setup = nao if robot == "nao" else sample
    st_ = setup.stack
    q = setup.q0.copy()
    set_targets_from(setup, q, q)
    state = KinematicState(setup.model)
    state.update(q)
    com0 = state.com_world_m[:2].copy()
    target = st_.left_hand.target.translation + 0.12 * setup.size_m * np.array([0.5, 0.2, 0.4])
    st_.left_hand.set_target_position(target)
    solver = HierarchicalQP(setup.model, st_.levels, DT)
    feet_drift = com_drift = 0.0
    for _ in range(150):
        result = solver.solve(q)
        q = result.q_next
        state.update(q)
        feet_drift = max(feet_drift, np.linalg.norm(st_.left_foot_fixed.error(state)[:3]))
        feet_drift = max(feet_drift, np.linalg.norm(st_.right_foot_fixed.error(state)[:3]))
        com_drift = max(com_drift, np.linalg.norm(state.com_world_m[:2] - com0))
    assert np.linalg.norm(st_.left_hand.error(state)) < 1e-4 * setup.size_m
    assert feet_drift < 1e-3 * setup.size_m
    assert com_drift < 1e-3 * setup.size_m
    assert not result.degraded
