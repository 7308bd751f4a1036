# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""One level of the strict hierarchy, compiled: the numerics of
:meth:`nao_imitation_env.hqp.solver.HierarchicalQP.solve` between evaluating a level and
passing its rows down (the module docstring of :mod:`~nao_imitation_env.hqp.solver` has the
math).

With ``W J`` the level's weighted task rows (zero-weight rows left out), ``t = W e - W J v``,
``Z`` (nv, n_z) the basis of the freedom the higher levels left (the identity on level 0) and
``C`` the stacked inequality rows (the first ``n_old`` hard, the rest the level's own, soft):

1. ``A = W J Z``; a pivoted QR of ``A`` gives the damped least-squares ``z`` and the null space
   ``N`` of ``A`` (:mod:`~nao_imitation_env.hqp.nullspace`); the next basis is ``Z N``.
2. If ``C (v + Z z)`` is within the bounds (to ``ftol``), that ``z`` is the level's optimum:
   ``closed_form``.
3. Otherwise (or at once when ``skip_closed``) the level QP in ``z`` (Hessian
   ``A^T A + eps I``, gradient ``-A^T t``, rows ``C Z`` within ``[lower, upper] - C v``, slack
   on the soft rows) goes to the active-set method (:mod:`~nao_imitation_env.hqp.active_set`),
   warm-started from a working set given by row identities: ``active_set``.
4. If that finds no verified optimum, the step returns the level QP's matrices (``qp``) for the
   caller's interior-point fallback.

Each stage is a handful of BLAS/LAPACK calls on buffers of the level's size; in numpy every
one was a separate call whose overhead (1 to 3 us) outweighed its arithmetic.
"""

import numpy as np

from libc.math cimport sqrt
from libc.stdlib cimport free, malloc
from libc.string cimport memcpy

from nao_imitation_env.hqp._lapack cimport dgemm_t, dgemv_t, dsyrk_t, gemv, scipy_routine
from nao_imitation_env.hqp.active_set cimport Qp, active_set_core
from nao_imitation_env.hqp.nullspace cimport lstsq_core

from scipy.linalg import cython_blas

from nao_imitation_env.hqp.active_set import GUESS_FEAS_TOL, GUESS_TRIES

cdef dgemm_t dgemm = <dgemm_t>scipy_routine(cython_blas, "dgemm")
cdef dgemv_t dgemv = <dgemv_t>scipy_routine(cython_blas, "dgemv")
cdef dsyrk_t dsyrk = <dsyrk_t>scipy_routine(cython_blas, "dsyrk")

_NO_ROWS = np.zeros(0, dtype=np.intp)
cdef int _GUESS_TRIES = GUESS_TRIES
cdef double _GUESS_FEAS_TOL = GUESS_FEAS_TOL


cdef class LevelStep:
    """What :func:`solve_level` did.

    Attributes:
        method: ``closed_form``, ``active_set``, ``qp`` (no verified optimum: the level QP is
            in ``h_mat`` ... ``h_u`` for the caller) or ``none`` (no freedom left).
        z: (n_z,) the step in the basis (zeros for ``qp`` and ``none``).
        v: (nv,) ``v + Z z``.
        basis: (nv, n_z') the basis for the lower levels, ``Z N``: the given one if the
            level has no task rows (None then stands for the identity).
        r: (n_all,) the stacked rows at ``v``.
        residual: ``||A z - t||``.
        iterations: linear solves of the active-set method.
        active, sides: working set of the active-set optimum (row positions, sides), empty
            otherwise.
        a_mat, target, rows, cv, h_mat, g_vec, h_l, h_u: for ``qp`` only (else None): ``A``
            (p, n_z), ``t`` (p,), ``C Z`` (n_all, n_z), ``C v`` (n_all,), the Hessian and
            gradient, and the bounds on ``C Z z`` (hard rows widened to hold at ``z = 0``).
    """

    cdef readonly str method
    cdef readonly object z, v, basis, r
    cdef readonly double residual
    cdef readonly int iterations
    cdef readonly object active, sides
    cdef readonly object a_mat, target, rows, cv, h_mat, g_vec, h_l, h_u


def solve_level(
    const double[:, ::1] jac,
    const double[::1] rhs,
    const double[::1] weight,
    const double[::1] v,
    basis,
    const double[:, ::1] con,
    const double[::1] lower,
    const double[::1] upper,
    const double[::1] soft_inv,
    int n_old,
    double eps,
    double rtol,
    double ftol,
    bint skip_closed,
    guess_ids,
    guess_sides,
    const Py_ssize_t[::1] row_at,
    int max_iter,
):
    """Solve one level (see the module docstring).

    Args:
        jac, rhs, weight: (m, nv), (m,), (m,) the level's task rows ``J``, ``e``, ``W``.
        v: (nv,) the higher levels' solution.
        basis: (nv, n_z) ``Z``, or None for the identity (level 0).
        con: (n_all, nv) stacked inequality rows ``C``; ``lower``, ``upper``, ``soft_inv``
            (n_all,) their bounds and ``1 / (slack weight^2 + eps)`` (0 on hard rows).
        n_old: how many of the rows are hard (the boxes and the higher levels' rows).
        eps: the level's Tikhonov weight; rtol: relative rank threshold; ftol: tolerance on
            the rows for the closed form.
        skip_closed: go to the QP at once (the level's optimum sat on a bound last tick).
        guess_ids, guess_sides: a working set to try first, by row identity (or None);
            ``row_at`` maps a row identity to its position in ``con`` (-1: absent).
        max_iter: linear solves the active-set method may use (0: straight to ``qp``).

    Raises:
        ValueError: the shapes do not match.
        numpy.linalg.LinAlgError: a LAPACK routine failed.
    """
    cdef int m_eq = jac.shape[0], nv = jac.shape[1], m_all = con.shape[0]
    if rhs.shape[0] != m_eq or weight.shape[0] != m_eq or v.shape[0] != nv:
        raise ValueError("jac, rhs, weight and v do not match")
    if (con.shape[1] != nv or lower.shape[0] != m_all or upper.shape[0] != m_all
            or soft_inv.shape[0] < m_all or not 0 <= n_old <= m_all):
        raise ValueError("con, lower, upper, soft_inv and n_old do not match")
    if guess_ids is not None and (guess_sides is None or len(guess_sides) != len(guess_ids)):
        raise ValueError("guess_ids and guess_sides do not match")  # one side read per id
    cdef bint identity = basis is None
    cdef const double[::1, :] zb
    cdef int nz = nv
    if not identity:
        basis = np.asfortranarray(basis, dtype=np.float64)
        if basis.shape[0] != nv:
            raise ValueError(f"basis has shape {basis.shape}, needs ({nv}, n_z)")
        nz = basis.shape[1]
        if nz:
            zb = basis
    cdef int p = 0, i, j, k, rank = nz, n_null, w = 0, found, iterations = 0, n_guess
    for i in range(m_eq):
        if weight[i] != 0.0:
            p += 1
    step = LevelStep()
    step.iterations = 0
    step.active = step.sides = _NO_ROWS
    z_arr = np.zeros(nz)
    v_arr = np.empty(nv)
    r_arr = np.empty(m_all)
    cdef double[::1] zv = z_arr
    cdef double[::1] vn = v_arr
    cdef double[::1] rv = r_arr
    cdef double one = 1.0, zero = 0.0, acc
    cdef double *zp = &zv[0] if nz else NULL
    cdef const double *zbp = &zb[0, 0] if not identity and nz else NULL
    cdef double *conp = <double *>&con[0, 0] if m_all else NULL
    # Work arrays, one allocation: W J (p, nv), t (p), A (p, nz), Q (nz, nz), C v (m_all),
    # C Z (m_all, nz), H (nz, nz), A^T t (nz), bounds (2 m_all), A z (p).
    cdef size_t n_work = (p * nv + p + p * nz + nz * nz + m_all + m_all * nz + nz * nz + nz
                          + 2 * m_all + p + 1)
    cdef double *work = <double *>malloc(n_work * sizeof(double))
    cdef int *idx = NULL
    cdef int *sides = NULL
    if work == NULL:
        raise MemoryError()
    cdef double *wj = work
    cdef double *t = wj + p * nv
    cdef double *a = t + p  # A, row-major (p, nz): column-major it is A^T (nz, p)
    cdef double *q = a + p * nz
    cdef double *cv = q + nz * nz
    cdef double *rows = cv + m_all  # C Z, row-major (m_all, nz)
    cdef double *h = rows + m_all * nz
    cdef double *neg_g = h + nz * nz
    cdef double *h_l = neg_g + nz
    cdef double *h_u = h_l + m_all
    cdef double *tmp = h_u + m_all  # p
    cdef Qp qp
    cdef bint violated
    try:
        # The weighted rows and what they still want: t = W e - W J v.
        j = 0
        for i in range(m_eq):
            if weight[i] == 0.0:
                continue
            acc = weight[i] * rhs[i]
            for k in range(nv):
                wj[j * nv + k] = weight[i] * jac[i, k]
                acc -= wj[j * nv + k] * v[k]
            t[j] = acc
            j += 1
        gemv(dgemv, b"T", nv, m_all, conp, nv, <double *>&v[0], cv)  # C v
        if nz == 0:
            step.method = "none"
            step.z, step.basis = z_arr, basis
            memcpy(&vn[0], &v[0], nv * sizeof(double))
            if m_all:
                memcpy(&rv[0], cv, m_all * sizeof(double))
            step.v, step.r = v_arr, r_arr
            step.residual = _norm(t, p)
            return step
        if identity:
            memcpy(a, wj, p * nv * sizeof(double))
        elif p:  # A^T = Z^T (W J)^T, (nz, p) column-major
            dgemm(b"T", b"N", &nz, &p, &nv, &one, <double *>zbp, &nv, wj, &nv, &zero, a, &nz)
        # 1. Damped least squares and the null space of A.
        if p:
            lstsq_core(p, nz, a, t, eps, rtol, not skip_closed, zp, q, &rank)
        n_null = nz - rank
        if not p:
            step.basis = basis  # no task rows: the freedom stays as it was
        elif n_null == 0:
            step.basis = np.zeros((nv, 0), order="F")
        else:
            new_basis = np.empty((nv, n_null), order="F")
            _store_basis(new_basis, q + rank * nz, nz, n_null, zbp, nv, identity)
            step.basis = new_basis
        # 2. The closed form, if it keeps every row within its bounds.
        violated = skip_closed
        if not skip_closed:
            _v_plus(&vn[0], &v[0], zbp, zp, nv, nz, identity)
            gemv(dgemv, b"T", nv, m_all, conp, nv, &vn[0], &rv[0])
            for i in range(m_all):
                if rv[i] - upper[i] > ftol or lower[i] - rv[i] > ftol:
                    violated = True
                    break
        if not violated:
            step.method = "closed_form"
        else:
            # 3. The level QP in z by the active-set method.
            if identity:
                if m_all:
                    memcpy(rows, conp, m_all * nv * sizeof(double))
            elif m_all:  # (C Z)^T = Z^T C^T, (nz, m_all) column-major
                dgemm(b"T", b"N", &nz, &m_all, &nv, &one, <double *>zbp, &nv, conp, &nv,
                      &zero, rows, &nz)
            if p:
                dsyrk(b"U", b"N", &nz, &p, &one, a, &nz, &zero, h, &nz)
            for j in range(nz):
                for i in range(j + 1):
                    if not p:
                        h[i + j * nz] = 0.0
                    h[j + i * nz] = h[i + j * nz]  # the lower triangle from the upper
                h[j + j * nz] += eps
            gemv(dgemv, b"N", nz, p, a, nz, t, neg_g)  # A^T t = -g
            for i in range(m_all):
                h_l[i] = lower[i] - cv[i]
                h_u[i] = upper[i] - cv[i]
                # z = 0 meets the hard rows (v did, within tolerance): make that exact, so
                # rounding cannot make the QP infeasible.
                if i < n_old:
                    h_l[i] = min(h_l[i], 0.0)
                    h_u[i] = max(h_u[i], 0.0)
            found = 0
            if max_iter > 0:
                n_guess = 0 if guess_ids is None else len(guess_ids)
                idx = <int *>malloc(2 * (m_all + n_guess + 1) * sizeof(int))
                if idx == NULL:
                    raise MemoryError()
                sides = idx + m_all + n_guess + 1
                w = _map_guess(guess_ids, guess_sides, row_at, m_all, idx, sides)
                qp.n, qp.m = nz, m_all
                qp.h, qp.neg_g, qp.rows = h, neg_g, rows
                qp.lower, qp.upper, qp.soft_inv = h_l, h_u, &soft_inv[0] if m_all else NULL
                found = active_set_core(
                    &qp, idx, sides, &w, _GUESS_TRIES, max_iter, _GUESS_FEAS_TOL, zp, &iterations
                )
                step.iterations = iterations
            if found:
                step.method = "active_set"
                step.active = np.array([idx[i] for i in range(w)], dtype=np.intp)
                step.sides = np.array([sides[i] for i in range(w)], dtype=np.intp)
                _v_plus(&vn[0], &v[0], zbp, zp, nv, nz, identity)
                # The rows at the solution: C v + (C Z) z.
                gemv(dgemv, b"T", nz, m_all, rows, nz, zp, &rv[0])
                for i in range(m_all):
                    rv[i] += cv[i]
            else:
                # 4. No verified optimum: the caller's interior-point solver takes the QP.
                step.method = "qp"
                for i in range(nz):
                    zp[i] = 0.0
                step.a_mat = _copy(a, p, nz)
                step.target = _copy(t, p, -1)
                step.rows = _copy(rows, m_all, nz)
                step.cv = _copy(cv, m_all, -1)
                step.h_mat = _copy(h, nz, nz)
                step.g_vec = -_copy(neg_g, nz, -1)
                step.h_l = _copy(h_l, m_all, -1)
                step.h_u = _copy(h_u, m_all, -1)
                memcpy(&vn[0], &v[0], nv * sizeof(double))
                if m_all:
                    memcpy(&rv[0], cv, m_all * sizeof(double))
        step.z, step.v, step.r = z_arr, v_arr, r_arr
        # The level's remaining error ||A z - t||.
        if p:
            gemv(dgemv, b"T", nz, p, a, nz, zp, tmp)
        for i in range(p):
            tmp[i] = tmp[i] - t[i]
        step.residual = _norm(tmp, p)
        return step
    finally:
        free(work)
        free(idx)


cdef double _norm(const double *x, int n) noexcept nogil:
    cdef double acc = 0.0
    cdef int i
    for i in range(n):
        acc += x[i] * x[i]
    return sqrt(acc)


cdef void _v_plus(double *out, const double *v, const double *zb, const double *z, int nv,
                  int nz, bint identity) noexcept nogil:
    """``out = v + Z z`` (``Z`` column-major (nv, nz), or the identity)."""
    cdef int i
    if identity:
        for i in range(nv):
            out[i] = v[i] + z[i]
        return
    gemv(dgemv, b"N", nv, nz, <double *>zb, nv, <double *>z, out)
    for i in range(nv):
        out[i] += v[i]


cdef void _store_basis(double[::1, :] out, const double *null, int nz, int n_null,
                       const double *zb, int nv, bint identity) noexcept:
    """``out = Z N`` (nv, n_null), ``N`` column-major (nz, n_null); ``N`` itself if ``Z`` is the
    identity."""
    cdef double one = 1.0, zero = 0.0
    if identity:
        memcpy(&out[0, 0], null, nz * n_null * sizeof(double))
    else:
        dgemm(b"N", b"N", &nv, &n_null, &nz, &one, <double *>zb, &nv, <double *>null, &nz,
              &zero, &out[0, 0], &nv)


cdef int _map_guess(guess_ids, guess_sides, const Py_ssize_t[::1] row_at, int m_all, int *idx,
                    int *sides) except -1:
    """Write the guessed working rows present this tick (positions, sides); return how many."""
    if guess_ids is None:
        return 0
    cdef const Py_ssize_t[::1] ids = guess_ids
    cdef const Py_ssize_t[::1] sd = guess_sides
    cdef int i, w = 0
    cdef Py_ssize_t at
    for i in range(ids.shape[0]):
        if ids[i] < 0 or ids[i] >= row_at.shape[0]:
            continue
        at = row_at[ids[i]]
        if 0 <= at < m_all:
            idx[w], sides[w] = <int>at, <int>sd[i]
            w += 1
    return w


cdef object _copy(const double *x, int rows, int cols):
    """A numpy copy of ``x``: (rows,) if cols < 0, else (rows, cols) row-major."""
    out = np.empty(rows) if cols < 0 else np.empty((rows, cols))
    cdef double[::1] flat = out.reshape(-1)
    if flat.shape[0]:
        memcpy(&flat[0], x, flat.shape[0] * sizeof(double))
    return out
