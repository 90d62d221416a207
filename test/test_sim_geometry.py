"""Exact polygon geometry of the sim: containment, distances, disc clearance, rays, sampling."""
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from sim_world import geometry
from sim_world.obstacles import box_polygon, l_polygon, plus_polygon

PLUS = plus_polygon(2.0, 0.4)          # bars 2.0 x 0.4 m crossing at the origin
WALL = box_polygon(4.0, 0.4)           # x in [-2, 2], y in [-0.2, 0.2]


def test_polygon_area_and_perimeter():
    assert geometry.polygon_area(PLUS) == pytest.approx(2 * 2.0 * 0.4 - 0.4 * 0.4)
    assert geometry.polygon_area(WALL[::-1]) == pytest.approx(1.6)   # orientation-free
    assert geometry.polygon_area(l_polygon(1.2, 1.6, 0.4)) == pytest.approx(0.48 + 0.64 - 0.16)
    assert geometry.polygon_perimeter(WALL) == pytest.approx(8.8)


def test_points_in_non_convex_polygon():
    points = np.array([[0.0, 0.0], [0.9, 0.1], [0.1, -0.9], [0.6, 0.6], [-0.5, 0.5],
                       [1.1, 0.0], [0.0, 1.05]])
    assert geometry.points_in_polygon(points, PLUS).tolist() == [
        True, True, True, False, False, False, False]


def test_signed_distance_inside_and_outside():
    points = np.array([[3.0, 0.0], [0.0, 1.2], [0.0, 0.0], [3.0, 1.2]])
    assert_allclose(geometry.signed_distance(points, WALL),
                    [1.0, 1.0, -0.2, math.hypot(1.0, 1.0)])


def test_disc_touching_a_wall_is_a_collision_and_clearance_is_exact():
    radius = 0.2
    assert geometry.disc_clearance((0.0, 0.4), radius, [WALL]) == pytest.approx(0.0, abs=1e-12)
    assert geometry.disc_clearance((0.0, 0.45), radius, [WALL]) == pytest.approx(0.05)
    assert geometry.disc_clearance((0.0, 0.3), radius, [WALL]) == pytest.approx(-0.1)
    # beyond the wall's corner (2, 0.2) the nearest feature is the corner itself
    assert geometry.disc_clearance((2.3, 0.6), radius, [WALL]) == pytest.approx(0.3)
    assert geometry.disc_clearance((0.0, 0.0), radius, []) == math.inf


def test_disc_inside_the_notch_of_a_plus():
    radius = 0.2
    # notch = quadrant x > 0.2, y > 0.2 between two arms; faces 0.3 m away, corner 0.42 m
    assert geometry.disc_clearance((0.5, 0.5), radius, [PLUS]) == pytest.approx(0.1)
    assert geometry.disc_clearance((0.4, 0.4), radius, [PLUS]) == pytest.approx(0.0, abs=1e-12)
    assert geometry.disc_clearance((0.35, 0.6), radius, [PLUS]) == pytest.approx(-0.05)
    # centre inside an arm: 0.2 m to the arm's faces and end
    assert geometry.disc_clearance((0.8, 0.0), radius, [PLUS]) == pytest.approx(-0.4)


def test_polygons_distance_detects_crossing_bars_without_vertices_inside():
    bar_x, bar_y = box_polygon(2.0, 0.2), box_polygon(0.2, 2.0)
    assert geometry.polygons_distance(bar_x, bar_y) == 0.0
    far = geometry.transform(box_polygon(1.0, 1.0), 3.0, 0.0, 0.0)
    assert geometry.polygons_distance(WALL, far) == pytest.approx(0.5)


def test_cast_rays_hits_first_segment_and_misses_the_rest():
    near = geometry.transform(box_polygon(1.0, 1.0), 2.5, 0.0, 0.0)   # x in [2, 3]
    far = geometry.transform(box_polygon(1.0, 1.0), 5.5, 0.0, 0.0)    # x in [5, 6]
    seg_a, seg_b = geometry.polygons_to_segments([far, near])
    angles = np.array([0.0, np.pi, np.pi / 2, math.atan2(0.4, 2.0)])
    distances, index = geometry.cast_rays((0.0, 0.0), angles, seg_a, seg_b)
    assert distances[0] == pytest.approx(2.0)
    assert index[0] >= 4                                  # an edge of `near` (stacked second)
    assert math.isinf(distances[1]) and index[1] == -1   # behind the sensor
    assert math.isinf(distances[2])                       # parallel to / beside everything
    assert distances[3] == pytest.approx(math.hypot(2.0, 0.4))


def test_area_sampling_is_deterministic_inside_and_exact_in_count():
    points = geometry.sample_area(PLUS, 214)
    assert points.shape == (214, 2)
    assert geometry.points_in_polygon(points, PLUS).all()
    assert_allclose(points, geometry.sample_area(PLUS, 214))
    # spread over the whole shape: every arm gets a share
    assert (points[:, 0] > 0.5).sum() > 20 and (points[:, 1] < -0.5).sum() > 20


def test_edge_sampling_lies_on_the_boundary():
    points = geometry.sample_edges(PLUS, 100)
    assert points.shape == (100, 2)
    assert_allclose(geometry.distance_to_boundary(points, PLUS), 0.0, atol=1e-12)


def test_stacked_signed_distances_match_the_per_polygon_ones():
    rng = np.random.default_rng(3)
    polygons = [PLUS, WALL, geometry.transform(l_polygon(1.2, 1.6, 0.4), 1.0, -1.0, 0.7)]
    for point in rng.uniform(-2.5, 2.5, size=(200, 2)):
        expected = [geometry.signed_distance(point[None], poly)[0] for poly in polygons]
        assert_allclose(geometry.signed_distances_to_polygons(point, polygons), expected,
                        atol=1e-12)
