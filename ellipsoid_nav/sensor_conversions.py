"""
Sensor message adapters: PointCloud2 / LaserScan <-> (n, 2) numpy point arrays.

The perception core only sees ``float64`` (n, 2) arrays in the fixed frame; this module is the
one place that knows the wire formats. Unlike ``sensor_msgs_py.point_cloud2`` it validates every
cloud before touching its bytes (a malformed message from another robot stack must not crash
the node or read garbage), honours ``row_step`` (clouds may pad their rows) and never byteswaps
the message's buffer in place (big-endian data is converted into a fresh array, so a message
shared with other callbacks or a bag writer stays untouched).

Decoding does not clean: a cloud's NaN/inf points (``is_dense`` is never trusted) and the
``max_points`` cap are left to ``ellipsoid_perception.pipeline.clean_points``, the one place
that does both, because every caller of the core (node, replay, closed loop, benchmarks) goes
through it. A scan's invalid readings are dropped here: they are not points at all. A scan may
also be capped here, before its beams become points (``max_points``): the same strided rule on
the same valid readings, so the core then receives exactly the points it would have kept.

No rclpy import: message types only, so replay tools and tests use it without a ROS graph.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

from builtin_interfaces.msg import Time
from ellipsoid_common.sampling import strided_subsample
from ellipsoid_nav.nav_conversions import quaternion_to_yaw, seconds_to_stamp
from nav_msgs.msg import Odometry
import numpy as np
from sensor_msgs.msg import LaserScan, PointCloud2, PointField
from std_msgs.msg import Header

# PointField datatype -> (numpy kind with no byte order, size [bytes]).
_FIELD_TYPES: dict[int, tuple[str, int]] = {
    PointField.INT8: ('i1', 1),
    PointField.UINT8: ('u1', 1),
    PointField.INT16: ('i2', 2),
    PointField.UINT16: ('u2', 2),
    PointField.INT32: ('i4', 4),
    PointField.UINT32: ('u4', 4),
    PointField.FLOAT32: ('f4', 4),
    PointField.FLOAT64: ('f8', 8),
}
_COORDINATE_TYPES = (PointField.FLOAT32, PointField.FLOAT64)


def _stamp(stamp: Time | float) -> Time:
    """Accept a ``builtin_interfaces/Time`` or seconds."""
    return stamp if isinstance(stamp, Time) else seconds_to_stamp(stamp)


class CloudRejected(ValueError):
    """
    A sensor message that cannot be decoded safely; ``reason`` is a short stable key.

    :param reason: short machine-friendly key used for counters (``'point_step'``,
        ``'short_data'``, ...).
    :param detail: human-readable explanation for the log.
    """

    def __init__(self, reason: str, detail: str = '') -> None:
        super().__init__(f'{reason}: {detail}' if detail else reason)
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class CloudStats:
    """What decoding a scan dropped (for the node's diagnostics)."""

    n_input: int = 0      # scan readings in the message
    n_nonfinite: int = 0  # dropped: invalid readings (inf/NaN, 0, outside the range limits)
    n_capped: int = 0     # valid readings dropped by the max_points cap


# ----------------------------------------------------------------------------- PointCloud2

def xy_to_cloud(points_xy: np.ndarray, frame_id: str, stamp: Time | float) -> PointCloud2:
    """
    Pack (n, 2) points into a dense little-endian x, y, z float32 cloud with z = 0.

    :param points_xy: (n, 2) array of points [m].
    :param frame_id: the frame the points are expressed in.
    :param stamp: ``builtin_interfaces/Time`` or seconds.
    """
    xy = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    packed = np.zeros((xy.shape[0], 3), dtype='<f4')
    packed[:, :2] = xy
    msg = PointCloud2()
    msg.header = Header(frame_id=frame_id, stamp=_stamp(stamp))
    msg.height = 1
    msg.width = xy.shape[0]
    msg.fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, name in enumerate(('x', 'y', 'z'))]
    msg.is_bigendian = False
    msg.point_step = 12
    msg.row_step = 12 * xy.shape[0]
    msg.data = packed.tobytes()
    msg.is_dense = True
    return msg


def _validate_layout(msg: PointCloud2) -> None:
    """Check the sizes that make a strided read stay inside ``data``."""
    if msg.point_step <= 0:
        raise CloudRejected('point_step', f'point_step is {msg.point_step}, must be > 0')
    if msg.row_step < msg.width * msg.point_step:
        raise CloudRejected('row_step', f'row_step {msg.row_step} < width {msg.width} * '
                                        f'point_step {msg.point_step}')
    needed = msg.row_step * msg.height
    if len(msg.data) < needed:
        raise CloudRejected('short_data', f'data has {len(msg.data)} bytes, row_step * height '
                                          f'needs {needed}')


def _validate_fields(fields: Sequence[PointField], point_step: int) -> dict[str, PointField]:
    """Check every field and return x and y by name."""
    by_name: dict[str, PointField] = {}
    for field in fields:
        if field.datatype not in _FIELD_TYPES:
            raise CloudRejected('datatype', f'field {field.name!r} has datatype '
                                            f'{field.datatype}, must be 1..8')
        size = _FIELD_TYPES[field.datatype][1]
        if field.offset + size * field.count > point_step:
            raise CloudRejected('field_overflow', f'field {field.name!r} ends at byte '
                                                  f'{field.offset + size * field.count} > '
                                                  f'point_step {point_step}')
        if field.name in by_name and field.name in ('x', 'y'):
            raise CloudRejected('duplicate_field', f'field {field.name!r} appears twice')
        by_name[field.name] = field
    for name in ('x', 'y'):
        if name not in by_name:
            raise CloudRejected('missing_field', f'no {name!r} field')
        field = by_name[name]
        if field.datatype not in _COORDINATE_TYPES or field.count < 1:
            raise CloudRejected('field_type', f'field {name!r} must be FLOAT32/FLOAT64 with '
                                              f'count >= 1 (datatype {field.datatype}, '
                                              f'count {field.count})')
    return {'x': by_name['x'], 'y': by_name['y']}


def _read_field(msg: PointCloud2, field: PointField) -> np.ndarray:
    """
    Return one coordinate of every point as a fresh native float64 (height * width) array.

    A strided view over ``data`` (row stride ``row_step``, point stride ``point_step``) reads
    padded rows correctly without a Python loop; ``astype`` copies, so a big-endian cloud is
    converted without ever byteswapping the message's own buffer.
    """
    kind, _ = _FIELD_TYPES[field.datatype]
    dtype = np.dtype(('>' if msg.is_bigendian else '<') + kind)
    view = np.ndarray(shape=(msg.height, msg.width), dtype=dtype, buffer=msg.data,
                      offset=field.offset, strides=(msg.row_step, msg.point_step))
    return view.astype(np.float64).reshape(-1)


def cloud_to_xy(msg: PointCloud2) -> np.ndarray:
    """
    Validate a cloud, then return the x, y of every point as an (n, 2) float64 array.

    Every point is returned, NaN/inf ones too (the core drops them, see the module
    docstring). A zero-point cloud is valid (empty array).

    :param msg: any ``PointCloud2`` (organized or not, padded rows, either byte order).
    :raises CloudRejected: when the layout or the fields make the cloud unreadable.
    """
    _validate_layout(msg)
    fields = _validate_fields(msg.fields, msg.point_step)
    if msg.width * msg.height == 0:
        return np.zeros((0, 2))
    return np.column_stack((_read_field(msg, fields['x']), _read_field(msg, fields['y'])))


# ----------------------------------------------------------------------------- LaserScan

def _validate_scan(msg: LaserScan, n_ranges: int) -> None:
    """Check the angle grid and the range limits of a scan."""
    increment = float(msg.angle_increment)
    if not math.isfinite(increment) or increment == 0.0:
        raise CloudRejected('angle_increment', f'angle_increment is {increment}')
    if not (math.isfinite(msg.angle_min) and math.isfinite(msg.angle_max)):
        raise CloudRejected('angle_range', 'angle_min/angle_max not finite')
    expected = (msg.angle_max - msg.angle_min) / increment + 1.0
    tolerance = 1.0 + 0.01 * n_ranges  # drivers differ by one reading at the end
    if n_ranges > 0 and abs(expected - n_ranges) > tolerance:
        raise CloudRejected('angle_increment', f'(angle_max - angle_min) / angle_increment + 1 '
                                               f'= {expected:.1f} but {n_ranges} ranges')
    if not (math.isfinite(msg.range_min) and math.isfinite(msg.range_max)
            and 0.0 <= msg.range_min < msg.range_max):
        raise CloudRejected('range_limits', f'range_min {msg.range_min}, range_max '
                                            f'{msg.range_max}')


def scan_to_xy_with_stats(msg: LaserScan, max_points: int = 0
                          ) -> tuple[np.ndarray, CloudStats]:
    """
    Convert a scan to (n, 2) points in the scan's own frame, with what was dropped.

    Readings that are inf/NaN, 0 or outside ``[range_min, range_max]`` are dropped (REP 117
    uses inf/NaN for "no return"); they count as ``n_nonfinite``. With ``max_points`` > 0 the
    valid readings are then capped by :func:`~ellipsoid_common.sampling.strided_subsample`
    (the rule ``clean_points`` applies to clouds) before any trigonometry, so the cost of a
    100 000-beam scan is that of the points kept; they count as ``n_capped``.

    :raises CloudRejected: when the angle grid does not match the number of ranges.
    """
    ranges = np.asarray(msg.ranges, dtype=np.float64)
    _validate_scan(msg, ranges.size)
    with np.errstate(invalid='ignore'):
        valid = (np.isfinite(ranges) & (ranges > 0.0)
                 & (ranges >= msg.range_min) & (ranges <= msg.range_max))
    indices = np.flatnonzero(valid)
    kept = strided_subsample(indices, max_points)
    r, a = ranges[kept], msg.angle_min + msg.angle_increment * kept
    xy = np.column_stack((r * np.cos(a), r * np.sin(a)))
    return xy, CloudStats(n_input=int(ranges.size), n_nonfinite=int(ranges.size - indices.size),
                          n_capped=int(indices.size - kept.size))


def scan_to_xy(msg: LaserScan, max_points: int = 0) -> np.ndarray:
    """
    Convert a scan to (n, 2) points [m] in the scan's own frame (invalid readings dropped).

    :param max_points: cap on the points (0: none), as :func:`scan_to_xy_with_stats`.
    :raises CloudRejected: when the angle grid does not match the number of ranges.
    """
    return scan_to_xy_with_stats(msg, max_points)[0]


def ranges_to_scan(ranges: Sequence[float] | np.ndarray, angle_min: float,
                   angle_increment: float, range_min: float, range_max: float,
                   frame_id: str, stamp: Time | float) -> LaserScan:
    """
    Build a ``LaserScan`` from ranges [m] on the grid ``angle_min + i * angle_increment``.

    ``angle_max`` is the angle of the last reading, so :func:`scan_to_xy` accepts it. Use inf
    for "no return" (REP 117).
    """
    values = np.asarray(ranges, dtype=np.float32).reshape(-1)
    msg = LaserScan()
    msg.header = Header(frame_id=frame_id, stamp=_stamp(stamp))
    msg.angle_min = float(angle_min)
    msg.angle_max = float(angle_min + angle_increment * max(values.size - 1, 0))
    msg.angle_increment = float(angle_increment)
    msg.time_increment = 0.0
    msg.scan_time = 0.0
    msg.range_min = float(range_min)
    msg.range_max = float(range_max)
    msg.ranges = values.tolist()
    return msg


# ----------------------------------------------------------------------------- odometry

def odometry_pose(msg: Odometry) -> tuple[float, float, float]:
    """
    Return ``(x [m], y [m], yaw [rad])`` of an odometry message, checked.

    :raises CloudRejected: on a non-finite pose (``'odom_nonfinite'``) or a zero quaternion
        (``'odom_quaternion'``), which a yaw alone could not reveal.
    """
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    values = (p.x, p.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise CloudRejected('odom_nonfinite', 'odometry pose has NaN/inf')
    if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-12:
        raise CloudRejected('odom_quaternion', 'odometry orientation is a zero quaternion')
    return float(p.x), float(p.y), quaternion_to_yaw(q)
