"""
Pure adapters between ROS navigation messages and the numpy values the cores use.

No rclpy: message classes only, so the cores' tests and tools can use these too. Units SI,
fixed frame ``odom`` unless told otherwise. Stamps are ``builtin_interfaces/Time`` in messages
and float seconds everywhere else.
"""
from __future__ import annotations

import math
from typing import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Quaternion, WrenchStamped
from nav_msgs.msg import Odometry, Path
import numpy as np

StampLike = float | Time


def stamp_to_seconds(stamp: Time) -> float:
    """Return a ``builtin_interfaces/Time`` as float seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def seconds_to_stamp(seconds: float) -> Time:
    """Return float seconds as a ``builtin_interfaces/Time`` (nanoseconds rounded, carried)."""
    total_ns = int(round(float(seconds) * 1e9))
    sec, nanosec = divmod(total_ns, 1_000_000_000)
    return Time(sec=int(sec), nanosec=int(nanosec))


def _as_stamp(stamp: StampLike) -> Time:
    return stamp if isinstance(stamp, Time) else seconds_to_stamp(stamp)


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Return the quaternion of a rotation by ``yaw`` [rad] about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def quaternion_to_yaw(q: Quaternion) -> float:
    """Return the z rotation [rad] of a quaternion (roll and pitch ignored)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odometry_to_state(msg: Odometry, twist_in_child_frame: bool = False
                      ) -> tuple[float, np.ndarray]:
    """
    Return ``(stamp [s], [px, py, vx, vy])`` of an odometry message.

    REP 105 puts the twist in ``child_frame_id`` (the robot frame); our simulator publishes it
    in the fixed frame, which is the default here. With ``twist_in_child_frame`` the linear
    velocity is rotated by the pose's yaw into the fixed frame.
    """
    pose = msg.pose.pose
    linear = msg.twist.twist.linear
    velocity = np.array([linear.x, linear.y], dtype=float)
    if twist_in_child_frame:
        yaw = quaternion_to_yaw(pose.orientation)
        c, s = math.cos(yaw), math.sin(yaw)
        velocity = np.array([c * velocity[0] - s * velocity[1], s * velocity[0] + c * velocity[1]])
    state = np.array([pose.position.x, pose.position.y, velocity[0], velocity[1]], dtype=float)
    return stamp_to_seconds(msg.header.stamp), state


def state_to_odometry(state: Sequence[float], stamp: StampLike, frame_id: str = 'odom',
                      child_frame_id: str = 'base_link', yaw: float = 0.0) -> Odometry:
    """Return an odometry message for ``[px, py, vx, vy]``; twist in ``frame_id`` (our sim)."""
    msg = Odometry()
    msg.header.stamp = _as_stamp(stamp)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(state[0])
    msg.pose.pose.position.y = float(state[1])
    msg.pose.pose.orientation = yaw_to_quaternion(yaw)
    msg.twist.twist.linear.x = float(state[2])
    msg.twist.twist.linear.y = float(state[3])
    return msg


def pose_stamped_to_goal(msg: PoseStamped) -> np.ndarray:
    """Return the goal position ``[x, y]`` [m] of a ``PoseStamped`` (orientation ignored)."""
    return np.array([msg.pose.position.x, msg.pose.position.y], dtype=float)


def path_to_points(msg: Path) -> np.ndarray:
    """Return the positions ``(n, 2)`` [m] of a ``nav_msgs/Path`` (orientations ignored)."""
    return np.array([[pose.pose.position.x, pose.pose.position.y] for pose in msg.poses],
                    dtype=float).reshape(-1, 2)


def goal_to_pose_stamped(goal: Sequence[float], stamp: StampLike, frame_id: str = 'odom',
                         yaw: float = 0.0) -> PoseStamped:
    """Return a ``PoseStamped`` goal at ``[x, y]`` [m]."""
    msg = PoseStamped()
    msg.header.stamp = _as_stamp(stamp)
    msg.header.frame_id = frame_id
    msg.pose.position.x = float(goal[0])
    msg.pose.position.y = float(goal[1])
    msg.pose.orientation = yaw_to_quaternion(yaw)
    return msg


def force_to_wrench_stamped(force: Sequence[float], stamp: StampLike,
                            frame: str = 'odom') -> WrenchStamped:
    """Return a ``WrenchStamped`` with ``force.x, force.y`` = ``force`` [N] in ``frame``."""
    msg = WrenchStamped()
    msg.header.stamp = _as_stamp(stamp)
    msg.header.frame_id = frame
    msg.wrench.force.x = float(force[0])
    msg.wrench.force.y = float(force[1])
    return msg


def wrench_stamped_to_force(msg: WrenchStamped) -> np.ndarray:
    """Return ``[Fx, Fy]`` [N] of a ``WrenchStamped`` (torque and z ignored)."""
    return np.array([msg.wrench.force.x, msg.wrench.force.y], dtype=float)


def trajectory_to_path(trajectory: np.ndarray, frame: str, stamp: StampLike,
                       dt: float) -> Path:
    """
    Return a ``nav_msgs/Path`` of predicted states ``(N+1, 4)``.

    Pose i is stamped ``stamp + i dt`` and faces along its velocity (yaw 0 at rest).
    """
    trajectory = np.asarray(trajectory, dtype=float).reshape(-1, 4)
    start = stamp_to_seconds(stamp) if isinstance(stamp, Time) else float(stamp)
    path = Path()
    path.header.stamp = _as_stamp(stamp)
    path.header.frame_id = frame
    for i, (px, py, vx, vy) in enumerate(trajectory):
        yaw = math.atan2(vy, vx) if (vx * vx + vy * vy) > 1e-12 else 0.0
        path.poses.append(goal_to_pose_stamped((px, py), start + i * dt, frame, yaw))
    return path
