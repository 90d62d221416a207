"""
What ``perception_node`` reports on ``/diagnostics``: its counters and their key names.

Thread-safe (the node's input callbacks and its processing callback count concurrently) and
free of rclpy, so the node stays wiring and the keys are defined in one place.
"""
from __future__ import annotations

import collections
import threading

from ellipsoid_nav.diagnostics import timing_values
from ellipsoid_perception.frontend import FrameResult

COMPUTE_WINDOW = 100  # frames in the compute-time median


class PerceptionHealth:
    """Counts messages, rejections and frames; :meth:`values` is the ``/diagnostics`` table."""

    def __init__(self, frame_source: str = 'odometry') -> None:
        """Start every counter at zero; ``frame_source`` says how frames are placed."""
        self._lock = threading.Lock()
        self.frame_source = frame_source   # 'tf' or 'odometry' (tf_lookup)
        self.frames_processed = self.clouds_received = self.odom_received = 0
        self.clouds_skipped = self.tracker_resets = 0
        self.points_nonfinite = 0   # dropped: NaN/inf points and invalid scan readings
        self.points_capped = 0      # dropped by the max_points cap (scan adapter or core)
        self.tracks_held_back = 0   # unconfirmed pieces not published (tracker.confirm_frames)
        self.stamps_replaced = 0    # zero/repeated source stamps given the receive time
        self.rows_dropped = 0       # track rows not published (non-finite or radii <= 0)
        self.rejected: collections.Counter[str] = collections.Counter()
        self._compute_ms: collections.deque[float] = collections.deque(maxlen=COMPUTE_WINDOW)
        self._last_stats: dict[str, float] = {}
        self._last_n_tracks = 0

    def reject(self, reason: str) -> bool:
        """Count a rejection; return whether it is the first of its reason."""
        with self._lock:
            self.rejected[reason] += 1
            return self.rejected[reason] == 1

    def cloud(self, n_invalid: int, replaced: bool, n_capped: int = 0) -> None:
        """Count a stored cloud or scan, its dropped readings, and whether it replaced one."""
        with self._lock:
            self.clouds_received += 1
            self.points_nonfinite += n_invalid
            self.points_capped += n_capped
            self.clouds_skipped += int(replaced)

    def stamp_replaced(self) -> bool:
        """Count a frame processed at its receive time; return whether it is the first."""
        with self._lock:
            self.stamps_replaced += 1
            return self.stamps_replaced == 1

    def rows_dropped_nonfinite(self, n_rows: int) -> bool:
        """Count track rows withheld from ``/ellipses``; return whether they are the first."""
        with self._lock:
            first = self.rows_dropped == 0
            self.rows_dropped += n_rows
            return first

    def odometry(self) -> None:
        """Count an accepted odometry message."""
        with self._lock:
            self.odom_received += 1

    def frame(self, result: FrameResult) -> None:
        """Count an accepted frame and keep its compute time and stage statistics."""
        stats = result.stats
        with self._lock:
            self.frames_processed += 1
            self.tracker_resets += int(result.tracker_reset)
            self.points_nonfinite += int(stats.get('n_dropped_nonfinite', 0))
            self.points_capped += int(stats.get('n_dropped_cap', 0))
            self.tracks_held_back += int(stats.get('n_held_back', 0))
            self._compute_ms.append(result.compute_ms)
            self._last_n_tracks = len(result.tracks)
            self._last_stats = dict(stats)

    def values(self, method: str) -> dict[str, str]:
        """Return the counters as strings, keyed as ``/diagnostics`` carries them."""
        with self._lock:
            values = {
                'frames_processed': self.frames_processed,
                'clouds_received': self.clouds_received,
                'odom_received': self.odom_received,
                'clouds_skipped': self.clouds_skipped,
                'tracker_resets': self.tracker_resets,
                'points_nonfinite_dropped': self.points_nonfinite,
                'points_capped': self.points_capped,
                'tracks_held_back': self.tracks_held_back,
                'stamps_replaced': self.stamps_replaced,
                'rows_dropped_nonfinite': self.rows_dropped,
                'tracks_last': self._last_n_tracks,
                'rejected_total': sum(self.rejected.values()),
                **timing_values('compute', self._compute_ms),
                'method': method,
                'frame_source': self.frame_source,
            }
            values.update({f'rejected.{k}': v for k, v in sorted(self.rejected.items())})
            values.update({(f'stage.{k}' if k.endswith('_ms') else f'last_frame.{k}'):
                           round(v, 3) for k, v in sorted(self._last_stats.items())})
        return {k: str(v) for k, v in values.items()}

    @staticmethod
    def summary(values: dict[str, str]) -> tuple[str, bool]:
        """Return the one-line ``/diagnostics`` message of :meth:`values` and whether to warn."""
        rejected = int(values['rejected_total'])
        message = (f'{values["frames_processed"]} frames, {values["compute_ms_median"]} '
                   f'ms median, {values["clouds_skipped"]} skipped, {rejected} rejected')
        return message, rejected > 0
