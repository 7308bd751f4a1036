# cython: language_level=3
"""C-level entry of :mod:`nao_imitation_env.hqp.active_set` for the other compiled kernels."""


cdef struct Qp:
    # The problem (borrowed): H (n, n) symmetric, G (m, n) row-major, bounds and d (m,).
    int n, m
    const double *h
    const double *neg_g
    const double *rows
    const double *lower
    const double *upper
    const double *soft_inv
    double g_max  # max |g|
    # Work arrays of the working-set KKT system (set by active_set_core).
    double *kkt
    double *lu
    double *rhs
    double *res
    int *ipiv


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
) except -1
# The QP of the module docstring given by ``qp`` (its problem fields set). ``idx``/``sides``
# hold ``w_io`` guessed working rows on entry (capacity m + w_io + 1) and the optimum's working
# set on success, ``z`` (n,) the optimum. Returns 1 on a verified optimum, else 0.
