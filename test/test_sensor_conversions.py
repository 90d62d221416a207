"""PointCloud2 / LaserScan adapters: round trips, odd-but-valid layouts, and every rejection."""
from __future__ import annotations

import math
import time

from ellipsoid_nav.nav_conversions import yaw_to_quaternion
from ellipsoid_nav.sensor_conversions import (cloud_to_xy, CloudRejected, odometry_pose,
                                              ranges_to_scan, scan_to_xy, scan_to_xy_with_stats,
                                              xy_to_cloud)
from ellipsoid_perception.pipeline import clean_points
from nav_msgs.msg import Odometry
import numpy as np
from numpy.testing import assert_allclose
import pytest
from sensor_msgs.msg import PointCloud2, PointField

POINTS = np.array([[0.0, 0.0], [1.5, -2.25], [-3.0, 4.0], [10.0, 0.125]])


def make_cloud(points: np.ndarray, *, dtype: str = '<f4', pad_point: int = 0,
               pad_row: int = 0, height: int = 1, big_endian: bool = False,
               x_type: int | None = None) -> PointCloud2:
    """Build a cloud by hand with x, y (and an extra intensity byte) at chosen layouts."""
    item = np.dtype(dtype)
    size = item.itemsize
    point_step = 2 * size + 1 + pad_point         # x, y, one uint8 'i', padding
    width = points.shape[0] // height
    row_step = width * point_step + pad_row
    data = bytearray(row_step * height)
    order = '>' if big_endian else '<'
    typed = np.dtype(order + item.str[1:])
    for row in range(height):
        for col in range(width):
            base = row * row_step + col * point_step
            x, y = points[row * width + col]
            data[base:base + size] = np.array(x, typed).tobytes()
            data[base + size:base + 2 * size] = np.array(y, typed).tobytes()
            data[base + 2 * size] = 7
    datatype = PointField.FLOAT32 if size == 4 else PointField.FLOAT64
    msg = PointCloud2(height=height, width=width, point_step=point_step, row_step=row_step,
                      is_bigendian=big_endian, is_dense=True)
    msg.fields = [
        PointField(name='x', offset=0, datatype=x_type or datatype, count=1),
        PointField(name='y', offset=size, datatype=datatype, count=1),
        PointField(name='i', offset=2 * size, datatype=PointField.UINT8, count=1),
    ]
    msg.data = bytes(data)
    return msg


def test_round_trip_xy_to_cloud():
    msg = xy_to_cloud(POINTS, 'odom', 12.5)
    assert msg.header.frame_id == 'odom'
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)
    assert msg.height == 1 and msg.width == 4 and msg.is_dense and not msg.is_bigendian
    assert [f.name for f in msg.fields] == ['x', 'y', 'z']
    xy = cloud_to_xy(msg)
    assert xy.dtype == np.float64 and xy.shape == (4, 2)
    assert_allclose(xy, POINTS, atol=1e-6)


def test_empty_cloud_is_valid():
    xy = cloud_to_xy(xy_to_cloud(np.zeros((0, 2)), 'odom', 0.0))
    assert xy.shape == (0, 2)


def test_padded_row_step_organized_cloud():
    msg = make_cloud(POINTS, pad_point=3, pad_row=5, height=2)
    assert msg.row_step > msg.width * msg.point_step
    xy = cloud_to_xy(msg)
    assert_allclose(xy, POINTS, atol=1e-6)


def test_float64_coordinates():
    points = POINTS + 1e-9  # survives only in float64
    xy = cloud_to_xy(make_cloud(points, dtype='<f8'))
    assert_allclose(xy, points, rtol=0, atol=1e-12)


def test_big_endian_decoded_and_message_unchanged():
    msg = make_cloud(POINTS, big_endian=True, pad_row=2, height=2)
    before = bytes(msg.data)
    xy = cloud_to_xy(msg)
    assert_allclose(xy, POINTS, atol=1e-6)
    assert bytes(msg.data) == before
    # Read as little-endian the same bytes would be garbage: the flag really is honoured.
    msg.is_bigendian = False
    wrong = cloud_to_xy(msg)
    assert not np.allclose(wrong, POINTS, atol=1e-3)


def test_nonfinite_points_are_left_to_the_core_even_if_dense_claimed():
    """Decoding keeps every point; the core's clean_points is the one place that drops."""
    points = POINTS.copy()
    points[1, 0] = np.nan
    points[2, 1] = np.inf
    msg = make_cloud(points)
    assert msg.is_dense
    xy = cloud_to_xy(msg)
    assert xy.shape == (4, 2)
    assert np.isnan(xy[1, 0]) and np.isinf(xy[2, 1])
    assert_allclose(xy[[0, 3]], POINTS[[0, 3]], atol=1e-6)


def test_large_cloud_is_not_capped_by_decoding():
    points = np.column_stack((np.arange(30000.0), np.zeros(30000)))
    assert_allclose(cloud_to_xy(xy_to_cloud(points, 'odom', 0.0))[:, 0], points[:, 0])


def _mutate(name: str) -> PointCloud2:
    msg = make_cloud(POINTS)
    if name == 'point_step_zero':
        msg.point_step = 0
    elif name == 'short_row_step':
        msg.row_step = msg.width * msg.point_step - 1
    elif name == 'short_data':
        msg.data = bytes(msg.data)[:-1]
    elif name == 'bad_datatype':
        msg.fields[2].datatype = 9
    elif name == 'zero_datatype':
        msg.fields[2].datatype = 0
    elif name == 'field_overflow':
        msg.fields[2].offset = msg.point_step
    elif name == 'count_overflow':
        msg.fields[1].count = 3
    elif name == 'missing_x':
        msg.fields = [f for f in msg.fields if f.name != 'x']
    elif name == 'missing_y':
        msg.fields[1].name = 'z'
    elif name == 'x_int8':
        msg.fields[0].datatype = PointField.INT8
    elif name == 'height_lies':
        msg.height = 5
    return msg


@pytest.mark.parametrize('case, reason', [
    ('point_step_zero', 'point_step'), ('short_row_step', 'row_step'),
    ('short_data', 'short_data'), ('bad_datatype', 'datatype'), ('zero_datatype', 'datatype'),
    ('field_overflow', 'field_overflow'), ('count_overflow', 'field_overflow'),
    ('missing_x', 'missing_field'), ('missing_y', 'missing_field'), ('x_int8', 'field_type'),
    ('height_lies', 'short_data'),
])
def test_invalid_clouds_rejected_with_reason(case, reason):
    with pytest.raises(CloudRejected) as info:
        cloud_to_xy(_mutate(case))
    assert info.value.reason == reason
    assert isinstance(info.value, ValueError)
    assert str(info.value)


def make_scan(ranges, angle_min=-1.0, increment=0.5, range_min=0.1, range_max=10.0):
    return ranges_to_scan(ranges, angle_min, increment, range_min, range_max, 'laser', 3.0)


def test_scan_to_points_in_scan_frame():
    ranges = [1.0, 2.0, 3.0, 4.0, 5.0]
    xy = scan_to_xy(make_scan(ranges))
    angles = -1.0 + 0.5 * np.arange(5)
    assert_allclose(xy, np.column_stack((ranges * np.cos(angles), ranges * np.sin(angles))),
                    atol=1e-6)


def test_scan_invalid_readings_dropped():
    ranges = [1.0, math.inf, math.nan, 0.0, 0.05, 11.0, -1.0, 2.0]
    xy, stats = scan_to_xy_with_stats(make_scan(ranges, increment=0.25))
    assert xy.shape == (2, 2)
    assert stats.n_nonfinite == 6
    assert_allclose(np.hypot(xy[:, 0], xy[:, 1]), [1.0, 2.0], atol=1e-6)


@pytest.mark.parametrize('mutation', ['inconsistent', 'zero', 'nan', 'limits'])
def test_bad_scans_rejected(mutation):
    msg = make_scan([1.0] * 100, increment=0.01)
    if mutation == 'inconsistent':
        msg.angle_increment = 0.005  # grid says 199 readings, array has 100
        expected = 'angle_increment'
    elif mutation == 'zero':
        msg.angle_increment = 0.0
        expected = 'angle_increment'
    elif mutation == 'nan':
        msg.angle_increment = math.nan
        expected = 'angle_increment'
    else:
        msg.range_max = 0.0
        expected = 'range_limits'
    with pytest.raises(CloudRejected) as info:
        scan_to_xy(msg)
    assert info.value.reason == expected


def test_large_scan_capped_before_its_beams_become_points():
    """A 100 000-beam scan: the cap of clean_points, applied to the readings, and cheap."""
    n = 100_000
    rng = np.random.default_rng(5)
    ranges = 2.0 + rng.random(n)
    ranges[::9] = math.inf                              # some beams without a return
    msg = make_scan(ranges, angle_min=-math.pi, increment=2 * math.pi / n)
    elapsed = []
    for _ in range(5):
        started = time.perf_counter()
        xy, stats = scan_to_xy_with_stats(msg, 2000)
        elapsed.append(time.perf_counter() - started)
    full, full_stats = scan_to_xy_with_stats(msg)
    assert xy.shape[0] <= 2000 and full.shape[0] == n - stats.n_nonfinite
    assert_allclose(xy, clean_points(full, 2000)[0], rtol=0, atol=0)   # the very same points
    assert stats.n_capped == full.shape[0] - xy.shape[0] and full_stats.n_capped == 0
    assert stats.n_nonfinite == full_stats.n_nonfinite == len(range(0, n, 9))
    assert scan_to_xy(msg, 2000).shape == xy.shape
    assert min(elapsed) < 0.05, f'{min(elapsed) * 1e3:.1f} ms to decode 100 000 beams'


def test_scan_off_by_one_grid_accepted():
    msg = make_scan([1.0] * 100, increment=0.01)
    msg.angle_max = msg.angle_min + 0.01 * 100  # driver convention: one past the end
    assert scan_to_xy(msg).shape == (100, 2)


def _odometry(x: float, y: float, yaw: float) -> Odometry:
    msg = Odometry()
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation = yaw_to_quaternion(yaw)
    return msg


def test_odometry_pose_and_its_rejections():
    assert_allclose(odometry_pose(_odometry(1.5, -2.0, 0.7)), (1.5, -2.0, 0.7), atol=1e-12)
    bad = _odometry(math.nan, 0.0, 0.0)
    with pytest.raises(CloudRejected) as info:
        odometry_pose(bad)
    assert info.value.reason == 'odom_nonfinite'
    zero = _odometry(0.0, 0.0, 0.0)
    zero.pose.pose.orientation.w = 0.0
    with pytest.raises(CloudRejected) as info:
        odometry_pose(zero)
    assert info.value.reason == 'odom_quaternion'
