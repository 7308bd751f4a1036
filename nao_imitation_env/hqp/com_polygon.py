"""Centre of mass (xy) inside a convex polygon, linearised over one control step.

The polygon is a set of half-spaces ``A c <= b`` (``A`` (k, 2), ``b`` (k,), world xy, m).
With ``c`` the CoM now and ``c + J_xy v dt`` the CoM after the step:

    A (c + J_xy v dt) <= b    <=>    (A J_xy) v <= (b - A c) / dt

so ``C = A J_xy``, ``ub = (b - A c) / dt``, ``lb = -inf``. A margin ``m`` shrinks every edge
inwards: ``b_i - m ||A_i||``.
"""

from __future__ import annotations

import numpy as np

from nao_imitation_env.hqp.errors import HqpError, InvalidTargetError
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Constraint


def convex_hull_xy(points_xy: np.ndarray) -> np.ndarray:
    """(h, 2) convex hull of (n, 2) points, counter-clockwise, without repeated points."""
    pts = np.unique(np.asarray(points_xy, dtype=float), axis=0)  # sorted by x then y
    if len(pts) < 3:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    # Andrew's monotone chain: lower then upper hull.
    hull: list[np.ndarray] = []
    for sequence in (pts, pts[::-1]):
        start = len(hull)
        for p in sequence:
            while len(hull) >= start + 2 and cross(hull[-2], hull[-1], p) <= 0:
                hull.pop()
            hull.append(p)
        hull.pop()
    return np.array(hull)


def halfspaces_from_vertices(
    vertices_xy: np.ndarray, margin_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Half-spaces ``(A, b)`` (unit outward normals) of the convex hull of ``vertices_xy``.

    Args:
        vertices_xy: (n, 2) points, any order (their hull is used).
        margin_m: inward shrink of every edge, m.

    Raises:
        InvalidTargetError: non-finite points, fewer than 3 hull vertices, or a margin that
            leaves nothing of the polygon.
    """
    pts = np.asarray(vertices_xy, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise InvalidTargetError(f"polygon vertices must be finite (n, 2), got {pts.shape}")
    hull = convex_hull_xy(pts)
    if len(hull) < 3:
        raise InvalidTargetError(f"polygon has fewer than 3 distinct hull vertices: {pts}")
    edges = np.roll(hull, -1, axis=0) - hull
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])  # outward for a CCW hull
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    b = np.einsum("ij,ij->i", normals, hull) - margin_m
    # Cheap emptiness guard: the vertex centroid must survive the shrink (it is the deepest point
    # of a symmetric polygon; for others this may reject a margin that still leaves a sliver).
    centroid = hull.mean(axis=0)
    if np.any(normals @ centroid > b):
        raise InvalidTargetError(f"margin {margin_m} m leaves no polygon inside {hull.tolist()}")
    return normals, b


class ComPolygonConstraint(Constraint):
    """CoM xy (world) inside ``A c <= b`` after the step (see the module docstring).

    Args:
        max_halfspaces: row count reserved for the solver; polygons with fewer edges are
            padded with rows that always hold.
        slack_weight: weight of the violation when the polygon cannot be reached in one step.

    Set the polygon every tick the support changes with :meth:`set_halfspaces` or
    :meth:`set_vertices`. Until a polygon is set, every row always holds.
    """

    def __init__(
        self, max_halfspaces: int = 8, slack_weight: float = 1e4, name: str = "com_polygon"
    ) -> None:
        if max_halfspaces < 3:
            raise HqpError(f"{name}: max_halfspaces must be >= 3, got {max_halfspaces}")
        super().__init__(max_halfspaces, slack_weight, name)
        self._a = np.zeros((max_halfspaces, 2))
        self._b = np.full(max_halfspaces, np.inf)
        self._k = 0
        self._lb = np.full(max_halfspaces, -np.inf)
        self._lb.setflags(write=False)  # returned every tick: a caller cannot change it
        # (vertices, margin) of the polygon set by set_vertices, None after set_halfspaces.
        self._from_vertices: tuple[np.ndarray, float] | None = None

    @property
    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """The active ``(A, b)``, (k, 2) and (k,) (copies)."""
        return self._a[: self._k].copy(), self._b[: self._k].copy()

    def set_halfspaces(self, a: np.ndarray, b: np.ndarray) -> None:
        """Set the polygon ``A c <= b``: ``a`` (k, 2), ``b`` (k,), k <= max_halfspaces."""
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        if a.ndim != 2 or a.shape[1] != 2 or b.shape != (a.shape[0],):
            raise InvalidTargetError(
                f"{self.name}: need a (k, 2), b (k,), got {a.shape}, {b.shape}"
            )
        if a.shape[0] > self.n_rows:
            raise InvalidTargetError(
                f"{self.name}: {a.shape[0]} half-spaces, more than max_halfspaces={self.n_rows}"
            )
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise InvalidTargetError(f"{self.name}: half-spaces have non-finite entries")
        k = a.shape[0]
        self._a[:k], self._b[:k] = a, b
        self._a[k:], self._b[k:] = 0.0, np.inf
        self._k = k
        self._from_vertices = None

    def set_vertices(self, vertices_xy: np.ndarray, margin_m: float = 0.0) -> None:
        """Set the polygon as the hull of (n, 2) world points, shrunk by ``margin_m``.

        The same points and margin as last time (e.g. every tick of a double support) keep the
        half-spaces already computed.
        """
        last = self._from_vertices
        if (
            last is not None
            and last[1] == margin_m
            and np.shape(vertices_xy) == last[0].shape
            and np.array_equal(vertices_xy, last[0])
        ):
            return
        self.set_halfspaces(*halfspaces_from_vertices(vertices_xy, margin_m))
        self._from_vertices = (np.array(vertices_xy, dtype=float), float(margin_m))

    def signed_distance_m(self, com_xy_world_m: np.ndarray) -> float:
        """Smallest distance of a point to the polygon's edges, positive inside, m."""
        a, b = self.halfspaces
        return float(np.min((b - a @ com_xy_world_m) / np.linalg.norm(a, axis=1)))

    def compute(
        self, state: KinematicState, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mat = np.dot(self._a, state.com_jacobian[:2])
        ub = (self._b - np.dot(self._a, state.com_world_m[:2])) / dt  # padding: inf - 0 = inf
        return mat, self._lb, ub
