# cython: language_level=3
"""C-level entry of :mod:`nao_imitation_env.hqp.nullspace` for the other compiled kernels."""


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
) except -1
# ``A`` (m, n) row-major at ``a``, ``b`` (m,). Writes the rank; ``z`` (n,) the minimiser (if
# ``solve``); and, when rank < n, the full orthogonal factor ``Q`` (n, n) column-major at
# ``q``, whose columns ``rank:`` span the null space of ``A``.
