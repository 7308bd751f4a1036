"""The support polygon: the convex hull of the soles that carry the robot, on the floor plane.

A :class:`SupportPolygon` is a convex polygon with ``n >= 3`` vertices in counter-clockwise
order, or a single point once shrunk past its inradius (``collapsed``). It is kept in two forms:

* vertices ``v_i`` (n, 2) and edges ``e_i = v_{i+1} - v_i``;
* half-spaces ``A x <= b`` with ``A`` (n, 2) the unit outward edge normals and
  ``b_i = a_i . v_i`` (for a collapsed point ``c``: the 4 rows ``+-x <= +-c_x``, ``+-y <= +-c_y``),
  the form the HQP's CoM constraint uses.

Signed distance ``d(p)`` is positive inside: for a convex polygon and ``p`` inside it, the distance
to the boundary is ``min_i (b_i - a_i . p)``; outside it is minus the Euclidean distance to the
nearest edge segment. ``shrink(m)`` offsets every edge inward by ``m``, i.e. the polygon
``{x : A x <= b - m}``; it is computed by moving each vertex along its miter
``-m (a_{i-1} + a_i) / (1 + a_{i-1} . a_i)`` and, if that would flip an edge (a short edge
vanishing), by clipping with the offset half-planes. When the offset set is empty (``m`` larger
than the inradius) the result collapses to the original polygon's area centroid and says so in
``collapsed``.

The frame is whatever frame the foot poses were given in (world or support frame): the polygon
records its name in ``frame`` and does no frame bookkeeping beyond that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.balance.errors import BalanceInputError
from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.planar import as_pose, transform_points
from nao_imitation_env.robot.constants import SOLE_X_M, SOLE_Y_LEFT_M

#: Hull vertices closer than this (m) to the chord of their neighbours are dropped.
_FLAT_M = 1e-9
#: Polygons with less area than this (m^2) are treated as empty when shrinking.
_MIN_AREA_M2 = 1e-12


@dataclass(frozen=True)
class SoleRectangle:
    """The sole of a NAO foot in its ankle frame (x forward, y left), metres.

    The defaults are NAO's left foot from :mod:`nao_imitation_env.robot.constants` (B-Human's V5
    rectangle: x -0.048..0.114, y -0.038..0.048); the right foot is the mirror image in y
    (``y`` from ``-y_max_m`` to ``-y_min_m``).
    """

    x_min_m: float = SOLE_X_M[0]
    x_max_m: float = SOLE_X_M[1]
    y_min_m: float = SOLE_Y_LEFT_M[0]
    y_max_m: float = SOLE_Y_LEFT_M[1]

    def __post_init__(self) -> None:
        values = (self.x_min_m, self.x_max_m, self.y_min_m, self.y_max_m)
        if not all(math.isfinite(v) for v in values):
            raise BalanceInputError(f"sole rectangle must be finite, got {values}")
        if not (self.x_min_m < self.x_max_m and self.y_min_m < self.y_max_m):
            raise BalanceInputError(f"sole rectangle needs x_min < x_max, y_min < y_max: {values}")

    def corners_m(self, side: str) -> np.ndarray:
        """(4, 2) corners in the ankle frame of the ``"left"`` or ``"right"`` foot, CCW."""
        if side == "left":
            y0, y1 = self.y_min_m, self.y_max_m
        elif side == "right":
            y0, y1 = -self.y_max_m, -self.y_min_m
        else:
            raise BalanceInputError(f"side must be 'left' or 'right', got {side!r}")
        x0, x1 = self.x_min_m, self.x_max_m
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


NAO_SOLE = SoleRectangle()


def convex_hull(points_m: np.ndarray) -> np.ndarray:
    """Convex hull (Andrew's monotone chain) of (k, 2) points: (m, 2) vertices, CCW, without
    repeated vertices or vertices within ``1e-9`` m of the chord of their neighbours. ``m`` is
    1 or 2 when the points are all coincident or collinear."""
    flat = np.asarray(points_m, dtype=float).reshape(-1, 2)
    pts = sorted({(float(x), float(y)) for x, y in flat})
    if len(pts) <= 2:
        return np.array(pts, dtype=float).reshape(-1, 2)

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    # Exact orientation tests here: a tolerance would break the chain's ordering argument on
    # nearly vertical lines. Near-degenerate vertices are removed afterwards.
    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]
    # Drop vertices that (almost) lie on the segment of their neighbours: removing one moves the
    # boundary by less than _FLAT_M, and keeps every edge long enough for a well-defined normal.
    removed = True
    while removed and len(hull) >= 3:
        removed = False
        count = len(hull)
        for i in range(count):
            a, b, c = hull[i - 1], hull[i], hull[(i + 1) % count]
            chord = math.hypot(c[0] - a[0], c[1] - a[1])
            short = math.hypot(b[0] - a[0], b[1] - a[1]) < _FLAT_M
            if short or chord < _FLAT_M or abs(cross(a, b, c)) < _FLAT_M * chord:
                del hull[i]
                removed = True
                break
    return np.array(hull, dtype=float).reshape(-1, 2)


def _area_centroid(vertices: np.ndarray) -> tuple[float, np.ndarray]:
    """Area and area centroid of a CCW polygon (shoelace formula)."""
    x, y = vertices[:, 0], vertices[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    area = 0.5 * float(cr.sum())
    if area <= _MIN_AREA_M2:
        return max(area, 0.0), vertices.mean(axis=0)
    cx = float(((x + xn) * cr).sum()) / (6.0 * area)
    cy = float(((y + yn) * cr).sum()) / (6.0 * area)
    return area, np.array([cx, cy])


def _clip(vertices: list[np.ndarray], normal: np.ndarray, offset: float) -> list[np.ndarray]:
    """Sutherland-Hodgman: the part of a convex polygon with ``normal . x <= offset``."""
    out: list[np.ndarray] = []
    count = len(vertices)
    for j in range(count):
        p, q = vertices[j], vertices[(j + 1) % count]
        dp = float(normal @ p) - offset
        dq = float(normal @ q) - offset
        if dp <= 0.0:
            out.append(p)
        if (dp < 0.0 < dq) or (dq < 0.0 < dp):
            out.append(p + (dp / (dp - dq)) * (q - p))
    return out


class SupportPolygon:
    """A convex support polygon (or a collapsed point) on the floor plane.

    Attributes (read-only arrays):
        vertices_m: (n, 2) CCW vertices; (1, 2) when ``collapsed``.
        normals: (n, 2) unit outward normals ``A``; edge ``i`` runs from vertex ``i`` to ``i+1``.
        offsets_m: (n,) ``b`` with ``A x <= b`` inside.
        centroid_m: (2,) area centroid.
        area_m2: area (0 when collapsed).
        margin_m: total inward offset applied to the polygon it was built from.
        collapsed: True when a shrink emptied the polygon and it became ``centroid_m``.
        frame: name of the frame its coordinates are in (``"world"``, ``"support"``...).
    """

    __slots__ = (
        "vertices_m",
        "normals",
        "offsets_m",
        "centroid_m",
        "area_m2",
        "margin_m",
        "collapsed",
        "frame",
        "_edges",
        "_edge_len_sq",
        "_shrunk",
    )

    def __init__(self, points_m: np.ndarray, *, frame: str = "support") -> None:
        """Convex hull of ``points_m`` (k, 2), k >= 3 not all collinear."""
        pts = np.asarray(points_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
            raise BalanceInputError(f"support polygon needs (k >= 3, 2) points, got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise BalanceInputError("support polygon points must be finite")
        hull = convex_hull(pts)
        if hull.shape[0] < 3:
            raise BalanceInputError("support polygon points are collinear: the polygon has no area")
        self._init_convex(hull, frame, 0.0)

    # -- construction -------------------------------------------------------------------------
    def _init_convex(self, vertices: np.ndarray, frame: str, margin_m: float) -> None:
        edges = np.roll(vertices, -1, axis=0) - vertices
        edge_len_sq = np.einsum("ij,ij->i", edges, edges)
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1) / np.sqrt(edge_len_sq)[:, None]
        self.vertices_m = vertices
        self.normals = normals
        self.offsets_m = np.einsum("ij,ij->i", normals, vertices)
        self.area_m2, self.centroid_m = _area_centroid(vertices)
        self.margin_m = float(margin_m)
        self.collapsed = False
        self.frame = frame
        self._edges = edges
        self._edge_len_sq = edge_len_sq
        self._shrunk: dict[float, SupportPolygon] = {}
        self._freeze()

    def _init_point(self, point: np.ndarray, frame: str, margin_m: float) -> None:
        c = np.array(point, dtype=float)
        self.vertices_m = c[None, :]
        self.normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        self.offsets_m = np.array([c[0], -c[0], c[1], -c[1]])
        self.centroid_m = c
        self.area_m2 = 0.0
        self.margin_m = float(margin_m)
        self.collapsed = True
        self.frame = frame
        self._edges = np.zeros((0, 2))
        self._edge_len_sq = np.zeros(0)
        self._shrunk = {}
        self._freeze()

    def _freeze(self) -> None:
        for arr in (self.vertices_m, self.normals, self.offsets_m, self.centroid_m):
            arr.flags.writeable = False

    @classmethod
    def _from_convex(cls, vertices: np.ndarray, frame: str, margin_m: float) -> SupportPolygon:
        poly = cls.__new__(cls)
        poly._init_convex(vertices, frame, margin_m)
        return poly

    @classmethod
    def _from_point(cls, point: np.ndarray, frame: str, margin_m: float) -> SupportPolygon:
        poly = cls.__new__(cls)
        poly._init_point(point, frame, margin_m)
        return poly

    @classmethod
    def from_foot(
        cls,
        side: str,
        foot_pose: np.ndarray,
        *,
        sole: SoleRectangle = NAO_SOLE,
        frame: str = "world",
    ) -> SupportPolygon:
        """The sole of one foot (``"left"`` or ``"right"``) whose ankle has the planar pose
        ``foot_pose`` = (x_m, y_m, yaw_rad) in ``frame``."""
        corners = transform_points(as_pose(foot_pose, f"{side} foot pose"), sole.corners_m(side))
        return cls._from_convex(convex_hull(corners), frame, 0.0)

    @classmethod
    def from_feet(
        cls,
        phase: SupportPhase,
        left_foot_pose: np.ndarray,
        right_foot_pose: np.ndarray,
        *,
        sole: SoleRectangle = NAO_SOLE,
        frame: str = "world",
    ) -> SupportPolygon:
        """The support polygon of a phase: both soles' convex hull in ``DOUBLE``, the stance sole
        in ``LEFT`` / ``RIGHT``. Poses are the ankles' (x_m, y_m, yaw_rad) in ``frame``."""
        phase = SupportPhase(phase)
        if phase == SupportPhase.LEFT:
            return cls.from_foot("left", left_foot_pose, sole=sole, frame=frame)
        if phase == SupportPhase.RIGHT:
            return cls.from_foot("right", right_foot_pose, sole=sole, frame=frame)
        left = transform_points(as_pose(left_foot_pose, "left foot pose"), sole.corners_m("left"))
        right = transform_points(
            as_pose(right_foot_pose, "right foot pose"), sole.corners_m("right")
        )
        return cls._from_convex(convex_hull(np.concatenate([left, right])), frame, 0.0)

    def transformed(self, pose: np.ndarray, *, frame: str) -> SupportPolygon:
        """The same polygon expressed in another frame, where ``pose`` is this polygon's frame
        in the new one (see :mod:`nao_imitation_env.balance.planar`)."""
        pose = as_pose(pose)
        if self.collapsed:
            return SupportPolygon._from_point(
                transform_points(pose, self.centroid_m), frame, self.margin_m
            )
        return SupportPolygon._from_convex(
            transform_points(pose, self.vertices_m), frame, self.margin_m
        )

    # -- geometry -----------------------------------------------------------------------------
    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)``: (n, 2) unit outward normals and (n,) offsets with ``A x <= b`` inside.
        A collapsed polygon gives 4 rows pinning x and y to the point."""
        return self.normals.copy(), self.offsets_m.copy()

    def signed_distance(self, points_m: np.ndarray) -> float | np.ndarray:
        """Signed distance (m) of (2,) or (k, 2) points to the boundary, positive inside."""
        p = np.asarray(points_m, dtype=float)
        single = p.ndim == 1
        p2 = p.reshape(-1, 2)
        if self.collapsed:
            d = -np.linalg.norm(p2 - self.centroid_m, axis=1)
        else:
            slack = self.offsets_m - p2 @ self.normals.T  # (k, n)
            inside = np.min(slack, axis=1)
            d = inside.copy()
            out = inside < 0.0
            if np.any(out):
                _, dist_sq = self._nearest_on_boundary(p2[out])
                d[out] = -np.sqrt(dist_sq)
        return float(d[0]) if single else d

    def contains(self, points_m: np.ndarray, tol_m: float = 0.0) -> bool | np.ndarray:
        """Whether (2,) or (k, 2) points are inside (boundary included, ``tol_m`` of slack)."""
        p = np.asarray(points_m, dtype=float)
        single = p.ndim == 1
        p2 = p.reshape(-1, 2)
        if self.collapsed:
            res = np.linalg.norm(p2 - self.centroid_m, axis=1) <= tol_m
        else:
            res = np.all(p2 @ self.normals.T <= self.offsets_m + tol_m, axis=1)
        return bool(res[0]) if single else res

    def project(self, points_m: np.ndarray) -> np.ndarray:
        """Nearest point(s) of the polygon to (2,) or (k, 2) points (inside points unchanged)."""
        p = np.asarray(points_m, dtype=float)
        p2 = p.reshape(-1, 2)
        if self.collapsed:
            res = np.broadcast_to(self.centroid_m, p2.shape).copy()
        else:
            res = p2.copy()
            out = np.any(p2 @ self.normals.T > self.offsets_m, axis=1)
            if np.any(out):
                res[out], _ = self._nearest_on_boundary(p2[out])
        return res.reshape(p.shape)

    def _nearest_on_boundary(self, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest boundary points of (k, 2) points and their squared distances."""
        w = p2[:, None, :] - self.vertices_m[None, :, :]  # (k, n, 2)
        t = np.clip(np.einsum("knj,nj->kn", w, self._edges) / self._edge_len_sq, 0.0, 1.0)
        q = self.vertices_m[None, :, :] + t[:, :, None] * self._edges[None, :, :]
        dist_sq = np.einsum("knj,knj->kn", p2[:, None, :] - q, p2[:, None, :] - q)
        best = np.argmin(dist_sq, axis=1)
        rows = np.arange(p2.shape[0])
        return q[rows, best], dist_sq[rows, best]

    def shrink(self, margin_m: float) -> SupportPolygon:
        """The polygon offset inward by ``margin_m`` >= 0 (``{x : A x <= b - margin}``); a point
        (``collapsed=True``) at this polygon's centroid if that set is empty. Results are cached
        on this (immutable) polygon."""
        m = float(margin_m)
        if not math.isfinite(m) or m < 0.0:
            raise BalanceInputError(f"shrink margin must be finite and >= 0, got {margin_m!r}")
        if m == 0.0:
            return self
        cached = self._shrunk.get(m)
        if cached is not None:
            return cached
        total = self.margin_m + m
        if self.collapsed:
            result = SupportPolygon._from_point(self.centroid_m, self.frame, total)
        else:
            result = self._offset(m, total)
        if len(self._shrunk) < 16:
            self._shrunk[m] = result
        return result

    def _offset(self, m: float, total: float) -> SupportPolygon:
        n_prev = np.roll(self.normals, 1, axis=0)
        denom = 1.0 + np.einsum("ij,ij->i", n_prev, self.normals)
        moved = self.vertices_m - m * (n_prev + self.normals) / denom[:, None]
        new_edges = np.roll(moved, -1, axis=0) - moved
        if np.all(np.einsum("ij,ij->i", new_edges, self._edges) > 1e-12 * self._edge_len_sq):
            return SupportPolygon._from_convex(moved, self.frame, total)
        # A short edge would flip: intersect the offset half-planes exactly instead.
        verts = list(self.vertices_m)
        for normal, offset in zip(self.normals, self.offsets_m, strict=True):
            verts = _clip(verts, normal, float(offset) - m)
            if len(verts) < 3:
                break
        if len(verts) >= 3:
            hull = convex_hull(np.array(verts))
            if hull.shape[0] >= 3 and _area_centroid(hull)[0] > _MIN_AREA_M2:
                return SupportPolygon._from_convex(hull, self.frame, total)
        return SupportPolygon._from_point(self.centroid_m, self.frame, total)

    def __repr__(self) -> str:
        state = "collapsed" if self.collapsed else f"{self.vertices_m.shape[0]} vertices"
        return (
            f"SupportPolygon({state}, area={self.area_m2 * 1e4:.1f} cm^2, "
            f"margin={self.margin_m * 1e3:.1f} mm, frame={self.frame!r})"
        )
