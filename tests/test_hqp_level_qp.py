"""One compiled level step against the same level assembled in numpy from its parts."""

from __future__ import annotations

import numpy as np
import pytest

from nao_imitation_env.hqp.active_set import solve_active_set
from nao_imitation_env.hqp.level_qp import solve_level
from nao_imitation_env.hqp.nullspace import lstsq_nullspace

NV, EPS, RTOL, FTOL = 12, 1e-4, 1e-7, 1e-7


def random_level(rng, n_z, m_eq, m_rows, n_old, width):
    """A level in velocity space: tasks (some zero-weight), a basis, stacked rows whose
    bounds are ``width`` wide around the higher levels' solution ``v``."""
    jac = rng.standard_normal((m_eq, NV))
    rhs = 3.0 * rng.standard_normal(m_eq)
    weight = rng.uniform(0.5, 2.0, m_eq)
    weight[rng.random(m_eq) < 0.25] = 0.0
    basis = np.linalg.qr(rng.standard_normal((NV, n_z)))[0] if n_z < NV else None
    v = rng.standard_normal(NV)
    con = rng.standard_normal((m_rows, NV))
    cv = con @ v
    lower, upper = cv - width * rng.random(m_rows), cv + width * rng.random(m_rows)
    soft_inv = np.zeros(m_rows + 3)  # longer than the rows, as the solver's buffer is
    soft_inv[n_old:m_rows] = 1e-4
    return jac, rhs, weight, v, basis, con, lower, upper, soft_inv


def call(level, n_old, skip_closed=False, max_iter=50):
    jac, rhs, weight, v, basis, con, lower, upper, soft_inv = level
    row_at = np.arange(len(con))
    return solve_level(
        jac, rhs, weight, v, basis, con, lower, upper, soft_inv, n_old, EPS, RTOL, FTOL,
        skip_closed, None, None, row_at, max_iter,
    )  # fmt: skip


def numpy_parts(level):
    jac, rhs, weight, v, basis, con, *_ = level
    live = weight != 0
    wj = weight[live, None] * jac[live]
    target = weight[live] * rhs[live] - wj @ v
    z_basis = np.eye(NV) if basis is None else basis
    return wj @ z_basis, target, con @ z_basis, z_basis


@pytest.mark.parametrize("seed", range(6))
def test_closed_form_is_the_damped_least_squares_step(seed):
    rng = np.random.default_rng(seed)
    level = random_level(rng, n_z=8, m_eq=5, m_rows=6, n_old=6, width=1e3)  # loose rows
    step = call(level, n_old=6)
    a_mat, target, _, z_basis = numpy_parts(level)
    z, null, rank = lstsq_nullspace(a_mat, target, EPS, RTOL)
    assert step.method == "closed_form"
    np.testing.assert_allclose(step.z, z, atol=1e-10)
    np.testing.assert_allclose(step.v, level[3] + z_basis @ z, atol=1e-10)
    np.testing.assert_allclose(step.basis, z_basis @ null, atol=1e-10)
    np.testing.assert_allclose(step.r, level[5] @ step.v, atol=1e-10)
    assert step.residual == pytest.approx(np.linalg.norm(a_mat @ z - target), abs=1e-10)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("n_z", [NV, 7])
def test_bound_rows_give_the_active_set_optimum(seed, n_z):
    rng = np.random.default_rng(seed)
    level = random_level(rng, n_z=n_z, m_eq=6, m_rows=10, n_old=7, width=0.05)
    step = call(level, n_old=7)
    a_mat, target, rows, z_basis = numpy_parts(level)
    v, con, lower, upper, soft_inv = level[3], level[5], level[6], level[7], level[8]
    cv = con @ v
    h_mat = a_mat.T @ a_mat + EPS * np.eye(a_mat.shape[1])
    want = solve_active_set(
        h_mat, -(a_mat.T @ target), rows, lower - cv, upper - cv, soft_inv[: len(con)],
        max_iter=50,
    )  # fmt: skip
    assert step.method == "active_set" and len(step.active)
    np.testing.assert_allclose(step.z, want.z, atol=1e-9)
    np.testing.assert_array_equal(np.sort(step.active), np.sort(want.active))
    hard = slice(0, 7)
    assert np.all(step.r[hard] >= lower[hard] - 1e-9) and np.all(step.r[hard] <= upper[hard] + 1e-9)
    # Asked to skip the closed form, the same optimum.
    again = call(level, n_old=7, skip_closed=True)
    np.testing.assert_allclose(again.z, step.z, atol=1e-9)


def test_no_active_set_hands_the_qp_back():
    rng = np.random.default_rng(0)
    level = random_level(rng, n_z=7, m_eq=6, m_rows=10, n_old=7, width=0.05)
    step = call(level, n_old=7, max_iter=0)
    a_mat, target, rows, _ = numpy_parts(level)
    assert step.method == "qp"
    np.testing.assert_array_equal(step.z, 0.0)
    np.testing.assert_allclose(step.v, level[3])
    np.testing.assert_allclose(step.rows, rows, atol=1e-12)
    np.testing.assert_allclose(step.h_mat, a_mat.T @ a_mat + EPS * np.eye(7), atol=1e-10)
    np.testing.assert_allclose(step.g_vec, -(a_mat.T @ target), atol=1e-10)
    hard_lower = step.h_l[:7]
    assert np.all(hard_lower <= 0.0) and np.all(step.h_u[:7] >= 0.0)  # z = 0 feasible


def test_mismatched_shapes_are_refused():
    rng = np.random.default_rng(0)
    jac, rhs, weight, v, basis, con, lower, upper, soft_inv = random_level(rng, 7, 4, 5, 5, 1.0)
    with pytest.raises(ValueError, match="do not match"):
        call((jac, rhs[:-1], weight, v, basis, con, lower, upper, soft_inv), n_old=5)
    with pytest.raises(ValueError, match="do not match"):
        call((jac, rhs, weight, v, basis, con, lower[:-1], upper, soft_inv), n_old=5)
    with pytest.raises(ValueError, match="basis has shape"):
        call((jac, rhs, weight, v, basis[:-1], con, lower, upper, soft_inv), n_old=5)


@pytest.mark.parametrize("sides", [np.ones(1, dtype=np.intp), None])
def test_guess_sides_not_matching_the_ids_are_refused(sides):
    """Fewer sides than guessed ids (or none) would be read past the array (or through a
    null pointer) in the compiled loop."""
    jac, rhs, weight, v, basis, con, lower, upper, soft_inv = random_level(
        np.random.default_rng(0), 7, 4, 5, 5, 0.05
    )
    with pytest.raises(ValueError, match="guess"):
        solve_level(
            jac, rhs, weight, v, basis, con, lower, upper, soft_inv, 5, EPS, RTOL, FTOL, True,
            np.arange(4), sides, np.arange(5), 50,
        )  # fmt: skip


@pytest.mark.parametrize(
    ("n_z", "m_eq", "m_rows"), [(0, 3, 4), (1, 3, 4), (NV, 0, 4), (7, 3, 0), (NV, 1, 0), (1, 0, 0)]
)
@pytest.mark.parametrize("zero_weights", [False, True])
def test_degenerate_shapes(n_z, m_eq, m_rows, zero_weights):
    """No freedom left, one direction, no task rows (or only zero-weight ones), no inequality
    rows: the step is the numpy one (z = 0 and the basis kept without task rows)."""
    rng = np.random.default_rng(n_z + 10 * m_eq + 100 * m_rows)
    level = list(random_level(rng, n_z=max(n_z, 1), m_eq=m_eq, m_rows=m_rows, n_old=m_rows,
                              width=1e3))  # fmt: skip
    level[2] = np.zeros(m_eq) if zero_weights else np.full(m_eq, 1.5)
    if n_z == 0:
        level[4] = np.zeros((NV, 0))
    step = call(tuple(level), n_old=m_rows)
    a_mat, target, _, z_basis = numpy_parts(level)
    assert step.z.shape == (z_basis.shape[1],) and step.r.shape == (m_rows,)
    np.testing.assert_allclose(step.r, level[5] @ step.v, atol=1e-10)
    if n_z == 0:
        assert step.method == "none" and step.basis.shape == (NV, 0)
        np.testing.assert_array_equal(step.v, level[3])
    elif not len(target):
        assert step.method == "closed_form"
        np.testing.assert_array_equal(step.z, 0.0)
        assert (step.basis is None) == (level[4] is None)
        if level[4] is not None:
            np.testing.assert_array_equal(step.basis, level[4])
    else:
        z, null, _ = lstsq_nullspace(a_mat, target, EPS, RTOL)
        assert step.method == "closed_form"
        np.testing.assert_allclose(step.z, z, atol=1e-10)
        np.testing.assert_allclose(step.basis, z_basis @ null, atol=1e-10)
    assert step.residual == pytest.approx(np.linalg.norm(a_mat @ step.z - target), abs=1e-10)
