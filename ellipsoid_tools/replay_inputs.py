"""
What ``ellipsoid-nav replay`` reads from a bag: source messages, odometry, static transforms.

One pass over the bag (:func:`load_inputs`) gives the source clouds or scans in log-time order,
the odometry as a :class:`PoseTimeline` (poses for the front end's pose history, velocities for
the MPC start state), the goal, the ground truth and the recorded ``/ellipses``.
:func:`sensor_offsets` turns ``/tf_static`` (and the node's ``sensor_frames`` / ``sensor_poses``)
into the front end's static sensor poses: the same ones ``perception_node`` uses without tf2.
:func:`recorded_sensor_poses` reads those the recording's perception used from the params file
``ellipsoid-nav demo`` writes into its bag directory (no tf2 here, so no ``/tf_static``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from ellipsoid_common.track import Track
from ellipsoid_nav.ellipse_array import decode_tracks, TableFormatError
from ellipsoid_nav.nav_conversions import pose_stamped_to_goal, quaternion_to_yaw, stamp_to_seconds
from ellipsoid_perception.config import PerceptionNodeConfig
from ellipsoid_perception.poses import compose, IDENTITY, Pose
from ellipsoid_tools.demo_frames import recorded_params_file
from ellipsoid_tools.replay_truth import TruthTimeline
import numpy as np

StaticTree = dict[str, tuple[str, Pose]]   # child frame -> (parent frame, pose in parent)


class PoseTimeline:
    """Odometry poses ``(x, y, yaw)`` by header stamp; :meth:`nearest` looks one up."""

    def __init__(self) -> None:
        self.stamps: list[float] = []
        self.poses: list[tuple[float, float, float]] = []
        self.velocities: list[tuple[float, float]] = []
        self.child_frame = ''

    def add(self, msg: Any) -> None:
        """Store one ``nav_msgs/Odometry``."""
        p = msg.pose.pose
        self.stamps.append(stamp_to_seconds(msg.header.stamp))
        self.poses.append((p.position.x, p.position.y, quaternion_to_yaw(p.orientation)))
        self.velocities.append((msg.twist.twist.linear.x, msg.twist.twist.linear.y))
        self.child_frame = self.child_frame or msg.child_frame_id

    def __len__(self) -> int:
        """Return the number of poses."""
        return len(self.stamps)

    def nearest(self, t: float) -> tuple[float, int] | None:
        """Return ``(|dt| [s], index)`` of the pose nearest to ``t``, None when empty."""
        if not self.stamps:
            return None
        index = int(np.argmin(np.abs(np.asarray(self.stamps) - t)))
        return abs(self.stamps[index] - t), index


def static_transforms(bag: Any) -> StaticTree:
    """
    Return ``child -> (parent, (x, y, yaw))`` from the bag's ``/tf_static`` (last one wins).

    ``tf2_msgs`` is not installed for rclpy here, so the CDR is decoded with ``rosbags``'
    Jazzy typestore; a bag without ``/tf_static`` (or without rosbags) gives ``{}``.
    """
    if '/tf_static' not in bag.topics:
        return {}
    try:
        from rosbags.typesys import Stores, get_typestore   # optional dependency
    except ImportError:
        return {}
    store = get_typestore(Stores.ROS2_JAZZY)
    tree: StaticTree = {}
    for message in bag.messages(['/tf_static']):
        try:
            decoded = store.deserialize_cdr(message.data, 'tf2_msgs/msg/TFMessage')
        except Exception:  # noqa: BLE001 - a broken tf message only loses the offset
            continue
        for tf in decoded.transforms:
            t, q = tf.transform.translation, tf.transform.rotation
            tree[tf.child_frame_id] = (tf.header.frame_id, (t.x, t.y, quaternion_to_yaw(q)))
    return tree


def frame_in(tree: StaticTree, base: str, frame: str) -> Pose | None:
    """Return the pose of ``frame`` in ``base`` by chaining static transforms (None: unrelated)."""
    chain = []
    current = frame
    for _ in range(64):
        if current == base:
            pose = IDENTITY
            for step in reversed(chain):
                pose = compose(pose, step)
            return pose
        if current not in tree:
            return None
        parent, step = tree[current]
        chain.append(step)
        current = parent
    return None


def sensor_offsets(frames: Iterable[str], robot_frame: str, tree: StaticTree,
                   sensor_pose: Sequence[float] | None,
                   configured: Mapping[str, Pose] | None = None) -> dict[str, Pose]:
    """
    Return the sensor frames' poses on the robot: ``sensor_pose``, ``/tf_static``, config.

    Each frame's pose is ``sensor_pose``, else chained from ``/tf_static``, else ``configured``.
    A frame none of them places is left out, so the front end rejects its messages as
    ``'unknown_frame'`` (never guessed to be the robot frame).

    :param frames: the source messages' frame ids.
    :param robot_frame: the odometry's ``child_frame_id`` ('' when unknown).
    :param configured: the node's static poses (``PerceptionNodeConfig.static_poses()``).
    """
    offsets = {}
    for frame in set(frames):
        offset = None
        if sensor_pose is not None:
            offset = tuple(sensor_pose)
        elif robot_frame:
            offset = frame_in(tree, robot_frame, frame)
        if offset is None:
            offset = (configured or {}).get(frame)
        if offset is not None:
            offsets[frame] = offset
    return offsets


def recorded_sensor_poses(bag: str | Path) -> dict[str, Pose]:
    """
    Return the sensor poses the recording's perception used (its ``sensor_frames/_poses``).

    Read from the perception params file in the bag directory
    (:data:`ellipsoid_tools.demo_frames.RECORDED_PERCEPTION_PARAMS`); ``{}`` when the bag has
    none (a bare file, a bag from elsewhere, the committed bags).
    """
    path = recorded_params_file(bag)
    return {} if path is None else PerceptionNodeConfig.from_yaml(path).static_poses()


def load_inputs(bag: Any, source: str, odom_topic: str) -> dict[str, Any]:
    """Read the source messages, odometry, goal, truth and recorded ellipses in one pass."""
    if source not in bag.topics:
        raise SystemExit(f'replay: {bag.path} has no topic {source} '
                         f'(topics: {", ".join(sorted(bag.topics))})')
    wanted = [source, odom_topic, '/goal_pose', '/sim/obstacle_states', '/sim/ground_truth',
              '/ellipses']
    inputs: dict[str, Any] = {'source': [], 'odom': PoseTimeline(), 'goal': None,
                              'truth': TruthTimeline(), 'recorded': [], 'odom_msgs': []}
    for topic, log_ns, msg in bag.deserialized([t for t in wanted if t in bag.topics]):
        if topic == source:
            inputs['source'].append((log_ns, msg))
        elif topic == odom_topic:
            inputs['odom'].add(msg)
            inputs['odom_msgs'].append(msg)
        elif topic == '/goal_pose':
            inputs['goal'] = pose_stamped_to_goal(msg)
        elif topic == '/sim/obstacle_states':
            inputs['truth'].add_states(msg, log_ns)
        elif topic == '/sim/ground_truth':
            inputs['truth'].add_outlines(msg)
        elif topic == '/ellipses':
            inputs['recorded'].append((log_ns, msg))
    inputs['truth'].resolve_times([log_ns for log_ns, _ in inputs['source']],
                                  [stamp_to_seconds(m.header.stamp) for _, m in inputs['source']])
    return inputs


def safe_decode(msg: Any) -> list[Track]:
    """Return the tracks of a recorded ``/ellipses`` message ([] when it is malformed)."""
    try:
        return decode_tracks(msg)
    except TableFormatError:
        return []


def recorded_stamps(recorded: list[tuple[int, Any]]) -> set[float]:
    """Return the source stamps [s] that recorded ``/ellipses`` messages answer."""
    return {track.stamp for _, msg in recorded for track in safe_decode(msg)}
