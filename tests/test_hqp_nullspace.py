"""The pivoted-QR least squares and null space used by every level, against numpy's SVD."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nao_imitation_env.hqp.nullspace import lstsq_nullspace


@given(
    m=st.integers(1, 30),
    n=st.integers(1, 34),
    rank=st.integers(0, 30),
    seed=st.integers(0, 2**31 - 1),
    zero_rows=st.integers(0, 3),
)
@settings(max_examples=200, deadline=None)
def test_matches_the_svd_solution_and_null_space(m, n, rank, seed, zero_rows):
    rng = np.random.default_rng(seed)
    rank = min(rank, m, n)
    a = rng.standard_normal((m, rank)) @ rng.standard_normal((rank, n))
    a[rng.choice(m, min(zero_rows, m), replace=False)] = 0.0  # zero-weight task rows
    b = rng.standard_normal(m)
    z, null, r = lstsq_nullspace(a, b, eps=1e-12, rtol=1e-9)
    sv = np.linalg.svd(a, compute_uv=False)
    true_rank = int(np.sum(sv > 1e-9 * sv[0])) if sv.size and sv[0] > 0 else 0
    assert r == true_rank
    assert null.shape == (n, n - r)
    np.testing.assert_allclose(null.T @ null, np.eye(n - r), atol=1e-10)
    np.testing.assert_allclose(a @ null, 0.0, atol=1e-9 * max(1.0, sv[0] if sv.size else 1.0))
    # Reference: the damped minimiser on the row space, from the SVD. (Where the solver solves
    # exactly, full row rank and negligible eps, it differs by about eps / sigma_min^2.)
    u, sv_full, vt = np.linalg.svd(a, full_matrices=False)
    s_r = sv_full[:r]
    reference = vt[:r].T @ (s_r / (s_r**2 + 1e-12) * (u[:, :r].T @ b))
    bias = 2e-12 / s_r[-1] ** 2 if r else 0.0
    tol = (1e-8 + bias) * (1.0 + np.linalg.norm(reference))
    np.testing.assert_allclose(z, reference, atol=tol)


@given(seed=st.integers(0, 2**31 - 1), eps=st.sampled_from([1e-4, 1e-2, 1.0]))
@settings(max_examples=50, deadline=None)
def test_damping_gives_the_tikhonov_minimiser(seed, eps):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((8, 12))
    a[3] = a[1]  # rank deficient
    b = rng.standard_normal(8)
    z, _, _ = lstsq_nullspace(a, b, eps=eps, rtol=1e-9)
    reference = np.linalg.solve(a.T @ a + eps * np.eye(12), a.T @ b)
    np.testing.assert_allclose(z, reference, atol=1e-9 * (1 + np.linalg.norm(reference)))


def test_mismatched_or_empty_input_is_refused():
    """The compiled routine checks shapes before touching memory."""
    a = np.ones((3, 4))
    with pytest.raises(ValueError, match="b has shape"):
        lstsq_nullspace(a, np.ones(4), eps=1e-6, rtol=1e-9)
    with pytest.raises(ValueError, match="non-empty"):
        lstsq_nullspace(np.ones((0, 4)), np.ones(0), eps=1e-6, rtol=1e-9)
    with pytest.raises(ValueError, match="non-empty"):
        lstsq_nullspace(np.ones(4), np.ones(4), eps=1e-6, rtol=1e-9)


def test_non_contiguous_input_gives_the_same_answer():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((12, 10))
    b = rng.standard_normal(12)
    z, null, r = lstsq_nullspace(a[::2], b[::2], eps=1e-6, rtol=1e-9)
    z_c, null_c, r_c = lstsq_nullspace(a[::2].copy(), b[::2].copy(), eps=1e-6, rtol=1e-9)
    assert r == r_c == 6
    np.testing.assert_array_equal(z, z_c)
    np.testing.assert_array_equal(null, null_c)
