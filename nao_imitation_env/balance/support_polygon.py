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
from functools import lru_cache

import numpy as np

from nao_imitation_env.balance.errors import BalanceInputError
from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.planar import as_pose, pose_tuple, transform_points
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
        return np.array(self._corners(side))

    def _corners(self, side: str) -> tuple[tuple[float, float], ...]:
        if side == "left":
            y0, y1 = self.y_min_m, self.y_max_m
        elif side == "right":
            y0, y1 = -self.y_max_m, -self.y_min_m
        else:
            raise BalanceInputError(f"side must be 'left' or 'right', got {side!r}")
        x0, x1 = self.x_min_m, self.x_max_m
        return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


NAO_SOLE = SoleRectangle()


def convex_hull(points_m: np.ndarray) -> np.ndarray:
    """Convex hull (Andrew's monotone chain) of (k, 2) points: (m, 2) vertices, CCW, without
    repeated vertices or vertices within ``1e-9`` m of the chord of their neighbours. ``m`` is
    1 or 2 when the points are all coincident or collinear."""
    flat = np.asarray(points_m, dtype=float).reshape(-1, 2)
    return np.array(_hull([(float(x), float(y)) for x, y in flat]), dtype=float).reshape(-1, 2)


def _cross(o: tuple, a: tuple, b: tuple) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """:func:`convex_hull` on a list of (x, y) tuples (plain floats: faster for a few points)."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts
    # Exact orientation tests here: a tolerance would break the chain's ordering argument on
    # nearly vertical lines. Near-degenerate vertices are removed afterwards.
    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and _cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and _cross(upper[-2], upper[-1], p) <= 0.0:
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
            if short or chord < _FLAT_M or abs(_cross(a, b, c)) < _FLAT_M * chord:
                del hull[i]
                removed = True
                break
    return hull


def _transformed_corners(
    pose: tuple[float, float, float], corners: tuple[tuple[float, float], ...]
) -> list[tuple[float, float]]:
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return [(x + c * px - s * py, y + s * px + c * py) for px, py in corners]


def _area(vertices: list[tuple[float, float]]) -> float:
    """Area of a CCW polygon (shoelace formula)."""
    count = len(vertices)
    return 0.5 * sum(
        vertices[i][0] * vertices[(i + 1) % count][1]
        - vertices[(i + 1) % count][0] * vertices[i][1]
        for i in range(count)
    )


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
        "area_m2",
        "margin_m",
        "collapsed",
        "frame",
        "_verts",
        "_norms",
        "_offs",
        "_edge_list",
        "_centroid",
        "_arrays",
        "_shrunk",
    )

    def __init__(self, points_m: np.ndarray, *, frame: str = "support") -> None:
        """Convex hull of ``points_m`` (k, 2), k >= 3 not all collinear."""
        pts = np.asarray(points_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
            raise BalanceInputError(f"support polygon needs (k >= 3, 2) points, got {pts.shape}")
        if not np.isfinite(pts).all():
            raise BalanceInputError("support polygon points must be finite")
        hull = _hull([(x, y) for x, y in pts.tolist()])
        if len(hull) < 3:
            raise BalanceInputError("support polygon points are collinear: the polygon has no area")
        self._init_convex(hull, frame, 0.0)

    # -- construction -------------------------------------------------------------------------
    # The geometry is kept as lists of float tuples (fast for a handful of points); the numpy
    # views are built on first use.
    def _init_convex(
        self, vertices: list[tuple[float, float]], frame: str, margin_m: float
    ) -> None:
        """Set up from CCW vertices."""
        count = len(vertices)
        normals, offsets, edges = [], [], []
        twice_area = cx = cy = 0.0
        x0, y0 = vertices[-1]
        for x1, y1 in vertices:  # edge i-1 -> i, rotated below so edge i starts at vertex i
            dx, dy = x1 - x0, y1 - y0
            length = math.sqrt(dx * dx + dy * dy)
            nx, ny = dy / length, -dx / length
            normals.append((nx, ny))
            offsets.append(nx * x0 + ny * y0)
            edges.append((dx, dy))
            cr = x0 * y1 - x1 * y0
            twice_area += cr
            cx += (x0 + x1) * cr
            cy += (y0 + y1) * cr
            x0, y0 = x1, y1
        if twice_area > 2.0 * _MIN_AREA_M2:
            self._centroid = (cx / (3.0 * twice_area), cy / (3.0 * twice_area))
        else:
            self._centroid = (
                sum(v[0] for v in vertices) / count,
                sum(v[1] for v in vertices) / count,
            )
        self.area_m2 = max(0.5 * twice_area, 0.0)
        self.margin_m = float(margin_m)
        self.collapsed = False
        self.frame = frame
        self._verts = vertices
        self._norms = normals[1:] + normals[:1]
        self._offs = offsets[1:] + offsets[:1]
        self._edge_list = edges[1:] + edges[:1]
        self._arrays: dict[str, np.ndarray] | None = None
        self._shrunk: dict[float, SupportPolygon] = {}

    def _init_point(self, point: np.ndarray, frame: str, margin_m: float) -> None:
        cx, cy = float(point[0]), float(point[1])
        self.area_m2 = 0.0
        self.margin_m = float(margin_m)
        self.collapsed = True
        self.frame = frame
        self._verts = [(cx, cy)]
        self._norms = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
        self._offs = [cx, -cx, cy, -cy]
        self._edge_list = []
        self._centroid = (cx, cy)
        self._arrays = None
        self._shrunk = {}

    def _array(self, name: str) -> np.ndarray:
        arrays = self._arrays
        if arrays is None:
            self._arrays = arrays = {}
        arr = arrays.get(name)
        if arr is None:
            # Made on first use, by group: a point query inside needs the half-planes only.
            if name in ("normals", "offsets_m"):
                group = {
                    "normals": np.array(self._norms, dtype=float),
                    "offsets_m": np.array(self._offs, dtype=float),
                }
            else:
                edges = np.array(self._edge_list, dtype=float).reshape(-1, 2)
                group = {
                    "vertices_m": np.array(self._verts, dtype=float).reshape(-1, 2),
                    "centroid_m": np.array(self._centroid, dtype=float),
                    "edges": edges,
                    "edge_len_sq": np.einsum("ij,ij->i", edges, edges),
                }
            for value in group.values():
                value.flags.writeable = False
            arrays.update(group)
            arr = arrays[name]
        return arr

    @property
    def vertices_m(self) -> np.ndarray:
        return self._array("vertices_m")

    @property
    def normals(self) -> np.ndarray:
        return self._array("normals")

    @property
    def offsets_m(self) -> np.ndarray:
        return self._array("offsets_m")

    @property
    def centroid_m(self) -> np.ndarray:
        return self._array("centroid_m")

    @property
    def _edges(self) -> np.ndarray:
        return self._array("edges")

    @property
    def _edge_len_sq(self) -> np.ndarray:
        return self._array("edge_len_sq")

    @classmethod
    def _from_convex(
        cls, vertices: list[tuple[float, float]], frame: str, margin_m: float
    ) -> SupportPolygon:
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
        ``foot_pose`` = (x_m, y_m, yaw_rad) in ``frame``. Polygons are immutable and cached by
        exact pose, so a foot that stays put yields the same object (and its cached shrinks)."""
        pose = pose_tuple(foot_pose, f"{side} foot pose")
        phase = SupportPhase.LEFT if side == "left" else SupportPhase.RIGHT
        if side not in ("left", "right"):
            raise BalanceInputError(f"side must be 'left' or 'right', got {side!r}")
        return _feet_polygon(int(phase), pose, pose, sole, frame)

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
        in ``LEFT`` / ``RIGHT``. Poses are the ankles' (x_m, y_m, yaw_rad) in ``frame``. Cached by
        exact poses like :meth:`from_foot`."""
        phase = SupportPhase(phase)
        left = pose_tuple(left_foot_pose, "left foot pose")
        right = pose_tuple(right_foot_pose, "right foot pose")
        if phase == SupportPhase.LEFT:
            right = left
        elif phase == SupportPhase.RIGHT:
            left = right
        return _feet_polygon(int(phase), left, right, sole, frame)

    def transformed(self, pose: np.ndarray, *, frame: str) -> SupportPolygon:
        """The same polygon expressed in another frame, where ``pose`` is this polygon's frame
        in the new one (see :mod:`nao_imitation_env.balance.planar`)."""
        pose = as_pose(pose)
        if self.collapsed:
            return SupportPolygon._from_point(
                transform_points(pose, np.array(self._centroid)), frame, self.margin_m
            )
        moved = _transformed_corners(tuple(float(v) for v in pose), tuple(self._verts))
        return SupportPolygon._from_convex(moved, frame, self.margin_m)

    # -- geometry -----------------------------------------------------------------------------
    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)``: (n, 2) unit outward normals and (n,) offsets with ``A x <= b`` inside.
        A collapsed polygon gives 4 rows pinning x and y to the point."""
        return self.normals.copy(), self.offsets_m.copy()

    # Scalar fast paths for one point as two floats (the balance filter's per-tick queries).
    def _centroid_xy(self) -> tuple[float, float]:
        return self._centroid

    def contains_xy(self, x: float, y: float, tol_m: float = 0.0) -> bool:
        """:meth:`contains` for one point given as floats."""
        if self.collapsed:
            c = self._verts[0]
            return math.hypot(x - c[0], y - c[1]) <= tol_m
        for (nx, ny), b in zip(self._norms, self._offs, strict=True):
            if nx * x + ny * y > b + tol_m:
                return False
        return True

    def project_xy(self, x: float, y: float) -> tuple[float, float]:
        """:meth:`project` for one point given as floats."""
        if self.collapsed:
            return self._verts[0]
        if self.contains_xy(x, y):
            return x, y
        best, best_d2 = (x, y), math.inf
        verts = self._verts
        for i, (ex, ey) in enumerate(self._edge_list):
            vx, vy = verts[i]
            t = ((x - vx) * ex + (y - vy) * ey) / (ex * ex + ey * ey)
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            qx, qy = vx + t * ex, vy + t * ey
            d2 = (x - qx) ** 2 + (y - qy) ** 2
            if d2 < best_d2:
                best, best_d2 = (qx, qy), d2
        return best

    def signed_distance(self, points_m: np.ndarray) -> float | np.ndarray:
        """Signed distance (m) of (2,) or (k, 2) points to the boundary, positive inside."""
        p = np.asarray(points_m, dtype=float)
        single = p.ndim == 1
        p2 = p.reshape(-1, 2)
        if self.collapsed:
            d = -np.linalg.norm(p2 - self.centroid_m, axis=1)
        else:
            slack = self.offsets_m - p2 @ self.normals.T  # (k, n)
            if single:  # the usual query: one point, most often inside (or NaN)
                nearest = float(slack.min())
                if not nearest < 0.0:
                    return nearest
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
            result = SupportPolygon._from_point(self._centroid, self.frame, total)
        else:
            result = self._offset(m, total)
        if len(self._shrunk) < 16:
            self._shrunk[m] = result
        return result

    def _offset(self, m: float, total: float) -> SupportPolygon:
        verts, norms = self._verts, self._norms
        count = len(verts)
        moved = []
        for i in range(count):
            (ax, ay), (bx, by) = norms[i - 1], norms[i]
            scale = m / (1.0 + ax * bx + ay * by)  # the miter of the two offset edges
            moved.append((verts[i][0] - scale * (ax + bx), verts[i][1] - scale * (ay + by)))
        edges = self._edge_list
        keeps_direction = all(
            (moved[(i + 1) % count][0] - moved[i][0]) * edges[i][0]
            + (moved[(i + 1) % count][1] - moved[i][1]) * edges[i][1]
            > 1e-12 * (edges[i][0] ** 2 + edges[i][1] ** 2)
            for i in range(count)
        )
        if keeps_direction:
            return SupportPolygon._from_convex(moved, self.frame, total)
        # A short edge would flip: intersect the offset half-planes exactly instead.
        clipped = list(self.vertices_m)
        for normal, offset in zip(self.normals, self.offsets_m, strict=True):
            clipped = _clip(clipped, normal, float(offset) - m)
            if len(clipped) < 3:
                break
        if len(clipped) >= 3:
            hull = _hull([(float(x), float(y)) for x, y in clipped])
            if len(hull) >= 3 and _area(hull) > _MIN_AREA_M2:
                return SupportPolygon._from_convex(hull, self.frame, total)
        return SupportPolygon._from_point(self._centroid, self.frame, total)

    def __repr__(self) -> str:
        state = "collapsed" if self.collapsed else f"{self.vertices_m.shape[0]} vertices"
        return (
            f"SupportPolygon({state}, area={self.area_m2 * 1e4:.1f} cm^2, "
            f"margin={self.margin_m * 1e3:.1f} mm, frame={self.frame!r})"
        )


@lru_cache(maxsize=64)
def _feet_polygon(
    phase: int,
    left: tuple[float, float, float],
    right: tuple[float, float, float],
    sole: SoleRectangle,
    frame: str,
) -> SupportPolygon:
    """The support polygon of a phase from exact (hashable) foot poses; see ``from_feet``."""
    points: list[tuple[float, float]] = []
    if phase in (SupportPhase.DOUBLE, SupportPhase.LEFT):
        points += _transformed_corners(left, sole._corners("left"))
    if phase in (SupportPhase.DOUBLE, SupportPhase.RIGHT):
        points += _transformed_corners(right, sole._corners("right"))
    return SupportPolygon._from_convex(_hull(points), frame, 0.0)
