"""
``perception_node``: point clouds (or laser scans) in, tracked ellipses out (DESIGN §2–§5).

Wiring around :class:`ellipsoid_perception.frontend.PerceptionFrontEnd`, the per-frame policy
replay and the closed loop share. Sensor callbacks only validate, decode and store the latest
cloud (a newer one replaces an unprocessed one and the skip is counted: no queue; the input
subscriptions keep ``input_queue_depth`` samples, 1 = only the newest waits); odometry goes
into the front end's pose history. A guard condition in its own callback group wakes the
processing callback, which runs the front end and publishes ``/ellipses`` and
``/ellipses/markers`` with the source cloud stamp (an empty world is N = 0 rows); a zero or
repeated stamp is replaced by the receive time (``frame_stamp``), so a sensor without stamps
still gets answers. Bad input never stops the node: it is counted per reason on
``/diagnostics`` and warned about, throttled; so are withheld non-finite rows. A scan is capped
at ``max_points`` before its beams become points.
A cloud not in the fixed frame is moved into it with its frame's pose at the cloud stamp
(``tf_lookup``: a tf2 Buffer where tf2_ros is importable, else odometry plus the static
``sensor_frames`` / ``sensor_poses``); a frame neither knows is rejected as ``unknown_frame``.
"""
from __future__ import annotations

import threading
from typing import Any, Callable, NamedTuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ellipsoid_nav import prediction_cloud, qos
from ellipsoid_nav.diagnostics import diagnostic_array
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.executors import spin_node
from ellipsoid_nav.marker_conversions import tracks_to_markers
from ellipsoid_nav.nav_conversions import seconds_to_stamp, stamp_to_seconds
from ellipsoid_nav.perception_health import PerceptionHealth
from ellipsoid_nav.ros_params import declare_config
from ellipsoid_nav.sensor_conversions import (cloud_to_xy, CloudRejected, odometry_pose,
                                              scan_to_xy_with_stats)
from ellipsoid_nav.tf_lookup import configure_front, make_lookup
from ellipsoid_perception.config import PerceptionConfig, PerceptionNodeConfig
from ellipsoid_perception.frontend import PerceptionFrontEnd, Rejection
from ellipsoid_perception.pipeline import EllipsoidPerception
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import LaserScan, PointCloud2
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

WARN_THROTTLE = 5.0   # [s] between repeated warnings of one kind


class PendingCloud(NamedTuple):
    """A decoded cloud waiting for processing: stamps, frame, (n, 2) points [m]."""

    stamp: Time        # the message's source stamp
    received: Time     # node clock when it arrived (used for a zero or repeated stamp)
    frame_id: str
    points: np.ndarray
    time_offset_s: float = 0.0   # added to the stamp (scan_time_offset_s for a LaserScan)


class PerceptionNode(Node):
    """Subscribes clouds/scans and odometry, publishes ellipses, markers and diagnostics."""

    def __init__(self, core_factory: Callable[[PerceptionConfig], Any] | None = None,
                 tf_buffer: Any = None, **kwargs: Any) -> None:
        """
        Create the node; ``kwargs`` go to :class:`rclpy.node.Node`.

        :param core_factory: builds the core from a config (default ``EllipsoidPerception``).
        :param tf_buffer: a tf2 Buffer for frames (tests: a stand-in); None: ``frame_source``.
        """
        super().__init__('perception_node', **kwargs)
        self._core_factory = core_factory or EllipsoidPerception
        self._lock = threading.Lock()
        self.settings = declare_config(self, PerceptionNodeConfig, self._on_settings_change)
        self.config = declare_config(self, PerceptionConfig, self._on_config_change)
        s = self.settings
        self._front = configure_front(PerceptionFrontEnd(
            self._core_factory(self.config), history_length=s.odom_buffer_length), s)
        self._resolve, frames = make_lookup(self, s, self._front, tf_buffer)
        self._new_config: PerceptionConfig | None = None
        self._pending: PendingCloud | None = None
        self.health = PerceptionHealth(frames)

        inputs = MutuallyExclusiveCallbackGroup()
        self.ellipses_pub = self.create_publisher(Float64MultiArray, s.ellipses_topic,
                                                  qos.reliable(5))
        self.markers_pub = self.create_publisher(MarkerArray, s.markers_topic, qos.reliable(5))
        self.predicted = prediction_cloud.PredictedCloudPublisher(self)   # Nav2 costmap input
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     qos.reliable(10))
        self._wake = self.create_guard_condition(self._process, MutuallyExclusiveCallbackGroup())
        if s.use_points:
            self.create_subscription(PointCloud2, s.points_topic, self._on_cloud,
                                     qos.sensor_data(s.input_queue_depth), callback_group=inputs)
        if s.use_scan:
            self.create_subscription(LaserScan, s.scan_topic, self._on_scan,
                                     qos.sensor_data(s.input_queue_depth), callback_group=inputs)
        self.create_subscription(Odometry, s.odom_topic, self._on_odom, qos.reliable(10),
                                 callback_group=inputs)
        self.create_timer(s.diagnostics_period, self._publish_diagnostics, callback_group=inputs)
        self.get_logger().info(
            f'perception_node: method {self.config.clustering.method}, fixed frame '
            f'{s.fixed_frame} (frames by {frames}), inputs {s.points_topic * s.use_points or "-"}'
            f' / {s.scan_topic * s.use_scan or "-"}')

    def _on_config_change(self, config: PerceptionConfig) -> None:
        """Re-create the core before the next frame on any perception change (tracks restart)."""
        with self._lock:
            self._new_config = config

    def _on_settings_change(self, settings: PerceptionNodeConfig) -> None:
        with self._lock:
            self.settings = settings
            if getattr(self, '_front', None) is not None:   # None while declaring parameters
                configure_front(self._front, settings)

    def _reject(self, kind: str, error: CloudRejected | Rejection) -> None:
        """Count a rejected message; warn at once for a new reason, throttled afterwards."""
        self._warn(self.health.reject(error.reason), f'rejected {kind}: {error}')

    def _warn(self, first: bool, text: str) -> None:
        """Warn at once the first time (saying it is counted), throttled afterwards."""
        # Two call sites: rclpy keeps one logging context (throttle or not) per call site.
        if first:
            self.get_logger().warning(f'{text} (counted on /diagnostics)')
        else:
            self.get_logger().warning(text, throttle_duration_sec=WARN_THROTTLE)

    def _on_cloud(self, msg: PointCloud2) -> None:
        try:
            points = cloud_to_xy(msg)
        except CloudRejected as error:
            self._reject('PointCloud2', error)
            return
        self._store(msg, points, 0, time_offset_s=0.0)

    def _on_scan(self, msg: LaserScan) -> None:
        try:
            points, stats = scan_to_xy_with_stats(msg, self.config.max_points)
        except CloudRejected as error:
            self._reject('LaserScan', error)
            return
        self._store(msg, points, stats.n_nonfinite, stats.n_capped,
                    time_offset_s=self.settings.scan_time_offset_s)

    def _store(self, msg: PointCloud2 | LaserScan, points: np.ndarray, n_invalid: int,
               n_capped: int = 0, time_offset_s: float = 0.0) -> None:
        """Keep the latest decoded cloud (replacing an unprocessed one) and wake processing."""
        received = self.get_clock().now().to_msg()
        with self._lock:
            replaced = self._pending is not None
            self._pending = PendingCloud(msg.header.stamp, received, msg.header.frame_id, points,
                                         time_offset_s)
        self.health.cloud(n_invalid, replaced, n_capped)
        self._wake.trigger()

    def _on_odom(self, msg: Odometry) -> None:
        try:
            pose = odometry_pose(msg)
        except CloudRejected as error:
            self._reject('Odometry', error)
            return
        added = self._front.add_pose(stamp_to_seconds(msg.header.stamp), msg.header.frame_id,
                                     pose, msg.child_frame_id)
        if isinstance(added, Rejection):
            self._reject('Odometry', added)
            return
        self.health.odometry()
        if added:
            self.get_logger().warning('odometry time went backwards: pose history cleared',
                                      throttle_duration_sec=WARN_THROTTLE)

    def _take_pending(self) -> PendingCloud | None:
        with self._lock:
            pending, self._pending = self._pending, None
            if self._new_config is not None:
                self.config, self._new_config = self._new_config, None
                self._front.replace_core(self._core_factory(self.config))
                self.get_logger().info(f'perception config changed: core re-created '
                                       f'(method {self.config.clustering.method})')
            return pending

    def _process(self) -> None:
        cloud = self._take_pending()
        if cloud is None:
            return
        source_s = stamp_to_seconds(cloud.stamp)
        stamp_s, why = self._front.frame_stamp(source_s, stamp_to_seconds(cloud.received),
                                               cloud.time_offset_s)
        stamp = (cloud.received if why else cloud.stamp if cloud.time_offset_s == 0.0
                 else seconds_to_stamp(stamp_s))     # the outputs carry the corrected stamp
        if why:
            self._warn(self.health.stamp_replaced(), f'cloud stamp {source_s:.9f} s ({why}): '
                                                     f'processed at its receive time instead')

        def publish(tracks: list) -> None:
            self.ellipses_pub.publish(encode_tracks(tracks))
            self.markers_pub.publish(tracks_to_markers(tracks, self.settings.fixed_frame, stamp))
            self.predicted.publish(tracks, stamp, self.settings.fixed_frame)

        result = self._front.process(stamp_s, cloud.frame_id, cloud.points, on_answer=publish,
                                     resolve=self._resolve)
        if isinstance(result, Rejection):
            self._reject('cloud', result)
            return
        self.health.frame(result)
        if result.dropped_rows:
            rows = ', '.join(f'track {i}: {why}' for i, why in result.dropped_rows)
            self._warn(self.health.rows_dropped_nonfinite(len(result.dropped_rows)),
                       f'not published ({rows}); perception reset, the obstacle returns '
                       f'from its points next frame')
        if result.tracker_reset:
            self.get_logger().warning(
                f'stamps jumped back or changed clock ({result.jump_from_s:.3f} -> '
                f'{stamp_s:.3f} s): tracker reset', throttle_duration_sec=WARN_THROTTLE)

    def diagnostics_values(self) -> dict[str, str]:
        """Return the health counters as strings (what ``/diagnostics`` carries)."""
        with self._lock:
            method = self.config.clustering.method
        return self.health.values(method)

    def _publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        message, warn = PerceptionHealth.summary(values)
        self.diagnostics_pub.publish(diagnostic_array(
            f'{self.get_name()}: perception', message, values, warn=warn,
            stamp=self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Run ``perception_node`` on the executor ``executor_threads`` asks for (executors)."""
    spin_node(PerceptionNode, lambda node: node.settings.executor_threads, args)


if __name__ == '__main__':
    main()
