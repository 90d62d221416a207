"""
The predicted-obstacle cloud of ``perception_node``: Nav2's costmap input (DESIGN §4).

Declares the :class:`ellipsoid_perception.prediction.PredictionConfig` parameters on the node,
creates the ``PointCloud2`` publisher and, per answered frame, publishes the points filling the
tracks' predicted ellipses over the horizon in the fixed frame, stamped with the source cloud
stamp (x, y, z float32, z = 0). With nobody subscribed nothing is computed, so the closed loop
pays for it only when a costmap (or a viewer) listens.
"""
from __future__ import annotations

from typing import Sequence

from builtin_interfaces.msg import Time
from ellipsoid_common.track import Track
from ellipsoid_nav import qos
from ellipsoid_nav.nav_conversions import stamp_to_seconds
from ellipsoid_nav.ros_params import declare_config
from ellipsoid_nav.sensor_conversions import xy_to_cloud
from ellipsoid_perception.prediction import predicted_points, PredictionConfig
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2


class PredictedCloudPublisher:
    """Publishes the predicted ellipses of each frame as a fixed-frame ``PointCloud2``."""

    def __init__(self, node: Node) -> None:
        """Declare the prediction parameters on ``node`` and create the publisher."""
        self.config = declare_config(node, PredictionConfig, self._on_change)
        # Reliable: a best-effort subscriber (Nav2's sensor QoS) matches it as well.
        self._pub = node.create_publisher(PointCloud2, self.config.predicted_cloud_topic,
                                          qos.reliable(2))

    def _on_change(self, config: PredictionConfig) -> None:
        self.config = config      # one reference swap: a frame uses the old or the new one

    def publish(self, tracks: Sequence[Track], stamp: Time, frame_id: str) -> bool:
        """Publish the predicted points from ``stamp`` on; return False when nobody listens."""
        if self._pub.get_subscription_count() == 0:
            return False
        points = predicted_points(tracks, stamp_to_seconds(stamp), self.config)
        self._pub.publish(xy_to_cloud(points, frame_id, stamp))
        return True
