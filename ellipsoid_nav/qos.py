"""QoS profiles named by intent (DESIGN §2), so every node picks the same ones."""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)


def sensor_data(depth: int = 5) -> QoSProfile:
    """
    Best effort, volatile, keep last ``depth`` (5: ROS' sensor-data profile).

    A late point cloud is worth less than the next one. A subscriber that processes only the
    newest (perception) takes depth 1: with 5, rclpy hands it the queue's oldest sample after
    each slow frame, and it answered every cloud ~5 frames late.
    """
    profile = QoSProfile(depth=depth)
    profile.history = qos_profile_sensor_data.history
    profile.reliability = qos_profile_sensor_data.reliability
    profile.durability = qos_profile_sensor_data.durability
    return profile


def reliable(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep last ``depth``: odometry, commands, ellipses, markers."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched(depth: int = 1) -> QoSProfile:
    """Reliable + transient local: late joiners get the last goal or outcome."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
