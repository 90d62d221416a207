"""QoS profiles named by intent (DESIGN §2), so every node picks the same ones."""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)


def sensor_data() -> QoSProfile:
    """Best effort, keep last 5: a late point cloud is worth less than the next one."""
    return qos_profile_sensor_data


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
