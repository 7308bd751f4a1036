"""The primal active-set method of the level QPs, against piqp on the same problems.

Random strictly convex QPs shaped like a hierarchy level: a few hundred rows of box bounds on
the variables, general rows (inherited inequalities) and soft rows with a slack, ``z = 0``
feasible for the hard rows, and an unconstrained minimiser far enough out that several rows
bind. The reference is piqp with tight tolerances on the same problem in ``x = [z; s]``.
"""

from __future__ import annotations

import numpy as np
import piqp
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nao_imitation_env.hqp.active_set import solve_active_set


def random_level_qp(rng, n, n_hard, n_soft, pull):
    """``(H, g, G, lower, upper, soft_inv)``: n variables, box rows on all of them, ``n_hard``
    general hard rows, ``n_soft`` soft rows; some bounds one-sided, some equal to 0."""
    a = rng.standard_normal((n + 3, n))
    h_mat = a.T @ a + 1e-3 * np.eye(n)
    z_free = pull * rng.standard_normal(n)  # the unconstrained minimiser
    g = -h_mat @ z_free
    rows = np.vstack([np.eye(n), rng.standard_normal((n_hard + n_soft, n))])
    m = len(rows)
    lower = -rng.uniform(0.0, 1.0, m)
    upper = rng.uniform(0.0, 1.0, m)
    hard = slice(0, n + n_hard)
    lower[hard][rng.random(n + n_hard) < 0.15] = 0.0  # tight at z = 0 (degenerate starts)
    one_sided = rng.random(m)
    upper[one_sided < 0.2] = np.inf
    lower[one_sided > 0.8] = -np.inf
    soft_inv = np.zeros(m)
    if n_soft:
        soft = slice(n + n_hard, m)
        # Soft rows need not hold at z = 0: shift some of them past it.
        shift = rng.uniform(0.0, 0.5, n_soft) * (rng.random(n_soft) < 0.4)
        lower[soft] += shift
        upper[soft] = np.maximum(upper[soft] + shift, lower[soft])
        soft_inv[soft] = 1.0 / rng.choice([1e2, 1e4, 1e8], n_soft)
    return h_mat, g, rows, lower, upper, soft_inv


def piqp_reference(h_mat, g, rows, lower, upper, soft_inv):
    """z of the same QP over ``x = [z; s]`` by piqp, tight tolerances."""
    n, m = h_mat.shape[0], rows.shape[0]
    soft = np.flatnonzero(soft_inv > 0)
    n_x = n + len(soft)
    p_mat = np.zeros((n_x, n_x))
    p_mat[:n, :n] = h_mat
    p_mat[n:, n:] = np.diag(1.0 / soft_inv[soft])
    g_mat = np.zeros((m, n_x))
    g_mat[:, :n] = rows
    g_mat[soft, n + np.arange(len(soft))] = -1.0
    solver = piqp.DenseSolver()
    solver.settings.eps_abs = 1e-11
    solver.settings.eps_rel = 1e-12
    solver.settings.eps_duality_gap_abs = 1e-12
    solver.settings.eps_duality_gap_rel = 1e-12
    solver.settings.max_iter = 500
    solver.setup(p_mat, np.concatenate([g, np.zeros(len(soft))]), None, None, g_mat, lower, upper)
    status = solver.solve()
    assert status == piqp.PIQP_SOLVED
    return np.array(solver.result.x[:n])


def objective(h_mat, g, rows, lower, upper, soft_inv, z):
    """Objective with the slacks eliminated: soft rows cost rho * dist(G z, [l, u])^2 / 2."""
    r = rows @ z
    gap = np.where(soft_inv > 0, r - np.clip(r, lower, upper), 0.0)
    rho = np.divide(1.0, soft_inv, out=np.zeros_like(soft_inv), where=soft_inv > 0)
    return 0.5 * z @ h_mat @ z + g @ z + 0.5 * np.sum(rho * gap**2)


def hard_violation(rows, lower, upper, soft_inv, z):
    r = rows @ z
    v = np.maximum(np.maximum(lower - r, r - upper), 0.0)
    return float(v[soft_inv == 0].max(initial=0.0))


@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 18),
    n_hard=st.integers(0, 12),
    n_soft=st.integers(0, 8),
    pull=st.sampled_from([0.5, 2.0, 10.0]),
)
@settings(max_examples=150, deadline=None)
def test_cold_start_matches_piqp(seed, n, n_hard, n_soft, pull):
    rng = np.random.default_rng(seed)
    qp = random_level_qp(rng, n, n_hard, n_soft, pull)
    sol = solve_active_set(*qp, max_iter=200)
    assert sol is not None
    ref = piqp_reference(*qp)
    assert hard_violation(*qp[2:], sol.z) <= 1e-9
    f_mine, f_ref = objective(*qp, sol.z), objective(*qp, ref)
    assert f_mine <= f_ref + 1e-8 * (1.0 + abs(f_ref))
    # Strictly convex: one minimiser.
    np.testing.assert_allclose(sol.z, ref, atol=1e-5 * (1.0 + np.abs(ref).max()))
    # The working set is where the solution sits: each row at the bound its side names.
    r = qp[2] @ sol.z
    at = np.where(sol.sides > 0, qp[4][sol.active], qp[3][sol.active])
    slack = qp[5][sol.active] != 0
    np.testing.assert_allclose(r[sol.active][~slack], at[~slack], atol=1e-9)


@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 18), n_soft=st.integers(0, 6))
@settings(max_examples=80, deadline=None)
def test_warm_starts_give_the_same_optimum(seed, n, n_soft):
    """The right working set is verified in one linear solve; a wrong or stale one (rows
    removed, others added, sides flipped) still ends at the optimum."""
    rng = np.random.default_rng(seed)
    qp = random_level_qp(rng, n, 6, n_soft, 3.0)
    cold = solve_active_set(*qp, max_iter=200)
    assert cold is not None
    exact = solve_active_set(*qp, guess=(cold.active, cold.sides), max_iter=200)
    assert exact is not None
    if len(cold.active):
        assert exact.iterations == 1
    # (The cold start moves bounds met at z = 0 out by ~1e-11 against degenerate vertices;
    # at an ill-conditioned vertex that shifts the point by up to a few 1e-9.)
    np.testing.assert_allclose(exact.z, cold.z, atol=1e-7 * (1.0 + np.abs(cold.z).max()))
    m = qp[2].shape[0]
    wrong_idx = rng.choice(m, size=min(m, rng.integers(1, 6)), replace=False)
    wrong = (wrong_idx, rng.choice([-1, 1], size=len(wrong_idx)))
    warm = solve_active_set(*qp, guess=wrong, max_iter=200)
    assert warm is not None
    np.testing.assert_allclose(warm.z, cold.z, atol=1e-7 * (1.0 + np.abs(cold.z).max()))


def test_inside_minimiser_needs_no_working_set():
    rng = np.random.default_rng(3)
    h_mat, g, rows, lower, upper, soft_inv = random_level_qp(rng, 6, 4, 0, 0.0)
    lower[:], upper[:] = -1.0, 1.0  # z = 0 is the minimiser, well inside
    sol = solve_active_set(h_mat, g, rows, lower, upper, soft_inv)
    assert sol is not None and len(sol.active) == 0 and sol.iterations == 1
    np.testing.assert_allclose(sol.z, 0.0, atol=1e-12)


def test_soft_row_out_of_reach_takes_the_least_squares_slack():
    """One variable, hard box [-1, 1], a soft row asking z >= 3 with rho = 100 and an
    objective pulling to 0: the optimum sits at the box (z = 1), not at the soft bound."""
    sol = solve_active_set(
        np.array([[1.0]]),
        np.array([0.0]),
        np.array([[1.0], [1.0]]),
        np.array([-1.0, 3.0]),
        np.array([1.0, np.inf]),
        np.array([0.0, 1e-2]),
    )
    assert sol is not None
    assert sol.z[0] == pytest.approx(1.0, abs=1e-12)
    assert set(zip(sol.active.tolist(), sol.sides.tolist(), strict=True)) == {(0, 1), (1, -1)}


def test_gives_up_after_max_iter():
    rng = np.random.default_rng(7)
    qp = random_level_qp(rng, 10, 8, 0, 10.0)
    full = solve_active_set(*qp, max_iter=200)
    assert full is not None and full.iterations > 2
    assert solve_active_set(*qp, max_iter=1) is None


def test_mismatched_shapes_are_refused():
    """The compiled routine checks shapes before touching memory."""
    h_mat, g, rows, lower, upper, soft_inv = random_level_qp(np.random.default_rng(0), 5, 2, 1, 1.0)
    with pytest.raises(ValueError, match="rows has shape"):
        solve_active_set(h_mat, g, rows[:, :4], lower, upper, soft_inv)
    with pytest.raises(ValueError, match="must have shape"):
        solve_active_set(h_mat, g, rows, lower[:-1], upper, soft_inv)
    with pytest.raises(ValueError, match="h_mat"):
        solve_active_set(h_mat[:4], g, rows, lower, upper, soft_inv)


def test_guess_naming_missing_rows_is_skipped():
    """Entries of a warm start outside the rows (a row gone since the last tick) are ignored."""
    qp = random_level_qp(np.random.default_rng(1), 6, 3, 2, 4.0)
    cold = solve_active_set(*qp, max_iter=200)
    m = qp[2].shape[0]
    guess = (np.append(cold.active, [m, m + 7, -1]), np.append(cold.sides, [1, -1, 1]))
    warm = solve_active_set(*qp, guess=guess, max_iter=200)
    np.testing.assert_allclose(warm.z, cold.z, atol=1e-9)


def test_guess_sides_not_matching_its_rows_are_refused():
    """A warm start's sides are read per guessed row: fewer sides than rows would read past
    the array in the compiled loop."""
    h_mat, g, rows, lower, upper, soft_inv = random_level_qp(np.random.default_rng(0), 5, 2, 1, 1.0)
    with pytest.raises(ValueError, match="guess"):
        solve_active_set(h_mat, g, rows, lower, upper, soft_inv, guess=(np.arange(4), [1]))
    with pytest.raises(ValueError, match="guess"):
        solve_active_set(h_mat, g, rows, lower, upper, soft_inv, guess=([0, 9], [1, -1, 1]))


def test_degenerate_shapes():
    """One variable, no rows, a row of zeros, every row an equality at 0, duplicate and
    out-of-range guesses: each gives the verified optimum (H = 1, g = -2: z* = 2 if free)."""
    h_mat, g = np.array([[1.0]]), np.array([-2.0])
    free = solve_active_set(h_mat, g, np.zeros((0, 1)), np.zeros(0), np.zeros(0), np.zeros(0))
    assert free is not None and free.z[0] == pytest.approx(2.0) and len(free.active) == 0
    zero_row = solve_active_set(h_mat, g, np.zeros((1, 1)), [-1.0], [1.0], [0.0])
    assert zero_row is not None and zero_row.z[0] == pytest.approx(2.0)
    rows = np.array([[1.0], [2.0], [-1.0]])
    pinned = solve_active_set(h_mat, g, rows, np.zeros(3), np.zeros(3), np.zeros(3))
    assert pinned is not None and abs(pinned.z[0]) <= 1e-9
    box = (rows[:1], [-1.0], [1.0], [0.0])
    for guess in [([0, 0, 0], [1, 1, 1]), ([5, -2, 0], [1, -1, 1]), ([0], [-1])]:
        sol = solve_active_set(h_mat, g, *box, guess=guess)
        assert sol is not None and sol.z[0] == pytest.approx(1.0, abs=1e-12)
        assert sol.active.tolist() == [0] and sol.sides.tolist() == [1]
    # A soft row guessed twice counts its slack twice in the working-set solve: that point
    # (z = 200/67) is not the optimum z = 300/101 of min z^2/2 + 50 (3 - z)^2 and is refused.
    soft = (np.ones((1, 1)), [3.0], [np.inf], [1e-2])
    twice = solve_active_set(h_mat, [0.0], *soft, guess=([0, 0], [-1, -1]))
    assert twice is not None and twice.z[0] == pytest.approx(300 / 101, abs=1e-12)
    assert twice.active.tolist() == [0]
