# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""Whitespace-separated decimal numbers (MVNX element text) into float64 rows, fast.

A token ``[+-]?D+[.D*]`` or ``[+-]?[D*].D+``, optionally followed by ``[eE][+-]?D+``, whose
digits form an integer ``m < 2^53`` and whose decimal exponent ``E`` has ``|E| <= 22``, is
``m * 10^E`` or ``m / 10^-E``: one IEEE operation on two exact doubles, so correctly rounded,
the same double as ``float(token)`` and ``np.fromstring`` give (Clinger's fast path). Any other
text (more digits, other exponents, ``nan``, ``inf``, a stray character) is left to the general
parser: :meth:`DecimalRows.parse` returns -1 for it and writes nothing the caller may keep.

:func:`scan_frame` does this for every child element of one MVNX frame in one call.
"""

from cpython.unicode cimport PyUnicode_AsUTF8AndSize

cdef double[23] _POW10 = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
    1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
]
cdef unsigned long long _EXACT_LIMIT = 1ULL << 53


cdef inline bint _is_space(char c) nogil:
    return c == 32 or c == 10 or c == 13 or c == 9


cdef class DecimalRows:
    """Writes the numbers of one element's text into row ``row`` of a bound (rows, width) array.

    The array must be C-contiguous float64 and stay alive and unresized while bound (the
    object keeps a reference). ``width`` values per row.
    """

    cdef object _array
    cdef double* _data
    cdef Py_ssize_t _rows
    cdef readonly Py_ssize_t width
    cdef public int slot  # 0..63, distinct per element of a frame (see scan_frame)

    def __init__(self, Py_ssize_t width, int slot=0):
        if not 0 <= slot < 64:
            raise ValueError(f"slot must be 0..63, got {slot}")
        self.width = width
        self.slot = slot
        self._array = None
        self._data = NULL
        self._rows = 0

    def bind(self, array):
        """Write into ``array`` from now on: float64, C-contiguous, shape (rows, width)."""
        cdef double[:, ::1] view = array
        if view.shape[1] != self.width:
            raise ValueError(f"array has {view.shape[1]} columns, expected {self.width}")
        self._array = array
        self._rows = view.shape[0]
        self._data = &view[0, 0] if view.shape[0] > 0 else NULL

    def parse(self, str text, Py_ssize_t row):
        """Parse ``text`` into row ``row``; returns how many numbers it held, or -1 if the text
        needs the general parser (a token off the fast path, or more than ``width`` numbers)."""
        cdef Py_ssize_t size
        cdef const char* s
        if row < 0 or row >= self._rows:
            raise IndexError(f"row {row} outside the bound array of {self._rows} rows")
        s = PyUnicode_AsUTF8AndSize(text, &size)
        return _parse(s, size, self._data + row * self.width, self.width)


_ABSENT = object()


def scan_frame(frame, dict rows_by_tag, Py_ssize_t row, Py_ssize_t expected):
    """Parse the text of each child of ``frame`` (an element) whose tag maps to a
    :class:`DecimalRows` in ``rows_by_tag`` into row ``row``; tags mapped to None are skipped.

    Returns True if ``expected`` distinct elements were parsed, each exactly its width of
    numbers on the fast path; False on anything else (an unmapped tag, a repeated or missing
    element, other text), and the caller redoes the frame with its checks and messages.
    """
    cdef DecimalRows rows
    cdef Py_ssize_t seen = 0, size
    cdef unsigned long long mask = 0, bit
    cdef const char* s
    for child in frame:
        found = rows_by_tag.get(child.tag, _ABSENT)
        if found is None:
            continue
        if found is _ABSENT:
            return False
        rows = <DecimalRows>found
        bit = 1ULL << rows.slot
        if mask & bit or row < 0 or row >= rows._rows:
            return False
        mask |= bit
        text = child.text
        if type(text) is not str:
            return False
        s = PyUnicode_AsUTF8AndSize(text, &size)
        if _parse(s, size, rows._data + row * rows.width, rows.width) != rows.width:
            return False
        seen += 1
    return seen == expected


cdef Py_ssize_t _parse(const char* s, Py_ssize_t size, double* out, Py_ssize_t limit) nogil:
    cdef Py_ssize_t i = 0, count = 0
    cdef unsigned long long m
    cdef int exponent, digits, e, e_sign, e_digits
    cdef bint negative, seen_dot
    cdef char c
    cdef double value
    while True:
        while i < size and _is_space(s[i]):
            i += 1
        if i >= size:
            return count
        if count >= limit:
            return -1
        negative = False
        c = s[i]
        if c == 45 or c == 43:  # '-' or '+'
            negative = c == 45
            i += 1
        m = 0
        exponent = 0
        digits = 0
        seen_dot = False
        while i < size:
            c = s[i]
            if 48 <= c <= 57:
                if m >= 900719925474099ULL:  # m * 10 + 9 might reach 2^53: general parser
                    return -1
                m = m * 10 + <unsigned long long>(c - 48)
                digits += 1
                if seen_dot:
                    exponent -= 1
            elif c == 46 and not seen_dot:  # '.'
                seen_dot = True
            else:
                break
            i += 1
        if digits == 0:
            return -1
        if i < size and (s[i] == 101 or s[i] == 69):  # 'e' or 'E'
            i += 1
            e_sign = 1
            if i < size and (s[i] == 45 or s[i] == 43):
                e_sign = -1 if s[i] == 45 else 1
                i += 1
            e = 0
            e_digits = 0
            while i < size and 48 <= s[i] <= 57:
                if e > 1000:
                    return -1
                e = e * 10 + (s[i] - 48)
                e_digits += 1
                i += 1
            if e_digits == 0:
                return -1
            exponent += e_sign * e
        if i < size and not _is_space(s[i]):
            return -1
        if m >= _EXACT_LIMIT or exponent > 22 or exponent < -22:
            return -1
        if exponent >= 0:
            value = <double>m * _POW10[exponent]
        else:
            value = <double>m / _POW10[-exponent]
        out[count] = -value if negative else value
        count += 1
