"""
MarkerArray adapters (DESIGN §4): tracked ellipses and true polygons for RViz / Foxglove.

Each array starts with a ``DELETEALL`` so a viewer never keeps ellipses of tracks that ended.
Per track: a flat ``CYLINDER`` (ns ``ellipses``), an ``ARROW`` for the velocity over 1 s
(ns ``velocity``) and a ``TEXT_VIEW_FACING`` with the id (ns ``ids``); marker id = track id, so
one obstacle keeps its colour and its markers from frame to frame.

No rclpy import: message types only.
"""
from __future__ import annotations

import colorsys
from typing import Sequence

from builtin_interfaces.msg import Time
from ellipsoid_common.track import Track
from ellipsoid_nav.nav_conversions import seconds_to_stamp, yaw_to_quaternion
from geometry_msgs.msg import Point, Quaternion
import numpy as np
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

ELLIPSE_HEIGHT = 0.05       # cylinder thickness [m] (flat disc)
ELLIPSE_ALPHA = 0.5         # fill opacity of the ellipse disc
ARROW_SHAFT = 0.05          # arrow shaft diameter [m]
ARROW_HEAD = 0.12           # arrow head diameter [m]
ARROW_HEAD_LENGTH = 0.15    # arrow head length [m]
VELOCITY_HORIZON = 1.0      # arrow length = velocity * this [s]
TEXT_HEIGHT = 0.3           # id label height [m]
LINE_WIDTH = 0.05           # ground-truth polygon line width [m]
_GOLDEN_RATIO = 0.618033988749895


def _stamp(stamp: Time | float) -> Time:
    """Accept a ``builtin_interfaces/Time`` or seconds."""
    return stamp if isinstance(stamp, Time) else seconds_to_stamp(stamp)


def id_color(track_id: int, alpha: float = 1.0) -> ColorRGBA:
    """
    Return a colour that depends only on the id: hues spread by the golden ratio.

    Consecutive ids get far-apart hues; the same id gets the same colour in every frame and in
    every process (no Python ``hash`` randomisation involved).
    """
    hue = (int(track_id) * _GOLDEN_RATIO) % 1.0
    red, green, blue = colorsys.hsv_to_rgb(hue, 0.75, 0.95)
    return ColorRGBA(r=red, g=green, b=blue, a=float(alpha))


def _delete_all(header: Header, ns: str = '') -> Marker:
    marker = Marker(header=header, ns=ns, id=0)
    marker.action = Marker.DELETEALL
    return marker


def _ellipse_marker(track: Track, header: Header) -> Marker:
    """Flat cylinder: x scale along the r2 axis (rotated by theta), y along r1."""
    marker = Marker(header=header, ns='ellipses', id=int(track.id), type=Marker.CYLINDER,
                    action=Marker.ADD)
    marker.pose.position = Point(x=float(track.cx), y=float(track.cy), z=0.0)
    marker.pose.orientation = yaw_to_quaternion(float(track.theta))
    marker.scale.x = 2.0 * float(track.r2)
    marker.scale.y = 2.0 * float(track.r1)
    marker.scale.z = ELLIPSE_HEIGHT
    marker.color = id_color(track.id, ELLIPSE_ALPHA)
    return marker


def _velocity_marker(track: Track, header: Header) -> Marker:
    """Arrow from the centre to where the centre is in ``VELOCITY_HORIZON`` seconds."""
    marker = Marker(header=header, ns='velocity', id=int(track.id), type=Marker.ARROW,
                    action=Marker.ADD)
    start = Point(x=float(track.cx), y=float(track.cy), z=ELLIPSE_HEIGHT)
    end = Point(x=float(track.cx + track.vx * VELOCITY_HORIZON),
                y=float(track.cy + track.vy * VELOCITY_HORIZON), z=ELLIPSE_HEIGHT)
    marker.points = [start, end]
    marker.scale.x = ARROW_SHAFT
    marker.scale.y = ARROW_HEAD
    marker.scale.z = ARROW_HEAD_LENGTH
    marker.color = id_color(track.id)
    return marker


def _id_marker(track: Track, header: Header) -> Marker:
    marker = Marker(header=header, ns='ids', id=int(track.id), type=Marker.TEXT_VIEW_FACING,
                    action=Marker.ADD)
    marker.pose.position = Point(x=float(track.cx), y=float(track.cy), z=TEXT_HEIGHT)
    marker.scale.z = TEXT_HEIGHT
    marker.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
    marker.text = str(int(track.id))
    return marker


def tracks_to_markers(tracks: Sequence[Track], frame_id: str, stamp: Time | float
                      ) -> MarkerArray:
    """
    Build the ``/ellipses/markers`` array: DELETEALL, then 3 markers per track.

    :param tracks: the tracks of one frame (fixed frame coordinates).
    :param frame_id: the fixed frame (``odom``).
    :param stamp: the source cloud stamp (``Time`` or seconds).
    """
    header = Header(frame_id=frame_id, stamp=_stamp(stamp))
    markers = [_delete_all(header)]
    for track in tracks:
        markers.extend((_ellipse_marker(track, header), _velocity_marker(track, header),
                        _id_marker(track, header)))
    return MarkerArray(markers=markers)


def polygons_to_markers(polygons: Sequence[tuple[int, np.ndarray]], frame_id: str,
                        stamp: Time | float, ns: str = 'ground_truth') -> MarkerArray:
    """
    Build a MarkerArray of closed outlines: DELETEALL, then one LINE_STRIP per polygon.

    :param polygons: ``(id, vertices (k, 2) [m])`` pairs; the strip repeats the first vertex.
    :param frame_id: frame of the vertices.
    :param stamp: ``Time`` or seconds.
    :param ns: marker namespace (also used by the DELETEALL).
    """
    header = Header(frame_id=frame_id, stamp=_stamp(stamp))
    markers = [_delete_all(header, ns)]
    for polygon_id, vertices in polygons:
        xy = np.asarray(vertices, dtype=np.float64).reshape(-1, 2)
        if xy.shape[0] == 0:
            continue
        closed = np.vstack((xy, xy[:1]))
        marker = Marker(header=header, ns=ns, id=int(polygon_id), type=Marker.LINE_STRIP,
                        action=Marker.ADD)
        marker.pose.orientation = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        marker.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in closed]
        marker.scale.x = LINE_WIDTH
        marker.color = id_color(polygon_id)
        markers.append(marker)
    return MarkerArray(markers=markers)
