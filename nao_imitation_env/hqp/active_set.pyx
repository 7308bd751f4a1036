# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Active-set method for the small strictly convex QP of one hierarchy level.

The problem, over ``z`` (n,) and a slack ``s_i`` on every soft row (``s_i = 0`` on hard rows):

    min_z,s  1/2 z^T H z + g^T z + 1/2 sum_i rho_i s_i^2
    s.t.     l_i <= G_i z - s_i <= u_i                     (m rows, bounds may be infinite)

``H`` (n, n) positive definite; ``rho_i > 0`` on soft rows, given as ``d_i = 1 / rho_i``
(``d_i = 0``: a hard row). ``z = 0`` (slacks at the soft rows' violation there) must be
feasible, i.e. ``l_i <= 0 <= u_i`` on the hard rows.

A *working set* ``W`` holds rows at one of their bounds, ``G_i z - s_i = b_i`` (side
``sigma_i = -1`` at ``l_i``, ``+1`` at ``u_i``, ``0`` where ``l_i = u_i``). With the
multipliers ``lam`` of these rows the slack of a soft working row is ``s_i = d_i lam_i``, and
the minimiser over ``W`` solves the KKT system

    [ H     G_W^T ] [ z   ]   [ -g  ]
    [ G_W   -D_W  ] [ lam ] = [ b_W ]          D = diag(d),

by one LU factorisation (backward stable: the hard rows of ``W`` hold to rounding even when a
nearly hard soft row, ``d_i ~ 1e-8``, makes the system ill-conditioned). It is nonsingular while
the hard rows of ``W`` are linearly independent.

``z`` is optimal exactly when the KKT conditions of the QP hold (sufficient for a convex QP):
every row within its bounds, ``sigma_i lam_i >= 0`` on the working set, ``lam = 0`` off it.
:func:`solve_active_set` returns only such points:

1. A guessed working set (e.g. the one of the previous control tick) is checked first; if it
   fails, it is updated as a primal-dual active-set method does (drop the rows with a
   wrong-sign multiplier, add the violated ones) a couple of times.
2. Otherwise the primal active-set method runs from ``z = 0``: step towards the working set's
   minimiser, stopping at the first row that would leave its bounds (it joins ``W``); at the
   minimiser, drop the working row with the most negative ``sigma_i lam_i``, or stop if there
   is none. Every iterate is feasible and the objective never increases. A row only joins when
   the step moves it, and the step leaves the hard working rows where they are, so the hard
   rows of ``W`` stay independent.

After ``max_iter`` linear solves without a verified optimum it gives up (None); the caller then
uses an interior-point solver.

Compiled (Cython, LAPACK's ``dgesv``/``dgetrs`` called directly): a level QP takes a few
linear solves of size 20 to 60, where the overhead of numpy calls was most of the time.
"""

import numpy as np

from libc.math cimport INFINITY, isfinite
from libc.stdlib cimport free, malloc
from libc.string cimport memcpy

from nao_imitation_env.hqp._lapack cimport dgemv_t, dgesv_t, dgetrs_t, gemv, scipy_routine

from scipy.linalg import cython_blas, cython_lapack

cdef dgesv_t dgesv = <dgesv_t>scipy_routine(cython_lapack, "dgesv")
cdef dgetrs_t dgetrs = <dgetrs_t>scipy_routine(cython_lapack, "dgetrs")
cdef dgemv_t dgemv = <dgemv_t>scipy_routine(cython_blas, "dgemv")

#: Rate of a row along a step, relative to the row's and the step's size, below which the row
#: counts as not moving (it cannot block).
cdef double _RATE_TOL = 1e-9
#: Relative size of a wrong-sign multiplier that is still taken as zero.
cdef double _MULT_TOL = 1e-10
_NO_ROWS = np.zeros(0, dtype=int)
#: Linear solves spent on a warm start (the guess and its primal-dual updates), and how far a
#: guessed solution may lie outside a bound (row units): the defaults of every solve.
GUESS_TRIES = 3
GUESS_FEAS_TOL = 1e-9


cdef class ActiveSetSolution:
    """What :func:`solve_active_set` found.

    Attributes:
        z: (n,) the minimiser.
        active: (w,) indices of the working rows at the optimum.
        sides: (w,) ``-1`` (row at its lower bound), ``+1`` (upper) or ``0`` (``l = u``).
        iterations: linear solves used.
    """

    cdef readonly object z
    cdef readonly object active
    cdef readonly object sides
    cdef readonly int iterations

    def __init__(self, z, active, sides, int iterations):
        self.z, self.active, self.sides, self.iterations = z, active, sides, iterations

    def __repr__(self):
        return (
            f"ActiveSetSolution(z={self.z!r}, active={self.active!r}, sides={self.sides!r}, "
            f"iterations={self.iterations})"
        )


cdef double _max_abs(const double *x, int n) noexcept nogil:
    cdef double out = 0.0
    cdef int i
    for i in range(n):
        if abs(x[i]) > out:
            out = abs(x[i])
    return out


cdef double _mult_tol(Qp *qp, const double *lam, int w) noexcept nogil:
    """Wrong-sign multipliers below this are rounding (relative to the gradients)."""
    return _MULT_TOL * (qp.g_max + _max_abs(lam, w))


cdef int _kkt_solve(
    Qp *qp, const int *idx, const double *bound, int w, double *z, double *lam, bint *soft
) noexcept nogil:
    """``z``, ``lam`` with rows ``idx`` (w) at ``bound``; ``soft`` set if a soft row is among
    them. Returns -1 if the system is singular or the solution not finite, else 0."""
    cdef int n = qp.n, size = qp.n + w, i, j, info = 0, one = 1
    cdef double d, total = 0.0
    cdef double *kkt = qp.kkt
    cdef const double *row
    # [H G_W^T; G_W -D_W], symmetric: its column-major and row-major layouts agree.
    for j in range(n):
        memcpy(kkt + j * size, qp.h + j * n, n * sizeof(double))
    soft[0] = False
    for i in range(w):
        row = qp.rows + idx[i] * n
        for j in range(n):
            kkt[n + i + j * size] = row[j]
            kkt[j + (n + i) * size] = row[j]
        for j in range(w):
            kkt[n + i + (n + j) * size] = 0.0
        d = qp.soft_inv[idx[i]]
        if d != 0.0:
            kkt[n + i + (n + i) * size] = -d
            soft[0] = True
    memcpy(qp.lu, kkt, size * size * sizeof(double))
    for i in range(n):
        qp.rhs[i] = qp.neg_g[i]
    for i in range(w):
        qp.rhs[n + i] = bound[i]
    memcpy(qp.res, qp.rhs, size * sizeof(double))  # becomes the solution
    dgesv(&size, &one, qp.lu, &size, qp.ipiv, qp.res, &size, &info)
    for i in range(size):
        total += qp.res[i] * qp.res[i]
    if info != 0 or not isfinite(total):  # NaN or inf anywhere
        return -1
    if soft[0]:
        # A soft working row's multiplier is rho_i s_i, up to 1e8 times the others: one step
        # of iterative refinement brings the hard rows back to rounding size.
        _refine(qp, size)
    memcpy(z, qp.res, n * sizeof(double))
    memcpy(lam, qp.res + n, w * sizeof(double))
    return 0


cdef void _refine(Qp *qp, int size) noexcept nogil:
    """One step of iterative refinement of ``qp.res`` (the solution of ``kkt x = rhs``)."""
    cdef int i, j, info = 0, one = 1
    cdef double acc
    cdef double *delta = qp.rhs  # rhs - kkt x, in place (rhs is not needed afterwards)
    for i in range(size):
        acc = 0.0
        for j in range(size):
            acc += qp.kkt[i + j * size] * qp.res[j]
        delta[i] -= acc
    dgetrs(b"N", &size, &one, qp.lu, &size, qp.ipiv, delta, &size, &info)
    if info == 0:
        for i in range(size):
            qp.res[i] += delta[i]


cdef int _try_guess(
    Qp *qp,
    int *idx,
    int *sides,
    int w,
    double feas_tol,
    int max_tries,
    double *z,
    double *lam,
    double *bound,
    double *r,
    double *signed_lam,
    char *in_w,
    int *attempts,
) noexcept nogil:
    """Check the guessed working set ``idx``/``sides`` (w rows) and up to ``max_tries - 1`` of
    its primal-dual updates (drop the rows with a wrong-sign multiplier, add the violated ones
    at the bound they cross). Returns the size of the working set that meets the KKT
    conditions (left in ``idx``/``sides``, the optimum in ``z``), or -1; ``attempts`` gets
    the linear solves used."""
    cdef int n = qp.n, m = qp.m, attempt, i, j, kept
    cdef double least, tol, gap, worst_gap
    cdef bint soft
    for attempt in range(1, max_tries + 1):
        attempts[0] = attempt
        if w == 0:
            attempts[0] = attempt - 1
            return -1
        for i in range(w):
            bound[i] = qp.upper[idx[i]] if sides[i] > 0 else qp.lower[idx[i]]
        if _kkt_solve(qp, idx, bound, w, z, lam, &soft) < 0:  # also for an infinite bound
            return -1
        gemv(dgemv, b"T", n, m, <double *>qp.rows, n, z, r)  # r = G z
        if soft:
            for i in range(w):  # G z - s: the soft working rows' slack is d_i lam_i
                r[idx[i]] -= qp.soft_inv[idx[i]] * lam[i]
        # The working rows must sit at their bounds: a singular working set (more hard rows
        # than variables, say) gives a solve that does not.
        for i in range(w):
            if abs(r[idx[i]] - bound[i]) > feas_tol:
                return -1
        least = INFINITY
        for i in range(w):
            signed_lam[i] = sides[i] * lam[i]
            if sides[i] == 0 and qp.lower[idx[i]] != qp.upper[idx[i]]:
                signed_lam[i] = -INFINITY  # side 0 (either sign) only while bounds are equal
            if signed_lam[i] < least:
                least = signed_lam[i]
        tol = _mult_tol(qp, lam, w) if least < 0.0 else 0.0
        worst_gap = -INFINITY
        for i in range(m):
            gap = qp.lower[i] - r[i]
            if r[i] - qp.upper[i] > gap:
                gap = r[i] - qp.upper[i]
            if gap > worst_gap:
                worst_gap = gap
        if least >= -tol and worst_gap <= feas_tol:
            return w
        # Primal-dual update: keep the rows with right-sign multipliers, add the violated
        # ones at the bound they cross.
        tol = _mult_tol(qp, lam, w)
        for i in range(m):
            in_w[i] = 0
        for i in range(w):
            in_w[idx[i]] = 1
        kept = 0
        for i in range(w):
            if signed_lam[i] >= -tol:
                idx[kept] = idx[i]
                sides[kept] = sides[i]
                kept += 1
        for j in range(m):
            if in_w[j]:
                continue
            if r[j] < qp.lower[j] - feas_tol:
                idx[kept] = j
                sides[kept] = 0 if qp.lower[j] == qp.upper[j] else -1
                kept += 1
            elif r[j] > qp.upper[j] + feas_tol:
                idx[kept] = j
                sides[kept] = 0 if qp.lower[j] == qp.upper[j] else 1
                kept += 1
        w = kept
    attempts[0] = max_tries
    return -1


def solve_active_set(
    h_mat,
    g,
    rows,
    lower,
    upper,
    soft_inv,
    guess=None,
    *,
    int max_iter=30,
    int guess_tries=GUESS_TRIES,
    double feas_tol=GUESS_FEAS_TOL,
):
    """Solve the QP of the module docstring.

    Args:
        h_mat: (n, n) positive definite ``H``.
        g: (n,) linear term.
        rows: (m, n) ``G`` (a hard row of zeros never binds).
        lower, upper: (m,) bounds, ``-inf``/``inf`` allowed, ``lower <= upper``; on hard rows
            ``lower <= 0 <= upper``.
        soft_inv: (m,) ``d_i = 1 / rho_i`` of soft rows, 0 on hard rows.
        guess: ``(indices, sides)`` of a working set to try first (sides as in
            :class:`ActiveSetSolution`; entries naming a missing row or an infinite bound are
            skipped).
        max_iter: linear solves allowed in all.
        guess_tries: linear solves spent on the guess and its updates.
        feas_tol: how far (row units) a guessed solution may lie outside a bound.

    Returns:
        The solution, or None: no verified optimum within ``max_iter`` linear solves, or a
        singular working set.

    Raises:
        ValueError: the arrays' shapes (or the guess's indices and sides) do not match.
    """
    h_arr = np.ascontiguousarray(h_mat, dtype=np.float64)
    neg_g = -np.asarray(g, dtype=np.float64)
    g_arr = np.ascontiguousarray(rows, dtype=np.float64)
    lo_arr = np.ascontiguousarray(lower, dtype=np.float64)
    up_arr = np.ascontiguousarray(upper, dtype=np.float64)
    d_arr = np.ascontiguousarray(soft_inv, dtype=np.float64)
    cdef int n = h_arr.shape[0] if h_arr.ndim == 2 else -1
    if h_arr.shape != (n, n) or neg_g.shape != (n,):
        raise ValueError(f"h_mat {h_arr.shape} and g {neg_g.shape} must be (n, n) and (n,)")
    if g_arr.ndim != 2 or g_arr.shape[1] != n:
        raise ValueError(f"rows has shape {g_arr.shape}, needs (m, {n})")
    cdef int m = g_arr.shape[0]
    if lo_arr.shape != (m,) or up_arr.shape != (m,) or d_arr.shape != (m,):
        raise ValueError(f"lower, upper and soft_inv must have shape ({m},)")
    if n == 0:  # nothing to choose; the soft rows keep their slack
        return ActiveSetSolution(np.zeros(0), _NO_ROWS, _NO_ROWS, 0)
    guess_idx = guess_sides = None
    if guess is not None and len(guess[0]) and m:
        guess_idx = np.asarray(guess[0], dtype=np.intc)
        guess_sides = np.asarray(guess[1], dtype=np.intc)
        if guess_sides.shape != guess_idx.shape:  # the loop below reads one side per row
            raise ValueError(
                f"guess has {guess_idx.shape} indices but {guess_sides.shape} sides"
            )
        present = (guess_idx >= 0) & (guess_idx < m)
        if not present.all():
            guess_idx, guess_sides = guess_idx[present], guess_sides[present]
        guess_idx = np.ascontiguousarray(guess_idx)
        guess_sides = np.ascontiguousarray(guess_sides)
    cdef int n_guess = 0 if guess_idx is None else len(guess_idx)
    neg_g = np.ascontiguousarray(neg_g)
    cdef const double[:, ::1] hv = h_arr
    cdef const double[::1] gv = neg_g
    cdef const double[:, ::1] rv = g_arr
    cdef const double[::1] lov = lo_arr
    cdef const double[::1] upv = up_arr
    cdef const double[::1] dv = d_arr
    cdef const int[::1] gi, gs
    cdef Qp qp
    qp.n, qp.m = n, m
    qp.h = &hv[0, 0]
    qp.neg_g = &gv[0]
    qp.rows = &rv[0, 0] if m else NULL
    qp.lower = &lov[0] if m else NULL
    qp.upper = &upv[0] if m else NULL
    qp.soft_inv = &dv[0] if m else NULL
    cdef int *idx = <int *>malloc(2 * (m + n_guess + 1) * sizeof(int))
    cdef double *z = <double *>malloc(n * sizeof(double))
    cdef int *sides
    cdef int i, w = n_guess, iterations = 0, found
    if idx == NULL or z == NULL:
        free(idx)
        free(z)
        raise MemoryError()
    sides = idx + m + n_guess + 1
    try:
        if n_guess:
            gi = guess_idx
            gs = guess_sides
            for i in range(n_guess):
                idx[i] = gi[i]
                sides[i] = gs[i]
        found = active_set_core(
            &qp, idx, sides, &w, guess_tries, max_iter, feas_tol, z, &iterations
        )
        return _solution(z, n, idx, sides, w, iterations) if found else None
    finally:
        free(idx)
        free(z)


cdef int active_set_core(
    Qp *qp,
    int *idx,
    int *sides,
    int *w_io,
    int guess_tries,
    int max_iter,
    double feas_tol,
    double *z,
    int *iterations_out,
) except -1:
    cdef int n = qp.n, m = qp.m, n_guess = w_io[0]
    cdef int w_max = m + n_guess + 1
    cdef int size = n + w_max
    qp.g_max = _max_abs(qp.neg_g, n)
    # One allocation for every work array.
    cdef size_t n_doubles = 2 * size * size + 2 * size + 3 * n + 8 * m + 3 * w_max
    cdef double *buf = <double *>malloc(n_doubles * sizeof(double))
    cdef int *ipiv = <int *>malloc(size * sizeof(int))
    cdef char *in_w = <char *>malloc((m + 1) * sizeof(char))
    if buf == NULL or ipiv == NULL or in_w == NULL:
        free(buf)
        free(ipiv)
        free(in_w)
        raise MemoryError()
    qp.kkt = buf
    qp.lu = qp.kkt + size * size
    qp.rhs = qp.lu + size * size
    qp.res = qp.rhs + size
    qp.ipiv = ipiv
    cdef double *z_star = qp.res + size
    cdef double *p_z = z_star + n
    cdef double *z_free = p_z + n
    cdef double *lo_n = z_free + n  # the bounds, nudged (below)
    cdef double *up_n = lo_n + m
    cdef double *rate = up_n + m
    cdef double *r = rate + m
    cdef double *s = r + m
    cdef double *s_star = s + m
    cdef double *p_s = s_star + m
    cdef double *rg = p_s + m  # the guess's G z
    cdef double *lam = rg + m
    cdef double *bound = lam + w_max
    cdef double *signed_lam = bound + w_max
    cdef int iterations = 0, w = 0, found, i, block, worst
    cdef int attempts = 0
    cdef bint any_soft = False, soft
    cdef double row_scale, z_scale, size_step, ratio, best, alpha, tol, gap, worst_gap
    cdef double lo, up
    try:
        if n_guess and m:
            with nogil:
                found = _try_guess(
                    qp, idx, sides, n_guess, feas_tol, min(guess_tries, max_iter),
                    z, lam, bound, rg, signed_lam, in_w, &attempts,
                )
            iterations = attempts
            iterations_out[0] = iterations
            if found >= 0:
                w_io[0] = found
                return 1
        # Primal active-set iterations from z = 0, slacks at the violation there; r = G z - s.
        # Rows at a bound at z = 0 (joints the higher levels left at a limit) make z = 0 a
        # degenerate vertex where the method can cycle or collect dependent rows; their
        # bounds are moved out by distinct amounts of about 1e-11 (row units), which breaks
        # the ties.
        row_scale = 0.0
        for i in range(m):
            lo, up = qp.lower[i], qp.upper[i]
            lo_n[i] = -1e-11 * (1.0 + <double>i / m) if lo == 0.0 else lo
            up_n[i] = 1e-11 * (1.0 + <double>i / m) if up == 0.0 else up
            if qp.soft_inv[i] > 0.0:
                any_soft = True
                s[i] = -min(max(0.0, lo_n[i]), up_n[i])
            else:
                s[i] = 0.0
            r[i] = -s[i]
            in_w[i] = 0
            row_scale = max(row_scale, _max_abs(qp.rows + i * n, n))
        for i in range(n):
            z[i] = 0.0
        # The unconstrained minimiser (no row held).
        if _kkt_solve(qp, idx, bound, 0, z_free, lam, &soft) < 0:
            return 0
        z_scale = _max_abs(z_free, n)
        seen = set()
        while iterations < max_iter:
            iterations += 1
            if w:
                for i in range(w):
                    bound[i] = up_n[idx[i]] if sides[i] > 0 else lo_n[idx[i]]
                if _kkt_solve(qp, idx, bound, w, z_star, lam, &soft) < 0:
                    return 0
            else:
                memcpy(z_star, z_free, n * sizeof(double))
            for i in range(n):
                p_z[i] = z_star[i] - z[i]
            gemv(dgemv, b"T", n, m, <double *>qp.rows, n, p_z, rate)  # d(G z - s) along the full step
            size_step = _max_abs(p_z, n) + 1e-4 * (_max_abs(z, n) + z_scale)
            if any_soft:
                for i in range(m):
                    s_star[i] = 0.0
                for i in range(w):
                    s_star[idx[i]] = qp.soft_inv[idx[i]] * lam[i]
                for i in range(m):
                    p_s[i] = s_star[i] - s[i]
                    rate[i] -= p_s[i]
                size_step += _max_abs(p_s, m)
            # Rows off the working set that the step moves towards a bound. Rates of rounding
            # size do not count: a row parallel to a hard working row has one, and letting it
            # join would make the working set singular. (A row's bound in the direction it
            # moves; an infinite one never blocks.)
            best, block = INFINITY, -1
            for i in range(m):
                if in_w[i] or not abs(rate[i]) > _RATE_TOL * row_scale * size_step:
                    continue
                ratio = ((up_n[i] if rate[i] > 0 else lo_n[i]) - r[i]) / rate[i]
                if ratio < best:
                    best, block = ratio, i
            if block >= 0 and best < 1.0:
                alpha = max(best, 0.0)
                for i in range(n):
                    z[i] += alpha * p_z[i]
                for i in range(m):
                    r[i] += alpha * rate[i]
                if any_soft:
                    for i in range(m):
                        s[i] += alpha * p_s[i]
                idx[w] = block
                sides[w] = 0 if lo_n[block] == up_n[block] else (1 if rate[block] > 0 else -1)
                in_w[block] = 1
                w += 1
                continue
            memcpy(z, z_star, n * sizeof(double))
            for i in range(m):
                r[i] += rate[i]
            if any_soft:
                memcpy(s, s_star, m * sizeof(double))
            # At the working set's minimiser: optimal unless a multiplier has the wrong sign.
            worst = -1
            tol = _mult_tol(qp, lam, w) if w else 0.0
            for i in range(w):
                signed_lam[i] = sides[i] * lam[i]
                if worst < 0 or signed_lam[i] < signed_lam[worst]:
                    worst = i
            if worst >= 0 and signed_lam[worst] < -tol:
                # Drop the most negative; once a working set comes back (cycling at a
                # degenerate vertex), the wrong-sign row of smallest index instead (Bland's
                # rule).
                key = tuple(sorted([idx[i] for i in range(w)]))
                if key in seen:
                    worst = -1
                    for i in range(w):
                        if signed_lam[i] < -tol and (worst < 0 or idx[i] < idx[worst]):
                            worst = i
                seen.add(key)
            if worst < 0 or signed_lam[worst] >= -tol:
                # Every iterate is feasible up to rounding; make sure of it (hard rows).
                gemv(dgemv, b"T", n, m, <double *>qp.rows, n, z, r)
                worst_gap = 0.0
                for i in range(m):
                    if qp.soft_inv[i] > 0.0:
                        continue
                    gap = max(lo_n[i] - r[i], r[i] - up_n[i])
                    worst_gap = max(worst_gap, gap)
                if worst_gap > feas_tol:
                    return 0
                w_io[0] = w
                iterations_out[0] = iterations
                return 1
            in_w[idx[worst]] = 0
            for i in range(worst, w - 1):
                idx[i], sides[i] = idx[i + 1], sides[i + 1]
            w -= 1
        return 0
    finally:
        iterations_out[0] = iterations
        free(buf)
        free(ipiv)
        free(in_w)


cdef ActiveSetSolution _solution(
    const double *z, int n, const int *idx, const int *sides, int w, int iterations
):
    z_out = np.empty(n)
    active = np.empty(w, dtype=np.intp)
    side_out = np.empty(w, dtype=np.intp)
    cdef double[::1] zv = z_out
    cdef Py_ssize_t[::1] av = active
    cdef Py_ssize_t[::1] sv = side_out
    cdef int i
    for i in range(n):
        zv[i] = z[i]
    for i in range(w):
        av[i] = idx[i]
        sv[i] = sides[i]
    return ActiveSetSolution(z_out, active, side_out, iterations)
