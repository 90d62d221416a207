"""
The simulator's frames on ``/tf`` and ``/tf_static``, where tf2_ros is importable.

On a real Jazzy install ``perception_node`` places cloud frames through tf2 (``tf_lookup``), so
the sim says where its frames are: ``fixed_frame -> vehicle_frame`` every frame at the odometry
stamp, and ``vehicle_frame -> sensor_frame`` once, latched (when the sensor has a frame of its
own). Here, with neither tf2_ros nor tf2_msgs, it sends nothing: perception then uses odometry
plus its ``sensor_frames`` / ``sensor_poses`` parameters (DESIGN §5).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from sim_world.config import SimConfig

try:   # any real Jazzy install has tf2_ros; the PyPI rclpy used here does not
    import tf2_ros
except ImportError:   # pragma: no cover - depends on the install
    tf2_ros = None


def transform_stamped(parent: str, child: str, pose: Sequence[float], stamp: Time
                      ) -> TransformStamped:
    """Return the planar transform ``(x [m], y [m], yaw [rad])`` of ``child`` in ``parent``."""
    x, y, yaw = (float(v) for v in pose)
    msg = TransformStamped()
    msg.header.frame_id, msg.header.stamp, msg.child_frame_id = parent, stamp, child
    msg.transform.translation.x, msg.transform.translation.y = x, y
    msg.transform.rotation.z, msg.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return msg


class SimFrames:
    """
    Send the sim's transforms through tf2 broadcasters (nothing without them).

    :param node: the node the tf2_ros broadcasters publish with.
    :param broadcasters: ``(dynamic, static)`` objects with ``sendTransform`` (tests); None:
        tf2_ros's ``TransformBroadcaster`` and ``StaticTransformBroadcaster`` when importable.
    """

    def __init__(self, node: Any, config: SimConfig,
                 broadcasters: tuple[Any, Any] | None = None) -> None:
        if broadcasters is None and tf2_ros is not None:
            broadcasters = (tf2_ros.TransformBroadcaster(node),
                            tf2_ros.StaticTransformBroadcaster(node))
        self.dynamic, static = broadcasters or (None, None)
        self.config = config
        if static is not None and config.sensor_frame != config.vehicle_frame:
            static.sendTransform(transform_stamped(
                config.vehicle_frame, config.sensor_frame, (config.sensor_offset_x_m, 0.0, 0.0),
                Time()))

    def publish(self, state: Sequence[float], heading: float, stamp: Time) -> None:
        """Send ``fixed_frame -> vehicle_frame`` for the state ``[px, py, ...]`` and heading."""
        if self.dynamic is not None:   # the point mass keeps the fixed frame's heading (0)
            self.dynamic.sendTransform(transform_stamped(
                self.config.fixed_frame, self.config.vehicle_frame,
                (state[0], state[1], heading), stamp))
