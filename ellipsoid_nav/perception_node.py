"""``perception_node``: point clouds (or laser scans) in, tracked ellipses out (DESIGN §2–§5).

A thin rclpy shell over :class:`ellipsoid_perception.pipeline.EllipsoidPerception`:

- Sensor callbacks only validate, decode (vectorised, cheap) and store the latest cloud; a newer
  cloud replaces one that was not processed yet and the skip is counted, so a slow frame never
  builds a queue.
- A guard condition in its own ``MutuallyExclusiveCallbackGroup`` wakes the processing callback,
  which moves the points into the fixed frame (odometry pose nearest in the cloud's stamp; no
  tf2), runs the core and publishes ``/ellipses`` and ``/ellipses/markers`` stamped with the
  source cloud stamp. An empty world is published as N = 0 rows, never as silence.
- Bad input never stops the node: a rejected message logs one throttled warning with the reason
  and increments a per-reason counter reported on ``/diagnostics``.

Sensor frames other than the fixed frame are taken to be the robot frame of ``/odom``
(``child_frame_id``); there is no sensor-mount offset without tf2.
"""
from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import LaserScan, PointCloud2
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from ellipsoid_nav import qos
from ellipsoid_nav.executors import spin_node
from ellipsoid_nav.diagnostics import diagnostic_array, timing_values
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.marker_conversions import tracks_to_markers
from ellipsoid_nav.nav_conversions import quaternion_to_yaw, stamp_to_seconds
from ellipsoid_nav.ros_params import declare_config
from ellipsoid_nav.sensor_conversions import (CloudRejected, CloudStats, cloud_to_xy,
                                              scan_to_xy_with_stats, transform_xy)
from ellipsoid_perception.config import PerceptionConfig, PerceptionNodeConfig

WARN_THROTTLE = 5.0   # [s] between repeated warnings of one kind
COMPUTE_WINDOW = 100  # frames in the compute-time median




@dataclass(frozen=True)
class PendingCloud:
    """A decoded cloud waiting for the processing callback."""

    stamp: Time          # source stamp (copied to the outputs)
    stamp_s: float       # the same [s]
    frame_id: str
    points: np.ndarray   # (n, 2) [m] in frame_id


def odometry_pose(msg: Odometry) -> tuple[float, float, float]:
    """Return ``(x [m], y [m], yaw [rad])`` of an odometry message.

    :raises CloudRejected: on a non-finite pose or a zero quaternion.
    """
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    values = (p.x, p.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise CloudRejected('odom_nonfinite', 'odometry pose has NaN/inf')
    if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-12:
        raise CloudRejected('odom_quaternion', 'odometry orientation is a zero quaternion')
    yaw = quaternion_to_yaw(q)
    return float(p.x), float(p.y), yaw


class PoseHistory:
    """A short buffer of stamped planar poses with a nearest-in-time lookup."""

    def __init__(self, length: int) -> None:
        self._poses: collections.deque[tuple[float, float, float, float]] = \
            collections.deque(maxlen=length)

    def add(self, stamp_s: float, pose: tuple[float, float, float]) -> bool:
        """Append a pose; a stamp older than the newest clears the buffer (bag loop).

        :return: ``True`` when the buffer was cleared.
        """
        cleared = bool(self._poses) and stamp_s < self._poses[-1][0]
        if cleared:
            self._poses.clear()
        self._poses.append((stamp_s, *pose))
        return cleared

    def nearest(self, stamp_s: float) -> tuple[float, tuple[float, float, float]] | None:
        """Return ``(|dt| [s], (x, y, yaw))`` of the pose nearest to ``stamp_s``, if any."""
        if not self._poses:
            return None
        table = np.asarray(self._poses)
        index = int(np.argmin(np.abs(table[:, 0] - stamp_s)))
        return abs(float(table[index, 0]) - stamp_s), tuple(table[index, 1:])


def _default_core_factory(config: PerceptionConfig) -> Any:
    from ellipsoid_perception.pipeline import EllipsoidPerception
    return EllipsoidPerception(config)


class PerceptionNode(Node):
    """Subscribes clouds/scans and odometry, publishes ellipses, markers and diagnostics."""

    def __init__(self, core_factory: Callable[[PerceptionConfig], Any] | None = None,
                 **kwargs: Any) -> None:
        """Create the node.

        :param core_factory: builds the perception core from a config (tests pass a stand-in);
            default :class:`ellipsoid_perception.pipeline.EllipsoidPerception`.
        :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
        """
        super().__init__('perception_node', **kwargs)
        self._core_factory = core_factory or _default_core_factory
        self._lock = threading.Lock()
        self.settings = declare_config(self, PerceptionNodeConfig, self._on_settings_change)
        self.config = declare_config(self, PerceptionConfig, self._on_config_change)
        self._core = self._core_factory(self.config)
        self._new_config: PerceptionConfig | None = None

        self._pending: PendingCloud | None = None
        self._odom = PoseHistory(self.settings.odom_buffer_length)
        self._last_stamp_s: float | None = None
        self.frames_processed = 0
        self.clouds_received = 0
        self.odom_received = 0
        self.clouds_skipped = 0
        self.tracker_resets = 0
        self.points_nonfinite = 0
        self.points_capped = 0
        self.rejected: collections.Counter[str] = collections.Counter()
        self._compute_ms: collections.deque[float] = collections.deque(maxlen=COMPUTE_WINDOW)
        self._last_stage_ms: dict[str, float] = {}
        self._last_n_tracks = 0

        inputs = MutuallyExclusiveCallbackGroup()
        processing = MutuallyExclusiveCallbackGroup()
        s = self.settings
        self.ellipses_pub = self.create_publisher(Float64MultiArray, s.ellipses_topic,
                                                  qos.reliable(5))
        self.markers_pub = self.create_publisher(MarkerArray, s.markers_topic, qos.reliable(5))
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     qos.reliable(10))
        self._wake = self.create_guard_condition(self._process, processing)
        if s.use_points:
            self.create_subscription(PointCloud2, s.points_topic, self._on_cloud,
                                     qos.sensor_data(), callback_group=inputs)
        if s.use_scan:
            self.create_subscription(LaserScan, s.scan_topic, self._on_scan,
                                     qos.sensor_data(), callback_group=inputs)
        self.create_subscription(Odometry, s.odom_topic, self._on_odom, qos.reliable(10),
                                 callback_group=inputs)
        self.create_timer(s.diagnostics_period, self._publish_diagnostics, callback_group=inputs)
        self.get_logger().info(
            f'perception_node: method {self.config.clustering.method}, fixed frame '
            f'{s.fixed_frame}, inputs {s.points_topic if s.use_points else "-"} / '
            f'{s.scan_topic if s.use_scan else "-"}')

    # ------------------------------------------------------------------ parameters
    def _on_config_change(self, config: PerceptionConfig) -> None:
        """Any perception change re-creates the core before the next frame (tracks restart)."""
        with self._lock:
            self._new_config = config

    def _on_settings_change(self, settings: PerceptionNodeConfig) -> None:
        with self._lock:
            self.settings = settings

    # ------------------------------------------------------------------ inputs (store only)
    def _reject(self, kind: str, error: CloudRejected) -> None:
        """Count a rejected message; warn at once for a new reason, throttled afterwards."""
        with self._lock:
            first = self.rejected[error.reason] == 0
            self.rejected[error.reason] += 1
        if first:
            self.get_logger().warning(f'rejected {kind}: {error} (counted on /diagnostics)')
        else:
            self.get_logger().warning(f'rejected {kind}: {error}',
                                      throttle_duration_sec=WARN_THROTTLE)

    def _store(self, stamp: Time, frame_id: str, points: np.ndarray, stats: CloudStats) -> None:
        pending = PendingCloud(stamp=stamp, stamp_s=stamp_to_seconds(stamp), frame_id=frame_id,
                               points=points)
        with self._lock:
            self.clouds_received += 1
            self.points_nonfinite += stats.n_nonfinite
            self.points_capped += stats.n_capped
            if self._pending is not None:
                self.clouds_skipped += 1
            self._pending = pending
        self._wake.trigger()

    def _check_frame(self, frame_id: str) -> None:
        if not frame_id:
            raise CloudRejected('frame_id', 'empty header.frame_id')

    def _on_cloud(self, msg: PointCloud2) -> None:
        try:
            self._check_frame(msg.header.frame_id)
            points, stats = cloud_to_xy(msg, self.config.max_points)
        except CloudRejected as error:
            self._reject('PointCloud2', error)
            return
        self._store(msg.header.stamp, msg.header.frame_id, points, stats)

    def _on_scan(self, msg: LaserScan) -> None:
        try:
            self._check_frame(msg.header.frame_id)
            points, stats = scan_to_xy_with_stats(msg)
        except CloudRejected as error:
            self._reject('LaserScan', error)
            return
        self._store(msg.header.stamp, msg.header.frame_id, points, stats)

    def _on_odom(self, msg: Odometry) -> None:
        try:
            frame = msg.header.frame_id
            if frame and frame != self.settings.fixed_frame:
                raise CloudRejected('odom_frame', f'odometry in {frame!r}, fixed frame is '
                                                  f'{self.settings.fixed_frame!r}')
            pose = odometry_pose(msg)
        except CloudRejected as error:
            self._reject('Odometry', error)
            return
        with self._lock:
            self.odom_received += 1
            cleared = self._odom.add(stamp_to_seconds(msg.header.stamp), pose)
        if cleared:
            self.get_logger().warning('odometry time went backwards: pose history cleared',
                                      throttle_duration_sec=WARN_THROTTLE)

    # ------------------------------------------------------------------ processing
    def _take_pending(self) -> tuple[PendingCloud | None, Any]:
        with self._lock:
            pending, self._pending = self._pending, None
            if self._new_config is not None:
                self.config, self._new_config = self._new_config, None
                self._core = self._core_factory(self.config)
                self._last_stamp_s = None
                self.get_logger().info(f'perception config changed: core re-created '
                                       f'(method {self.config.clustering.method})')
            return pending, self._core

    def _to_fixed_frame(self, cloud: PendingCloud) -> np.ndarray:
        """Return the cloud's points in the fixed frame, or raise ``CloudRejected``."""
        if cloud.frame_id == self.settings.fixed_frame:
            return cloud.points
        with self._lock:
            found = self._odom.nearest(cloud.stamp_s)
        if found is None:
            raise CloudRejected('no_odometry', f'cloud in {cloud.frame_id!r} and no odometry yet')
        dt, pose = found
        if dt > self.settings.odom_max_dt:
            raise CloudRejected('stale_odometry', f'nearest odometry is {dt:.3f} s from the '
                                                  f'cloud stamp')
        return transform_xy(cloud.points, pose)

    def _process(self) -> None:
        cloud, core = self._take_pending()
        if cloud is None:
            return
        try:
            points = self._to_fixed_frame(cloud)
        except CloudRejected as error:
            self._reject('cloud', error)
            return
        if self._last_stamp_s is not None and cloud.stamp_s < self._last_stamp_s:
            self.get_logger().warning(
                f'time went backwards ({self._last_stamp_s:.3f} -> {cloud.stamp_s:.3f} s): '
                'tracker reset', throttle_duration_sec=WARN_THROTTLE)
            core.reset()
            with self._lock:
                self.tracker_resets += 1
        elif self._last_stamp_s is not None and cloud.stamp_s == self._last_stamp_s:
            self._reject('cloud', CloudRejected('duplicate_stamp', 'same stamp as last frame'))
            return
        self._last_stamp_s = cloud.stamp_s
        started = time.perf_counter()
        try:
            tracks = core.update(points, cloud.stamp_s)
        except Exception as error:  # noqa: BLE001 - a bad frame must not stop the node
            self._reject('cloud', CloudRejected('core_error', f'{type(error).__name__}: {error}'))
            core.reset()
            return
        elapsed_ms = (time.perf_counter() - started) * 1e3
        self.ellipses_pub.publish(encode_tracks(tracks))
        self.markers_pub.publish(tracks_to_markers(tracks, self.settings.fixed_frame,
                                                   cloud.stamp))
        # Deferred work (a background restart step) runs once the answer is out, while the
        # planner solves; it never changes this frame's answer.
        background = getattr(core, 'run_background', None)
        if callable(background):
            background()
        stage_ms = getattr(core, 'last_stats', None) or {}
        with self._lock:
            self.frames_processed += 1
            self._compute_ms.append(elapsed_ms)
            self._last_n_tracks = len(tracks)
            self._last_stage_ms = {k: float(v) for k, v in dict(stage_ms).items()
                                   if isinstance(v, (int, float))}

    # ------------------------------------------------------------------ diagnostics
    def diagnostics_values(self) -> dict[str, str]:
        """Return the health counters as strings (what ``/diagnostics`` carries)."""
        with self._lock:
            values = {
                'frames_processed': self.frames_processed,
                'clouds_received': self.clouds_received,
                'odom_received': self.odom_received,
                'clouds_skipped': self.clouds_skipped,
                'tracker_resets': self.tracker_resets,
                'points_nonfinite_dropped': self.points_nonfinite,
                'points_capped': self.points_capped,
                'tracks_last': self._last_n_tracks,
                'rejected_total': sum(self.rejected.values()),
                **timing_values('compute', self._compute_ms),
                'method': self.config.clustering.method,
            }
            values.update({f'rejected.{k}': v for k, v in sorted(self.rejected.items())})
            values.update({(f'stage.{k}' if k.endswith('_ms') else f'last_frame.{k}'):
                           round(v, 3) for k, v in sorted(self._last_stage_ms.items())})
        return {k: str(v) for k, v in values.items()}

    def _publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        rejected = int(values['rejected_total'])
        message = (f'{values["frames_processed"]} frames, {values["compute_ms_median"]} '
                   f'ms median, {values["clouds_skipped"]} skipped, {rejected} rejected')
        self.diagnostics_pub.publish(diagnostic_array(
            f'{self.get_name()}: perception', message, values, warn=rejected > 0,
            stamp=self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> None:
    """Run ``perception_node`` on the executor ``executor_threads`` asks for (default one
    thread; see :mod:`ellipsoid_nav.executors`)."""
    spin_node(PerceptionNode, lambda node: node.settings.executor_threads, args)


if __name__ == '__main__':
    main()
