"""
Planar poses in the fixed frame: compose them, move points with them, look them up by time.

A pose is ``(x [m], y [m], yaw [rad])``: a body frame's origin and heading in its parent
frame. Pure numpy, no message types: the ROS layer and the tools turn ``nav_msgs/Odometry``
and ``/tf_static`` into these (DESIGN §5, frames and time).
"""
from __future__ import annotations

import collections
import math
import threading
from typing import Sequence

import numpy as np

Pose = tuple[float, float, float]
IDENTITY: Pose = (0.0, 0.0, 0.0)


def compose(a: Sequence[float], b: Sequence[float]) -> Pose:
    """Return the pose ``a ∘ b``: ``b`` (given in ``a``'s frame) expressed in ``a``'s parent."""
    ax, ay, ayaw = a
    bx, by, byaw = b
    c, s = math.cos(ayaw), math.sin(ayaw)
    return ax + c * bx - s * by, ay + s * bx + c * by, ayaw + byaw


def transform_xy(points: np.ndarray, pose_xy_yaw: Sequence[float] | np.ndarray) -> np.ndarray:
    """
    Move points from a body frame into the fixed frame: ``p_fixed = R(yaw) p + t``.

    :param points: (n, 2) points [m] in the body (robot or sensor) frame.
    :param pose_xy_yaw: the body pose ``(x [m], y [m], yaw [rad])`` in the fixed frame.
    """
    x, y, yaw = (float(v) for v in pose_xy_yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = np.array([[c, -s], [s, c]])
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return pts @ rotation.T + np.array([x, y])


class PoseHistory:
    """
    Stamped poses of the robot in the fixed frame, with a nearest-in-time lookup.

    Thread-safe: the node adds odometry from one callback while another looks poses up.
    A pose older than the newest one clears the history first (a bag played in a loop: the
    old poses belong to another pass through time).
    """

    def __init__(self, length: int | None = None) -> None:
        """Keep the last ``length`` poses (None: all of them, as replay does)."""
        self._poses: collections.deque[tuple[float, float, float, float]] = \
            collections.deque(maxlen=length)
        self._lock = threading.Lock()

    def __len__(self) -> int:
        """Return the number of poses held."""
        return len(self._poses)

    def add(self, stamp_s: float, pose: Sequence[float]) -> bool:
        """Append a pose stamped ``stamp_s`` [s]; return ``True`` when the history was cleared."""
        with self._lock:
            cleared = bool(self._poses) and stamp_s < self._poses[-1][0]
            if cleared:
                self._poses.clear()
            self._poses.append((float(stamp_s), *(float(v) for v in pose)))
        return cleared

    def nearest(self, stamp_s: float) -> tuple[float, Pose] | None:
        """Return ``(|dt| [s], pose)`` of the pose nearest to ``stamp_s`` (first on ties)."""
        with self._lock:
            if not self._poses:
                return None
            table = np.asarray(self._poses)
        index = int(np.argmin(np.abs(table[:, 0] - stamp_s)))
        x, y, yaw = (float(v) for v in table[index, 1:])
        return abs(float(table[index, 0]) - stamp_s), (x, y, yaw)
