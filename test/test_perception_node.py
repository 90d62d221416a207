"""
perception_node in-process over DDS: good clouds in, ellipses out; bad input never stops it.

One node under test and one tester node share a private rclpy ``Context`` and a
``MultiThreadedExecutor`` spun in a background thread; every wait is a condition loop with a
timeout. Sensor topics are best effort, so inputs are re-published (with fresh stamps) until the
expected effect is seen.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Callable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ellipsoid_common.track import Track
from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import decode_table, decode_tracks
from ellipsoid_nav.nav_conversions import seconds_to_stamp, stamp_to_seconds
from ellipsoid_nav.perception_node import PerceptionNode
from ellipsoid_nav.sensor_conversions import ranges_to_scan, xy_to_cloud
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan, PointCloud2, PointField
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

TIMEOUT = 8.0  # [s] per condition


def two_bars(offset=(0.0, 0.0)) -> np.ndarray:
    """Two filled 0.4 m x 3 m bars, 6 m apart, 150 points each (deterministic)."""
    rng = np.random.default_rng(7)
    bars = []
    for cx in (-3.0, 3.0):
        bars.append(np.column_stack((cx + rng.uniform(-0.2, 0.2, 150),
                                     rng.uniform(-1.5, 1.5, 150))))
    return np.vstack(bars) + np.asarray(offset)


def covered(points: np.ndarray, tracks, slack: float = 1.02) -> np.ndarray:
    """Mask of points inside at least one track ellipse (scaled by ``slack``)."""
    inside = np.zeros(len(points), dtype=bool)
    for t in tracks:
        c, s = math.cos(t.theta), math.sin(t.theta)
        d = points - (t.cx, t.cy)
        along, across = d @ (c, s), d @ (-s, c)
        inside |= (along / (slack * t.r2)) ** 2 + (across / (slack * t.r1)) ** 2 <= 1.0
    return inside


class Clock:
    """Monotonic source-stamp generator [s] (simulated sensor time)."""

    def __init__(self, start: float = 100.0) -> None:
        self.now = start

    def tick(self) -> Time:
        self.now += 0.05
        return seconds_to_stamp(self.now)


class Harness:
    """The node under test, a tester node, and what the tester received."""

    def __init__(self, overrides: tuple[Parameter, ...] | list[Parameter] = (),
                 **node_kwargs) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = PerceptionNode(context=self.context, parameter_overrides=[
            Parameter('use_scan', value=True),
            Parameter('diagnostics_period', value=0.5),
            *overrides,
        ], **node_kwargs)
        self.tester = Node('perception_tester', context=self.context)
        self.cloud_pub = self.tester.create_publisher(PointCloud2, '/obstacles/points',
                                                      qos.sensor_data())
        self.scan_pub = self.tester.create_publisher(LaserScan, '/scan', qos.sensor_data())
        self.odom_pub = self.tester.create_publisher(Odometry, '/odom', qos.reliable(10))
        self.lock = threading.Lock()
        self.ellipses: list[Float64MultiArray] = []
        self.markers: list[MarkerArray] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.tester.create_subscription(Float64MultiArray, '/ellipses',
                                        lambda m: self._keep(self.ellipses, m), qos.reliable(5))
        self.tester.create_subscription(MarkerArray, '/ellipses/markers',
                                        lambda m: self._keep(self.markers, m), qos.reliable(5))
        self.tester.create_subscription(DiagnosticArray, '/diagnostics',
                                        lambda m: self._keep(self.diagnostics, m),
                                        qos.reliable(10))
        self.executor = MultiThreadedExecutor(num_threads=3, context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.tester)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        self.clock = Clock()

    def _keep(self, store: list, msg) -> None:
        with self.lock:
            store.append(msg)

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.thread.join(timeout=5.0)
        finally:
            self.node.destroy_node()
            self.tester.destroy_node()
            rclpy.try_shutdown(context=self.context)


def wait_for(condition: Callable[[], bool], timeout: float = TIMEOUT,
             action: Callable[[], None] | None = None, period: float = 0.25) -> bool:
    """Poll ``condition``; run ``action`` (e.g. re-publish) every ``period`` seconds."""
    deadline = time.monotonic() + timeout
    next_action = 0.0
    while time.monotonic() < deadline:
        if condition():
            return True
        if action is not None and time.monotonic() >= next_action:
            action()
            next_action = time.monotonic() + period
        time.sleep(0.02)
    return condition()


@pytest.fixture(scope='module')
def harness():
    h = Harness()
    try:
        assert wait_for(lambda: (h.cloud_pub.get_subscription_count() >= 1
                                 and h.scan_pub.get_subscription_count() >= 1
                                 and h.odom_pub.get_subscription_count() >= 1
                                 and h.tester.count_publishers('/ellipses') >= 1
                                 and h.tester.count_publishers('/ellipses/markers') >= 1),
                        timeout=15.0), 'discovery did not complete'
        # The tester's reliable subscriptions must be matched on the node side too.
        assert wait_for(lambda: h.node.ellipses_pub.get_subscription_count() >= 1
                        and h.node.markers_pub.get_subscription_count() >= 1, timeout=15.0)
        yield h
    finally:
        h.close()


def publish_cloud_until(h: Harness, points: np.ndarray, condition: Callable[[], bool],
                        frame: str = 'odom') -> bool:
    """Publish ``points`` with fresh stamps until ``condition`` holds."""
    def publish() -> None:
        h.cloud_pub.publish(xy_to_cloud(points, frame, h.clock.tick()))
    return wait_for(condition, action=publish)


def mark(h: Harness) -> tuple[int, float]:
    """Remember where output starts: (messages received so far, next source stamp [s])."""
    with h.lock:
        return len(h.ellipses), h.clock.now + 0.01


def tracks_since(h: Harness, start: tuple[int, float]):
    """Tracks of the newest non-empty ``/ellipses`` received after ``start`` from a newer cloud."""
    index, stamp = start
    with h.lock:
        messages = h.ellipses[index:]
    for msg in reversed(messages):
        tracks = decode_tracks(msg)
        if tracks and tracks[0].stamp >= stamp - 1e-9:
            return tracks
    return None


def test_two_bars_give_two_ellipses_and_markers(harness):
    h = harness
    start = mark(h)
    found: dict = {}

    def two_rows() -> bool:
        tracks = tracks_since(h, start)
        if tracks is not None and len(tracks) == 2:
            found['tracks'] = tracks
            return True
        return False

    assert publish_cloud_until(h, two_bars(), two_rows), 'no /ellipses with 2 rows'
    centres = sorted((t.cx, t.cy) for t in found['tracks'])
    np.testing.assert_allclose(centres, [(-3.0, 0.0), (3.0, 0.0)], atol=0.3)
    for track in found['tracks']:
        # The MVEE of a 0.4 x 3 m bar has semi-axes ~sqrt(2) * (0.2, 1.5) m: a bar, not a blob.
        assert 1.4 < track.r2 < 2.6 and track.r1 < 0.6
    assert covered(two_bars(), found['tracks']).all()
    assert wait_for(lambda: any(len(m.markers) == 7 for m in list(h.markers)))
    with h.lock:
        array = next(m for m in reversed(h.markers) if len(m.markers) == 7)
    assert array.markers[0].action == Marker.DELETEALL
    assert {m.ns for m in array.markers[1:]} == {'ellipses', 'velocity', 'ids'}
    assert all(m.header.frame_id == 'odom' for m in array.markers)
    stamp = array.markers[1].header.stamp
    assert stamp_to_seconds(stamp) > start[1]  # source cloud stamp, not wall time


def test_empty_cloud_publishes_zero_rows(harness):
    h = harness

    def zero_rows() -> bool:
        with h.lock:
            last = h.ellipses[-1] if h.ellipses else None
        return last is not None and decode_table(last)[1].shape[0] == 0

    assert publish_cloud_until(h, np.zeros((0, 2)), zero_rows), 'no N = 0 message'
    fields, rows = decode_table(h.ellipses[-1], ('id', 'cx', 'cy'))
    assert rows.shape == (0, len(fields))


def test_robot_frame_cloud_moved_with_nearest_odometry(harness):
    h = harness
    pose_x, pose_y, yaw = 10.0, -2.0, math.pi / 2

    def publish() -> None:
        stamp = h.clock.tick()
        odom = Odometry()
        odom.header.frame_id = 'odom'
        odom.child_frame_id = 'base_link'
        odom.header.stamp = stamp
        odom.pose.pose.position.x, odom.pose.pose.position.y = pose_x, pose_y
        odom.pose.pose.orientation.z = math.sin(yaw / 2)
        odom.pose.pose.orientation.w = math.cos(yaw / 2)
        h.odom_pub.publish(odom)
        time.sleep(0.05)  # the odometry (reliable) arrives before the cloud
        h.cloud_pub.publish(xy_to_cloud(two_bars(), 'base_link', stamp))

    start = mark(h)
    found: dict = {}

    def moved() -> bool:
        tracks = tracks_since(h, start)
        if tracks is not None and len(tracks) == 2:
            found['tracks'] = tracks
            return True
        return False

    assert wait_for(moved, action=publish, period=0.3)
    centres = sorted(((t.cx, t.cy) for t in found['tracks']), key=lambda c: c[1])
    # base_link (+-3, 0) rotated by +90 deg and shifted by (10, -2): (10, -5) and (10, 1).
    np.testing.assert_allclose(centres, [(10.0, -5.0), (10.0, 1.0)], atol=0.3)


def _cloud_case(name: str, stamp: Time) -> PointCloud2:
    msg = xy_to_cloud(two_bars(), 'odom', stamp)
    if name == 'point_step':
        msg.point_step = 0
    elif name == 'row_step':
        msg.row_step = msg.width * msg.point_step - 4
    elif name == 'short_data':
        msg.data = bytes(msg.data)[:-12]
    elif name == 'datatype':
        msg.fields[2].datatype = 42
    elif name == 'field_overflow':
        msg.fields[2].offset = 10
    elif name == 'missing_field':
        msg.fields = [f for f in msg.fields if f.name != 'y']
    elif name == 'field_type':
        msg.fields[0].datatype = PointField.INT8
    elif name == 'frame_id':
        msg.header.frame_id = ''
    return msg


CLOUD_CASES = ['point_step', 'row_step', 'short_data', 'datatype', 'field_overflow',
               'missing_field', 'field_type', 'frame_id']


def _scan(stamp: Time, increment: float) -> LaserScan:
    msg = ranges_to_scan([2.0] * 50, -0.5, 0.02, 0.1, 10.0, 'odom', stamp)
    msg.angle_increment = increment
    return msg


def _odom(stamp: Time, case: str) -> Odometry:
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = 'map' if case == 'odom_frame' else 'odom'
    msg.pose.pose.orientation.w = 1.0
    if case == 'odom_nonfinite':
        msg.pose.pose.position.x = math.nan
    elif case == 'odom_quaternion':
        msg.pose.pose.orientation.w = 0.0
    return msg


def test_bad_input_rejected_counted_and_node_keeps_publishing(harness):
    h = harness
    node = h.node
    cases: list[tuple[str, Callable[[], None]]] = []
    for name in CLOUD_CASES:
        cases.append((name, lambda name=name: h.cloud_pub.publish(
            _cloud_case(name, h.clock.tick()))))
    cases.append(('angle_increment', lambda: h.scan_pub.publish(_scan(h.clock.tick(), 0.0))))
    cases.append(('angle_increment', lambda: h.scan_pub.publish(_scan(h.clock.tick(), 0.005))))
    for name in ('odom_nonfinite', 'odom_quaternion', 'odom_frame'):
        cases.append((name, lambda name=name: h.odom_pub.publish(
            _odom(h.clock.tick(), name))))
    # A cloud in the robot frame whose stamp is far from every odometry pose.
    cases.append(('stale_odometry', lambda: h.cloud_pub.publish(
        xy_to_cloud(two_bars(), 'base_link', Time(sec=5)))))

    for reason, publish in cases:
        if reason == 'stale_odometry':  # needs a pose in the buffer (not 'no_odometry')
            received = node.health.odom_received
            assert wait_for(lambda: node.health.odom_received > received,
                            action=lambda: h.odom_pub.publish(_odom(h.clock.tick(), 'good')))
        before = node.health.rejected[reason]
        assert wait_for(lambda: node.health.rejected[reason] > before, action=publish), reason

    # NaN points inside an otherwise good cloud are dropped, not rejected.
    dropped_before = node.health.points_nonfinite
    points = two_bars()
    points[::10] = np.nan
    assert publish_cloud_until(h, points, lambda: node.health.points_nonfinite > dropped_before)

    # Still alive: the next good cloud gives valid output again.
    start = mark(h)
    assert publish_cloud_until(
        h, two_bars(), lambda: len(tracks_since(h, start) or []) == 2)

    # The counters are on /diagnostics too.
    def diagnosed() -> bool:
        with h.lock:
            if not h.diagnostics:
                return False
            values = {kv.key: kv.value for kv in h.diagnostics[-1].status[0].values}
        return (int(values.get('rejected.point_step', 0)) >= 1
                and int(values.get('rejected.odom_nonfinite', 0)) >= 1
                and int(values.get('frames_processed', 0)) >= 2
                and 'compute_ms_median' in values and 'clouds_skipped' in values)

    assert wait_for(diagnosed), 'diagnostics do not report the rejections'


def test_time_going_backwards_resets_tracker(harness):
    h = harness
    frames = h.node.health.frames_processed
    assert publish_cloud_until(h, two_bars(), lambda: h.node.health.frames_processed > frames)
    resets = h.node.health.tracker_resets
    h.clock.now -= 50.0  # a bag loop
    assert publish_cloud_until(h, two_bars(), lambda: h.node.health.tracker_resets > resets)
    start = mark(h)
    assert publish_cloud_until(
        h, two_bars(), lambda: len(tracks_since(h, start) or []) == 2)


def test_parameters_validated_and_method_change_recreates_core(harness):
    node = harness.node
    bad = node.set_parameters([Parameter('clustering.method', value='no-such-method')])
    assert not bad[0].successful and 'clustering.method' in bad[0].reason
    assert node.get_parameter('clustering.method').value == 'vbgmm'
    good = node.set_parameters([Parameter('clustering.method', value='dbscan')])
    assert good[0].successful
    h = harness
    start = mark(h)
    assert publish_cloud_until(
        h, two_bars(), lambda: len(tracks_since(h, start) or []) == 2)
    assert node.config.clustering.method == 'dbscan'


# ---------------------------------------------------------------- a node driven by direct calls

class FakePublisher:
    """Keeps what the node publishes (the node under direct calls is never spun)."""

    def __init__(self) -> None:
        self.messages: list = []

    def publish(self, msg) -> None:
        self.messages.append(msg)


class NanCore:
    """A stand-in core whose second track has a NaN centre."""

    def __init__(self, config=None) -> None:
        self.resets = 0

    def update(self, points: np.ndarray, stamp: float) -> list[Track]:
        good = Track(id=1, stamp=stamp, cx=1.0, cy=0.0, r1=0.5, r2=1.0, theta=0.0)
        return [good, Track(id=2, stamp=stamp, cx=math.nan, cy=0.0, r1=0.5, r2=1.0, theta=0.0)]

    def reset(self) -> None:
        self.resets += 1


@pytest.fixture
def direct():
    """Return ``make(core_factory, **parameters)``: a node whose callbacks the test calls."""
    made: list[tuple[Context, PerceptionNode]] = []

    def make(core_factory=None, **parameters) -> PerceptionNode:
        context = Context()
        rclpy.init(context=context)
        overrides = [Parameter(k, value=v) for k, v in {'use_scan': True, **parameters}.items()]
        node = PerceptionNode(core_factory, context=context, parameter_overrides=overrides)
        node.ellipses_pub, node.markers_pub = FakePublisher(), FakePublisher()
        made.append((context, node))
        return node

    yield make
    for context, node in made:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_zero_and_repeated_stamps_are_answered_at_the_receive_time(direct):
    node = direct()
    stamps = []
    for stamp in (Time(), Time(), Time(sec=7), Time(sec=7), Time(sec=7)):
        before = stamp_to_seconds(node.get_clock().now().to_msg())
        node._on_cloud(xy_to_cloud(two_bars(), 'odom', stamp))
        node._process()
        tracks = decode_tracks(node.ellipses_pub.messages[-1])
        assert len(tracks) == 2 and len(node.ellipses_pub.messages) == len(stamps) + 1
        stamps.append(tracks[0].stamp)
        marker = node.markers_pub.messages[-1].markers[1]
        assert stamp_to_seconds(marker.header.stamp) == pytest.approx(tracks[0].stamp, abs=1e-6)
        if stamp.sec == 0 or len(stamps) > 3:      # replaced: the receive time
            assert before <= tracks[0].stamp <= before + 5.0
    assert stamps[2] == 7.0                         # the first stamp 7 is a real stamp
    assert node.health.stamps_replaced == 4 and node.health.frames_processed == 5
    assert node.health.tracker_resets == 2         # receive time -> stamp 7 -> receive time
    assert node.diagnostics_values()['stamps_replaced'] == '4'
    assert sum(node.health.rejected.values()) == 0


def test_a_nonfinite_row_is_never_published(direct):
    cores: list[NanCore] = []
    node = direct(lambda config: cores.append(NanCore(config)) or cores[-1])
    for _ in range(2):
        node._on_cloud(xy_to_cloud(two_bars(), 'odom', harness_clock_stamp()))
        node._process()
    for msg in node.ellipses_pub.messages:
        fields, rows = decode_table(msg)
        assert rows.shape[0] == 1 and np.isfinite(rows).all()
    assert cores[-1].resets == 2                    # the track restarts from its points
    assert node.diagnostics_values()['rows_dropped_nonfinite'] == '2'


def test_a_100000_beam_scan_is_capped_before_its_beams_become_points(direct):
    node = direct(max_points=2000)
    ranges = np.full(100_000, 5.0)
    ranges[30_000:70_000] = math.inf
    msg = ranges_to_scan(ranges, -math.pi, 2 * math.pi / 100_000, 0.1, 10.0, 'odom',
                         Time(sec=3))
    started = time.perf_counter()
    node._on_scan(msg)
    decode_s = time.perf_counter() - started
    assert node._pending.points.shape == (2000, 2) and decode_s < 0.25
    node._process()
    assert node.health.frames_processed == 1
    assert node.health.points_capped == 60_000 - 2000
    assert node.health.points_nonfinite == 40_000
    assert decode_tracks(node.ellipses_pub.messages[-1])
    assert float(node.diagnostics_values()['last_frame.n_points_in']) == 2000


def harness_clock_stamp(clock=Clock(200.0)) -> Time:
    """Return the next of a private monotonic sequence of stamps (no harness needed)."""
    return clock.tick()


def test_a_scan_time_offset_moves_scan_stamps_but_not_cloud_stamps(direct):
    node = direct(scan_time_offset_s=-0.2)
    scan = ranges_to_scan(np.full(360, 3.0), -math.pi, math.radians(1.0), 0.1, 10.0, 'odom',
                          Time(sec=7))
    node._on_scan(scan)
    node._process()
    tracks = decode_tracks(node.ellipses_pub.messages[-1])
    assert tracks and all(t.stamp == pytest.approx(6.8) for t in tracks)
    marker_stamps = [stamp_to_seconds(m.header.stamp)
                     for m in node.markers_pub.messages[-1].markers]
    assert marker_stamps and marker_stamps == pytest.approx([6.8] * len(marker_stamps))
    node._on_cloud(xy_to_cloud(two_bars(), 'odom', Time(sec=8)))
    node._process()
    assert all(t.stamp == 8.0 for t in decode_tracks(node.ellipses_pub.messages[-1]))
