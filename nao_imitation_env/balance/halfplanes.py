"""Nearest point of a planar convex set given as half-planes ``A x <= b`` (a 2-D QP).

In the plane, the point of ``{x : A x <= b}`` nearest to ``y`` is ``y`` itself, its projection
on one constraint line, or the intersection of two constraint lines. :func:`project_to_halfplanes`
enumerates these ``1 + m + m (m - 1) / 2`` candidates at once and keeps the nearest feasible
one: exact, branch-free and cheap for the ``m <= 16`` rows of the balance filter.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=32)
def _pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(m, k=1)
    return i, j


def project_to_halfplanes(
    point: np.ndarray, normals: np.ndarray, offsets: np.ndarray, tol: float = 1e-9
) -> np.ndarray | None:
    """Nearest point to ``point`` (2,) with ``normals @ x <= offsets + tol``.

    ``normals`` (m, 2) must be unit rows. Returns None if the set is empty (no candidate is
    feasible within ``tol``).
    """
    y = np.asarray(point, dtype=float)
    a = np.asarray(normals, dtype=float)
    b = np.asarray(offsets, dtype=float)
    excess = a @ y - b
    if np.all(excess <= tol):
        return y.copy()
    singles = y - excess[:, None] * a  # projections on each line
    i, j = _pairs(a.shape[0])
    det = a[i, 0] * a[j, 1] - a[i, 1] * a[j, 0]
    ok = np.abs(det) > 1e-12
    i, j, det = i[ok], j[ok], det[ok]
    # Cramer's rule for [a_i; a_j] x = [b_i; b_j].
    vx = (b[i] * a[j, 1] - b[j] * a[i, 1]) / det
    vy = (a[i, 0] * b[j] - a[j, 0] * b[i]) / det
    cands = np.concatenate([singles, np.stack([vx, vy], axis=1)])
    feasible = np.all(cands @ a.T <= b + tol, axis=1)
    if not np.any(feasible):
        return None
    cands = cands[feasible]
    d = cands - y
    return cands[np.argmin(np.einsum("ij,ij->i", d, d))].copy()
