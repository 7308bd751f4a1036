# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Damped least squares and the null space of a small matrix, from one pivoted QR.

For ``A`` (m, n), a column-pivoted QR of its transpose, ``A^T P = Q R``, reveals its rank r
(``|R_ii|`` decreases; rows with ``|R_ii| <= rtol |R_00|`` count as zero). Then

* ``Q1 = Q[:, :r]`` spans the row space of ``A`` and ``N = Q[:, r:]`` its null space
  (``A N ~ 0``, ``N^T N = I``);
* with ``z = Q1 y``, ``P^T A z = R1^T y`` (``R1 = R[:r]``): if ``A`` has full row rank
  (r = m) and ``eps`` is negligible, the rows are met exactly by the triangular solve
  ``R1^T y = P^T b``;
* otherwise ``min_z ||A z - b||^2 + eps ||z||^2`` is solved by Cholesky of a well-posed Gram
  matrix: ``(A^T A + eps I) z = A^T b`` if r = n, else ``y = (R1 R1^T + eps I)^{-1} R1 P^T b``
  (r x r, positive definite: directions below the rank threshold are left out), or, with full
  row rank, ``z = A^T (A A^T + eps I)^{-1} b``.

Compiled (Cython) and calling LAPACK directly (``dgeqp3``, ``dorgqr``, ``dtrtrs`` or
``dposv``): the 10 to 40 sized matrices of a control step cost microseconds, so the overhead of
one numpy call each (1 to 3 us) was most of the time.
"""

import numpy as np

from libc.stdlib cimport free, malloc
from libc.string cimport memcpy

from nao_imitation_env.hqp._lapack cimport (
    dgemv_t,
    dgeqp3_t,
    dorgqr_t,
    dposv_t,
    dsyrk_t,
    dtrtrs_t,
    gemv,
    scipy_routine,
)

from scipy.linalg import cython_blas, cython_lapack

cdef dgeqp3_t dgeqp3 = <dgeqp3_t>scipy_routine(cython_lapack, "dgeqp3")
cdef dorgqr_t dorgqr = <dorgqr_t>scipy_routine(cython_lapack, "dorgqr")
cdef dtrtrs_t dtrtrs = <dtrtrs_t>scipy_routine(cython_lapack, "dtrtrs")
cdef dposv_t dposv = <dposv_t>scipy_routine(cython_lapack, "dposv")
cdef dgemv_t dgemv = <dgemv_t>scipy_routine(cython_blas, "dgemv")
cdef dsyrk_t dsyrk = <dsyrk_t>scipy_routine(cython_blas, "dsyrk")

#: Below this damping (relative to the largest squared pivot) a full-rank system is solved
#: exactly; the damping would change the solution by less than about this fraction.
cdef double _EXACT = 1e-10
#: Block size the LAPACK workspaces are sized for (generous for these dimensions).
cdef int _BLOCK = 64


def lstsq_nullspace(a_mat, b, double eps, double rtol, *, bint solve=True):
    """Solve ``min ||A z - b||^2 + eps ||z||^2`` and return ``(z, N, rank)``.

    Args:
        a_mat: (m, n) matrix, m >= 1, n >= 1.
        b: (m,) right-hand side.
        eps: Tikhonov weight (> 0).
        rtol: relative rank threshold on the pivoted-QR diagonal.
        solve: False to skip the minimiser (``z`` is then None): the null space only.

    Returns:
        z: (n,) the minimiser: exact (``A z = b``) when ``A`` has full row rank and ``eps`` is
            negligible; from ``(A^T A + eps I) z = A^T b`` when it has full column rank; else
            the damped minimiser on the numerical row space.
        N: (n, n - rank) orthonormal basis of the numerical null space of ``A``.
        rank: numerical rank of ``A``.

    Raises:
        ValueError: ``a_mat`` is empty or ``b`` does not match it.
        numpy.linalg.LinAlgError: a LAPACK routine failed.
    """
    a_arr = np.ascontiguousarray(a_mat, dtype=np.float64)
    b_arr = np.ascontiguousarray(b, dtype=np.float64)
    if a_arr.ndim != 2 or a_arr.shape[0] < 1 or a_arr.shape[1] < 1:
        raise ValueError(f"a_mat must be a non-empty (m, n) matrix, got shape {a_arr.shape}")
    if b_arr.shape != (a_arr.shape[0],):
        raise ValueError(f"b has shape {b_arr.shape}, a_mat needs ({a_arr.shape[0]},)")
    cdef const double[:, ::1] a = a_arr
    cdef const double[::1] bv = b_arr
    cdef int m = a.shape[0], n = a.shape[1], rank = 0
    z = np.zeros(n)
    q_full = np.zeros((n, n), order="F")
    cdef double[::1] zv = z
    cdef double[::1, :] q = q_full
    lstsq_core(m, n, &a[0, 0], &bv[0], eps, rtol, solve, &zv[0], &q[0, 0], &rank)
    return (z if solve else None), q_full[:, rank:], rank


cdef int lstsq_core(
    int m,
    int n,
    const double *a,
    const double *b,
    double eps,
    double rtol,
    bint solve,
    double *z,
    double *q,
    int *rank_out,
) except -1:
    cdef int k = m if m < n else n
    cdef int lwork = 3 * (m if m > n else n) + 1 + (m + n + 1) * _BLOCK
    cdef int info = 0, rank = 0, i, j, one = 1
    cdef double d0, alpha = 1.0, beta = 0.0
    cdef double *am = <double *>a  # BLAS takes no const; a is only read
    cdef double *bm = <double *>b
    # Column-major, A's C-ordered memory is A^T (n x m, leading dimension n): the matrix the
    # QR is of. One allocation for every work array.
    cdef double *qr = <double *>malloc(
        (n * m + k + lwork + m * m + m * (m + n) + n) * sizeof(double)
    )
    cdef int *jpvt = <int *>malloc(m * sizeof(int))
    if qr == NULL or jpvt == NULL:
        free(qr)
        free(jpvt)
        raise MemoryError()
    cdef double *tau = qr + n * m
    cdef double *work = tau + k
    cdef double *gram = work + lwork  # up to m x m
    cdef double *tmp = gram + m * m  # up to m x (m + n): P^T b, then R1
    cdef double *y = tmp + m * (m + n)  # n
    try:
        memcpy(qr, a, n * m * sizeof(double))
        for i in range(m):
            jpvt[i] = 0  # every column free to pivot
        dgeqp3(&n, &m, qr, &n, jpvt, tau, work, &lwork, &info)
        if info != 0:
            raise np.linalg.LinAlgError(f"dgeqp3 failed with info={info}")
        # |R_ii| does not increase along the diagonal: the rank is where it drops below rtol.
        d0 = abs(qr[0])
        if d0 > 0:
            for i in range(k):
                if abs(qr[i + i * n]) > rtol * d0:
                    rank += 1
        rank_out[0] = rank
        if rank == n:
            if solve:
                # Full column rank (no null space): (A^T A + eps I) z = A^T b is well posed.
                dsyrk(b"U", b"N", &n, &m, &alpha, am, &n, &beta, gram, &n)
                for i in range(n):
                    gram[i + i * n] += eps
                gemv(dgemv, b"N", n, m, am, n, bm, z)
                dposv(b"U", &n, &one, gram, &n, z, &n, &info)
                if info != 0:
                    raise np.linalg.LinAlgError(f"least-squares solve failed with info={info}")
            return 0
        # The full n x n orthogonal factor from the k Householder reflectors.
        memcpy(q, qr, n * k * sizeof(double))
        for i in range(n * k, n * n):
            q[i] = 0.0
        dorgqr(&n, &n, &k, q, &n, tau, work, &lwork, &info)
        if info != 0:
            raise np.linalg.LinAlgError(f"dorgqr failed with info={info}")
        for i in range(n):
            z[i] = 0.0
        if not solve or rank == 0:
            return 0
        for i in range(m):  # P^T b
            tmp[i] = b[jpvt[i] - 1]
        if rank == m and eps <= _EXACT * d0 * d0:
            # Negligible damping: R1^T y = P^T b is square lower triangular and met exactly
            # (the upper triangle of the packed QR is R).
            dtrtrs(b"U", b"T", b"N", &m, &one, qr, &n, tmp, &m, &info)
            gemv(dgemv, b"N", n, m, q, n, tmp, z)
        elif rank == m:
            # Full row rank: the damped minimiser is A^T (A A^T + eps I)^-1 b (m x m, well
            # posed).
            dsyrk(b"U", b"T", &m, &n, &alpha, am, &n, &beta, gram, &m)
            for i in range(m):
                gram[i + i * m] += eps
                y[i] = b[i]
            dposv(b"U", &m, &one, gram, &m, y, &m, &info)
            gemv(dgemv, b"N", n, m, am, n, y, z)
        else:
            # Rank deficient both ways: on the row space, z = Q1 y with
            # (R1 R1^T + eps I) y = R1 P^T b, R1 the first r rows of R (full row rank: well
            # posed). R1 goes to tmp + m, column-major (rank x m).
            for j in range(m):
                for i in range(rank):
                    tmp[m + i + j * rank] = qr[i + j * n] if i <= j else 0.0
            dsyrk(b"U", b"N", &rank, &m, &alpha, tmp + m, &rank, &beta, gram, &rank)
            for i in range(rank):
                gram[i + i * rank] += eps
            gemv(dgemv, b"N", rank, m, tmp + m, rank, tmp, y)
            dposv(b"U", &rank, &one, gram, &rank, y, &rank, &info)
            gemv(dgemv, b"N", n, rank, q, n, y, z)
        if info != 0:
            raise np.linalg.LinAlgError(f"least-squares solve failed with info={info}")
        return 0
    finally:
        free(qr)
        free(jpvt)
