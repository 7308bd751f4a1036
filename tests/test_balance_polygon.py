"""Support polygon geometry: hull, shrink, signed distance, projection, half-spaces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from nao_imitation_env.balance import BalanceInputError, SupportPhase, SupportPolygon
from nao_imitation_env.balance.halfplanes import project_to_halfplanes
from nao_imitation_env.balance.support_polygon import NAO_SOLE, SoleRectangle, convex_hull
from nao_imitation_env.robot.constants import SOLE_X_M, SOLE_Y_LEFT_M, SOLE_Y_RIGHT_M

UNIT_SQUARE = SupportPolygon([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0], [0.3, 0.6]], frame="t")


def box_of(poly: SupportPolygon) -> tuple[float, float, float, float]:
    v = poly.vertices_m
    return v[:, 0].min(), v[:, 0].max(), v[:, 1].min(), v[:, 1].max()


# -- hand-computed cases ------------------------------------------------------------------------
def test_hull_drops_interior_and_collinear_points_and_is_ccw():
    hull = convex_hull([[1, 1], [0, 0], [0.5, 0], [1, 0], [0, 1], [0.3, 0.6], [0, 0]])
    np.testing.assert_array_equal(hull, [[0, 0], [1, 0], [1, 1], [0, 1]])
    assert UNIT_SQUARE.vertices_m.shape == (4, 2)
    assert UNIT_SQUARE.area_m2 == pytest.approx(1.0)
    np.testing.assert_allclose(UNIT_SQUARE.centroid_m, [0.5, 0.5])


def test_collinear_points_are_refused():
    with pytest.raises(BalanceInputError, match="collinear"):
        SupportPolygon([[0, 0], [1, 1], [2, 2]])
    with pytest.raises(BalanceInputError, match="finite"):
        SupportPolygon([[0, 0], [1, 0], [np.nan, 1]])


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((0.5, 0.5), 0.5),
        ((0.25, 0.5), 0.25),
        ((0.5, 0.9), 0.1),
        ((1.0, 0.3), 0.0),
        ((2.0, 0.5), -1.0),
        ((2.0, 2.0), -math.sqrt(2.0)),
        ((-0.3, -0.4), -0.5),
    ],
)
def test_signed_distance_unit_square(point, expected):
    assert UNIT_SQUARE.signed_distance(np.array(point)) == pytest.approx(expected)
    assert UNIT_SQUARE.contains(np.array(point)) == (expected >= 0.0)


def test_projection_unit_square():
    np.testing.assert_allclose(UNIT_SQUARE.project(np.array([2.0, 0.5])), [1.0, 0.5])
    np.testing.assert_allclose(UNIT_SQUARE.project(np.array([2.0, 2.0])), [1.0, 1.0])
    np.testing.assert_allclose(UNIT_SQUARE.project(np.array([0.3, 0.2])), [0.3, 0.2])
    many = UNIT_SQUARE.project(np.array([[-1.0, 0.5], [0.5, -3.0], [0.5, 0.5]]))
    np.testing.assert_allclose(many, [[0.0, 0.5], [0.5, 0.0], [0.5, 0.5]])


def test_halfspaces_unit_square():
    a, b = UNIT_SQUARE.halfspaces()
    # One row per edge, unit outward normals; x <= 1, y <= 1, -x <= 0, -y <= 0 in some order.
    rows = sorted(zip(map(tuple, np.round(a, 12)), np.round(b, 12), strict=True))
    assert rows == sorted([((1.0, 0.0), 1.0), ((0.0, 1.0), 1.0), ((-1.0, 0.0), 0.0),
                           ((0.0, -1.0), 0.0)])  # fmt: skip


def test_shrink_square_and_rectangle():
    inner = UNIT_SQUARE.shrink(0.1)
    assert box_of(inner) == pytest.approx((0.1, 0.9, 0.1, 0.9))
    assert inner.margin_m == pytest.approx(0.1) and not inner.collapsed
    assert UNIT_SQUARE.shrink(0.1) is inner  # cached
    rect = SupportPolygon([[0, 0], [2, 0], [2, 1], [0, 1]])
    assert box_of(rect.shrink(0.4)) == pytest.approx((0.4, 1.6, 0.4, 0.6))
    # Past the inradius (0.5) the set is empty: a point at the centroid, flagged.
    for margin in (0.5, 0.7, 5.0):
        gone = rect.shrink(margin)
        assert gone.collapsed
        np.testing.assert_allclose(gone.centroid_m, [1.0, 0.5])
        assert gone.signed_distance(np.array([1.0, 1.5])) == pytest.approx(-1.0)
        np.testing.assert_allclose(gone.project(np.array([3.0, 3.0])), [1.0, 0.5])
        a, b = gone.halfspaces()
        assert np.all(a @ np.array([1.0, 0.5]) <= b + 1e-12)
        assert not np.all(a @ np.array([1.01, 0.5]) <= b)
    with pytest.raises(BalanceInputError):
        rect.shrink(-0.1)


def test_shrink_with_a_vanishing_short_edge_clips_exactly():
    # A unit square with one corner cut by a 2.8 cm edge on x + y = 1.98. Its inward offset by m
    # is x + y <= 1.98 - m sqrt(2), which still cuts the corner (1 - m, 1 - m) while
    # m < 0.02 / (2 - sqrt(2)) = 34 mm; beyond that the cut edge disappears.
    poly = SupportPolygon([[0, 0], [1, 0], [1, 0.98], [0.98, 1], [0, 1]])
    kept = poly.shrink(0.01)
    assert kept.vertices_m.shape == (5, 2)
    np.testing.assert_allclose(poly.signed_distance(kept.vertices_m), 0.01, atol=1e-12)
    gone = poly.shrink(0.05)
    assert gone.vertices_m.shape == (4, 2)
    assert box_of(gone) == pytest.approx((0.05, 0.95, 0.05, 0.95), abs=1e-12)
    assert gone.area_m2 == pytest.approx(0.81)


def test_nao_feet_polygons():
    left = np.array([0.0, 0.05, 0.0])
    right = np.array([0.0, -0.05, 0.0])
    double = SupportPolygon.from_feet(SupportPhase.DOUBLE, left, right)
    assert box_of(double) == pytest.approx((-0.048, 0.114, -0.098, 0.098))
    assert double.frame == "world"
    only_left = SupportPolygon.from_feet(SupportPhase.LEFT, left, right, frame="support")
    assert box_of(only_left) == pytest.approx((-0.048, 0.114, 0.05 - 0.038, 0.05 + 0.048))
    only_right = SupportPolygon.from_feet(SupportPhase.RIGHT, left, right)
    assert box_of(only_right) == pytest.approx((-0.048, 0.114, -0.05 - 0.048, -0.05 + 0.038))
    # The defaults are the robot constants.
    assert (NAO_SOLE.x_min_m, NAO_SOLE.x_max_m) == SOLE_X_M
    assert (NAO_SOLE.y_min_m, NAO_SOLE.y_max_m) == SOLE_Y_LEFT_M
    right_y = NAO_SOLE.corners_m("right")[:, 1]
    assert (right_y.min(), right_y.max()) == pytest.approx(SOLE_Y_RIGHT_M)


def test_rotated_and_staggered_feet():
    # Left foot turned 90 degrees left: its x extent becomes y.
    turned = SupportPolygon.from_foot("left", np.array([0.0, 0.0, math.pi / 2]))
    assert box_of(turned) == pytest.approx((-0.048, 0.038, -0.048, 0.114))
    # Left foot 10 cm ahead: the hull of both feet is a hexagon (two diagonal edges).
    hexagon = SupportPolygon.from_feet(
        SupportPhase.DOUBLE, np.array([0.1, 0.05, 0.0]), np.array([0.0, -0.05, 0.0])
    )
    assert hexagon.vertices_m.shape == (6, 2)
    assert hexagon.area_m2 == pytest.approx(0.162 * 0.196 + 0.1 * 0.196 - 0.1 * 0.110, rel=1e-9)
    # A point between the feet on the diagonal gap is inside the hull but not on either sole.
    gap = np.array([0.114 + 0.05, 0.0])
    assert hexagon.contains(gap)
    for side, pose in (("left", [0.1, 0.05, 0.0]), ("right", [0.0, -0.05, 0.0])):
        assert not SupportPolygon.from_foot(side, np.array(pose)).contains(gap)
    with pytest.raises(BalanceInputError):
        SupportPolygon.from_foot("middle", np.zeros(3))
    with pytest.raises(BalanceInputError):
        SupportPolygon.from_feet(SupportPhase.DOUBLE, np.array([0, np.nan, 0]), np.zeros(3))
    with pytest.raises(BalanceInputError):
        SoleRectangle(x_min_m=0.1, x_max_m=0.0)


def test_transformed_polygon_keeps_distances():
    poly = SupportPolygon.from_feet(
        SupportPhase.DOUBLE, np.array([0.02, 0.06, 0.1]), np.array([-0.01, -0.05, -0.2])
    )
    pose = np.array([0.3, -0.2, 0.7])
    moved = poly.transformed(pose, frame="other")
    c, s = math.cos(0.7), math.sin(0.7)
    point = np.array([0.05, 0.12])
    moved_point = np.array([[c, -s], [s, c]]) @ point + pose[:2]
    assert moved.signed_distance(moved_point) == pytest.approx(poly.signed_distance(point))
    assert moved.frame == "other" and moved.area_m2 == pytest.approx(poly.area_m2)


# -- properties ---------------------------------------------------------------------------------
coord = st.floats(-0.3, 0.3, allow_nan=False, allow_infinity=False)
points_st = st.lists(st.tuples(coord, coord), min_size=3, max_size=9)


def polygon_or_skip(points) -> SupportPolygon:
    pts = np.array(points, dtype=float)
    hull = convex_hull(pts)
    assume(hull.shape[0] >= 3)
    poly = SupportPolygon(pts)
    assume(poly.area_m2 > 1e-6)
    return poly


@settings(max_examples=150, deadline=None)
@given(points_st)
def test_hull_contains_its_points_and_is_convex(points):
    poly = polygon_or_skip(points)
    pts = np.array(points)
    assert np.all(poly.signed_distance(pts) >= -1e-9)
    v = poly.vertices_m
    e = np.roll(v, -1, axis=0) - v
    turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    assert np.all(turn > 0)  # strictly convex, counter-clockwise
    # Every vertex is one of the input points.
    assert all(np.min(np.linalg.norm(pts - vertex, axis=1)) == 0.0 for vertex in v)


@settings(max_examples=150, deadline=None)
@given(points_st, st.lists(st.tuples(coord, coord), min_size=1, max_size=20))
def test_distance_projection_and_halfspaces_agree(points, queries):
    poly = polygon_or_skip(points)
    q = np.array(queries)
    d = poly.signed_distance(q)
    proj = poly.project(q)
    a, b = poly.halfspaces()
    inside = np.all(q @ a.T <= b, axis=1)
    np.testing.assert_array_equal(poly.contains(q), inside)
    clear = np.abs(d) > 1e-12  # points on the boundary may round either way
    assert np.all((d >= 0)[clear] == inside[clear])
    # Outside: the distance is the distance to the projection, which lies on the boundary.
    out = ~inside
    np.testing.assert_allclose(-d[out], np.linalg.norm(q[out] - proj[out], axis=1), atol=1e-12)
    assert np.all(np.abs(poly.signed_distance(proj[out])) <= 1e-12)
    np.testing.assert_array_equal(proj[inside], q[inside])
    # Inside: moving by the distance along some normal reaches the boundary, no less.
    if np.any(inside):
        slack = b[None, :] - q[inside] @ a.T
        np.testing.assert_allclose(d[inside], slack.min(axis=1), atol=1e-12)
    # Nothing on the polygon is closer than the projection (vertices and edge midpoints).
    v = poly.vertices_m
    samples = np.concatenate([v, (v + np.roll(v, -1, axis=0)) / 2])
    for k in np.flatnonzero(out):
        nearest = np.min(np.linalg.norm(samples - q[k], axis=1))
        assert np.linalg.norm(proj[k] - q[k]) <= nearest + 1e-12


@settings(max_examples=150, deadline=None)
@given(points_st, st.floats(0.0, 0.2), st.lists(st.tuples(coord, coord), min_size=1, max_size=30))
def test_shrunk_polygon_is_exactly_the_points_that_deep(points, margin, queries):
    poly = polygon_or_skip(points)
    inner = poly.shrink(margin)
    q = np.concatenate([np.array(queries), poly.vertices_m.mean(axis=0, keepdims=True)])
    depth = poly.signed_distance(q)
    if inner.collapsed:
        # Nothing is that deep, and the point is the centroid.
        assert np.all(depth < margin + 1e-9)
        np.testing.assert_allclose(inner.centroid_m, poly.centroid_m)
        return
    clear = np.abs(depth - margin) > 1e-9
    np.testing.assert_array_equal(inner.contains(q)[clear], (depth >= margin)[clear])
    np.testing.assert_allclose(poly.signed_distance(inner.vertices_m), margin, atol=1e-9)


@settings(max_examples=150, deadline=None)
@given(points_st, points_st, st.tuples(coord, coord))
def test_halfplane_projection_is_nearest_feasible_point(points_a, points_b, target):
    pa, pb = polygon_or_skip(points_a), polygon_or_skip(points_b)
    rows = np.concatenate([pa.normals, pb.normals])
    bounds = np.concatenate([pa.offsets_m, pb.offsets_m])
    y = np.array(target)
    result = project_to_halfplanes(y, rows, bounds)
    # Brute force: a dense grid of the intersection plus both polygons' vertices.
    g = np.linspace(-0.3, 0.3, 121)
    grid = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    cand = np.concatenate([grid, pa.vertices_m, pb.vertices_m])
    feasible = cand[np.all(cand @ rows.T <= bounds + 1e-12, axis=1)]
    if result is None:
        assert feasible.shape[0] == 0
        return
    assert np.all(rows @ result <= bounds + 1e-9)
    if feasible.shape[0]:
        assert np.linalg.norm(result - y) <= np.min(np.linalg.norm(feasible - y, axis=1)) + 1e-9
