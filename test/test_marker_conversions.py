"""Markers for tracked ellipses and ground-truth polygons (DESIGN §4)."""
from __future__ import annotations

import math

from ellipsoid_common.track import Track
from ellipsoid_nav.marker_conversions import id_color, polygons_to_markers, tracks_to_markers
import numpy as np
from numpy.testing import assert_allclose
from visualization_msgs.msg import Marker

TRACKS = [
    Track(id=3, stamp=5.0, cx=1.0, cy=2.0, r1=0.5, r2=1.5, theta=0.7, vx=1.0, vy=-2.0),
    Track(id=8, stamp=5.0, cx=-4.0, cy=0.0, r1=0.2, r2=0.3, theta=2.5),
]


def _yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def test_deleteall_first_then_three_markers_per_track():
    array = tracks_to_markers(TRACKS, 'odom', 5.25)
    markers = array.markers
    assert markers[0].action == Marker.DELETEALL
    assert len(markers) == 1 + 3 * len(TRACKS)
    for marker in markers:
        assert marker.header.frame_id == 'odom'
        assert (marker.header.stamp.sec, marker.header.stamp.nanosec) == (5, 250_000_000)
    kinds = [(m.ns, m.type, m.id) for m in markers[1:]]
    assert kinds == [('ellipses', Marker.CYLINDER, 3), ('velocity', Marker.ARROW, 3),
                     ('ids', Marker.TEXT_VIEW_FACING, 3),
                     ('ellipses', Marker.CYLINDER, 8), ('velocity', Marker.ARROW, 8),
                     ('ids', Marker.TEXT_VIEW_FACING, 8)]


def test_ellipse_scale_and_yaw():
    ellipse, arrow, text = tracks_to_markers(TRACKS[:1], 'odom', 0.0).markers[1:]
    assert_allclose([ellipse.scale.x, ellipse.scale.y], [3.0, 1.0])
    assert 0.0 < ellipse.scale.z < 0.2
    assert_allclose(_yaw(ellipse.pose.orientation), 0.7)
    assert_allclose([ellipse.pose.position.x, ellipse.pose.position.y], [1.0, 2.0])
    start, end = arrow.points
    assert_allclose([start.x, start.y, end.x, end.y], [1.0, 2.0, 2.0, 0.0])
    assert text.text == '3'


def test_empty_track_list_only_deleteall():
    markers = tracks_to_markers([], 'odom', 0.0).markers
    assert len(markers) == 1 and markers[0].action == Marker.DELETEALL


def test_colours_stable_per_id_and_distinct():
    first = tracks_to_markers(TRACKS, 'odom', 0.0).markers[1]
    moved = Track(id=3, stamp=9.0, cx=9.0, cy=9.0, r1=1.0, r2=1.0, theta=0.0)
    again = tracks_to_markers([moved], 'odom', 9.0).markers[1]
    assert (first.color.r, first.color.g, first.color.b) == (again.color.r, again.color.g,
                                                             again.color.b)
    colours = {tuple(round(c, 3) for c in (col.r, col.g, col.b))
               for col in (id_color(i) for i in range(10))}
    assert len(colours) == 10


def test_polygons_closed_line_strips():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    markers = polygons_to_markers([(4, square), (5, square + 3.0)], 'odom', 1.0).markers
    assert markers[0].action == Marker.DELETEALL
    assert [m.type for m in markers[1:]] == [Marker.LINE_STRIP] * 2
    assert [m.ns for m in markers[1:]] == ['ground_truth'] * 2
    strip = markers[1]
    assert strip.id == 4 and len(strip.points) == 5
    assert (strip.points[0].x, strip.points[0].y) == (strip.points[-1].x, strip.points[-1].y)
    assert strip.scale.x > 0.0
