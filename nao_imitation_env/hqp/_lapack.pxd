# cython: language_level=3
"""LAPACK and BLAS for the compiled kernels, from the library SciPy links against.

SciPy exports every routine as a C function pointer in a capsule (``scipy.linalg.cython_lapack``
and ``cython_blas``); taking the pointers at import time needs neither SciPy's headers nor a
LAPACK to link against when the extension is built. Arguments follow the Fortran convention:
every one is a pointer, matrices are column-major.
"""

from cpython.pycapsule cimport PyCapsule_GetName, PyCapsule_GetPointer

ctypedef void (*dgeqp3_t)(int *m, int *n, double *a, int *lda, int *jpvt, double *tau,
                          double *work, int *lwork, int *info) noexcept nogil
ctypedef void (*dorgqr_t)(int *m, int *n, int *k, double *a, int *lda, double *tau,
                          double *work, int *lwork, int *info) noexcept nogil
ctypedef void (*dtrtrs_t)(char *uplo, char *trans, char *diag, int *n, int *nrhs, double *a,
                          int *lda, double *b, int *ldb, int *info) noexcept nogil
ctypedef void (*dposv_t)(char *uplo, int *n, int *nrhs, double *a, int *lda, double *b,
                         int *ldb, int *info) noexcept nogil
ctypedef void (*dgesv_t)(int *n, int *nrhs, double *a, int *lda, int *ipiv, double *b,
                         int *ldb, int *info) noexcept nogil
ctypedef void (*dgetrs_t)(char *trans, int *n, int *nrhs, double *a, int *lda, int *ipiv,
                          double *b, int *ldb, int *info) noexcept nogil
ctypedef void (*dgemv_t)(char *trans, int *m, int *n, double *alpha, double *a, int *lda,
                         double *x, int *incx, double *beta, double *y,
                         int *incy) noexcept nogil
ctypedef void (*dgemm_t)(char *transa, char *transb, int *m, int *n, int *k, double *alpha,
                         double *a, int *lda, double *b, int *ldb, double *beta, double *c,
                         int *ldc) noexcept nogil
ctypedef void (*dsyrk_t)(char *uplo, char *trans, int *n, int *k, double *alpha, double *a,
                         int *lda, double *beta, double *c, int *ldc) noexcept nogil


cdef inline void *scipy_routine(object module, str name) except NULL:
    """The C function pointer SciPy's ``module`` exports as ``name``."""
    capsule = module.__pyx_capi__[name]
    return PyCapsule_GetPointer(capsule, PyCapsule_GetName(capsule))


cdef inline void gemv(dgemv_t dgemv, char trans, int rows, int cols, double *a, int lda,
                      double *x, double *y) noexcept nogil:
    """``y = op(A) x`` for column-major ``A`` (rows, cols), ``op`` the identity (``trans`` N)
    or the transpose (T); ``y`` is zero if the sum is empty."""
    cdef double one = 1.0, zero = 0.0
    cdef int inc = 1, i
    cdef int n_y = rows if trans == b"N" else cols
    if rows > 0 and cols > 0:
        dgemv(&trans, &rows, &cols, &one, a, &lda, x, &inc, &zero, y, &inc)
    else:
        for i in range(n_y):
            y[i] = 0.0
