"""
The sim node's message checks and odometry: commands in, ready answers, the vehicle's odometry.

ROS message <-> numpy only (no node): ``sim_world_node`` calls these so that it stays wiring.
"""
from __future__ import annotations

from typing import Sequence

from ellipsoid_nav.ellipse_array import decode_table, TableFormatError
from ellipsoid_nav.nav_conversions import StampLike, state_to_odometry, wrench_stamped_to_force
from geometry_msgs.msg import Twist, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from std_msgs.msg import Float64MultiArray


def answer_stamp(msg: Float64MultiArray) -> float | None:
    """
    Return the newest ``stamp`` of a self-describing table (an ``/ellipses`` answer), if any.

    An empty world is an answer with no rows and hence no stamp: ``None``.
    """
    try:
        fields, rows = decode_table(msg)
    except TableFormatError:
        return None
    if 'stamp' not in fields or len(rows) == 0:
        return None
    return float(np.max(np.asarray(rows, dtype=float)[:, list(fields).index('stamp')]))


def check_force(msg: WrenchStamped, limit_n: float, frames: tuple[str, ...]
                ) -> tuple[np.ndarray | None, str]:
    """
    Return ``(force [N], '')`` for a usable command or ``(None, reason)``.

    ``base_link`` is parallel to ``odom`` (the point mass never turns), so a force in either
    frame (or with no frame) is the same vector.
    """
    force = wrench_stamped_to_force(msg)
    if not np.all(np.isfinite(force)):
        return None, f'non-finite force {force.tolist()}'
    if np.any(np.abs(force) > limit_n):
        return None, f'force {force.tolist()} beyond command_limit_n = {limit_n} N'
    if msg.header.frame_id not in frames:
        return None, f'frame {msg.header.frame_id!r} is not one of {frames}'
    return force, ''


def check_twist(msg: Twist) -> tuple[np.ndarray | None, str]:
    """
    Return ``([v [m/s], omega [rad/s]], '')`` of a unicycle command or ``(None, reason)``.

    ``linear.x`` and ``angular.z`` in the base frame (a ``cmd_vel``); the other components
    cannot be followed by a differential drive and are ignored. Values beyond the limits are
    clipped by the base, not rejected; only a non-finite command is.
    """
    command = np.array([msg.linear.x, msg.angular.z], dtype=float)
    if not np.all(np.isfinite(command)):
        return None, f'non-finite cmd_vel (v, omega) = {command.tolist()}'
    return command, ''


def vehicle_odometry(state: Sequence[float], stamp: StampLike, frame_id: str,
                     child_frame_id: str, heading: float = 0.0, yaw_rate: float = 0.0
                     ) -> Odometry:
    """Return the odometry of the vehicle: pose with its yaw, twist in ``frame_id`` (our sim)."""
    msg = state_to_odometry(state, stamp, frame_id, child_frame_id, heading)
    msg.twist.twist.angular.z = float(yaw_rate)
    return msg
