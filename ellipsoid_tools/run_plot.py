"""
The pictures of one recorded run: the snapshot PNG (:mod:`world_plot`) and its timeline.

:func:`read_recording` reads what the pictures need from a bag in one pass (``/ellipses``,
the clouds, ``/odom`` with heading, ``/goal_pose``, ``/sim/ground_truth``, ``/planner/path``);
:func:`write_run_figures` is shared with ``ellipsoid-nav replay``: it picks the instants where
something happens (:func:`snapshot_choice.choose_snapshots`: minimum clearance, new ids, the
fastest track, the largest velocity jump), draws them with :func:`world_plot.plot_world` and
writes the track timeline (:mod:`timeline_plot`) next to the PNG. :func:`load_run` with evenly
spaced instants is what ``ellipsoid-nav gif`` animates.

No rclpy import: bag reading goes through :mod:`ellipsoid_nav.bag`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

from ellipsoid_common.track import Track
from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.ellipse_array import decode_tracks, TableFormatError
from ellipsoid_nav.nav_conversions import quaternion_to_yaw, stamp_to_seconds
from ellipsoid_nav.sensor_conversions import cloud_to_xy, CloudRejected
from ellipsoid_perception.pipeline import clean_points
from ellipsoid_perception.poses import compose, IDENTITY, Pose, transform_xy
from ellipsoid_tools.replay_inputs import recorded_sensor_poses
from ellipsoid_tools.snapshot_choice import choose_snapshots, DEFAULT_PANELS, FrameFacts
from ellipsoid_tools.timeline_plot import plot_timeline, timeline_path, timeline_rows
from ellipsoid_tools.world_plot import (plot_world, pose_at, RunData, Snapshot,
                                        VEHICLE_RADIUS, VELOCITY_ARROW_S)
import numpy as np

__all__ = ['RunData', 'Snapshot', 'VEHICLE_RADIUS', 'VELOCITY_ARROW_S', 'load_run', 'plot_bag',
           'read_recording', 'write_run_figures']

DEFAULT_INSTANTS = DEFAULT_PANELS
PATH_TOPIC = '/planner/path'
MAX_POINTS = 20000


def pick_instants(times: Sequence[float], n_instants: int = DEFAULT_INSTANTS) -> list[int]:
    """Return indices of ``n_instants`` times spread evenly from first to last (no repeats)."""
    if len(times) == 0:
        return []
    order = np.argsort(np.asarray(times, dtype=float))
    picks = np.linspace(0, len(order) - 1, num=min(n_instants, len(order)))
    return sorted({int(order[int(round(p))]) for p in picks})


def nearest_index(times: np.ndarray, t: float) -> int:
    """Index of the time in ``times`` closest to ``t`` (``times`` need not be sorted)."""
    return int(np.argmin(np.abs(np.asarray(times, dtype=float) - t)))


def markers_to_polygons(msg) -> list[np.ndarray]:
    """Return the LINE_STRIP / LINE_LIST outlines of a ``/sim/ground_truth`` MarkerArray."""
    polygons = []
    for marker in msg.markers:
        if marker.type not in (marker.LINE_STRIP, marker.LINE_LIST) or not marker.points:
            continue
        polygons.append(np.array([[p.x, p.y] for p in marker.points], dtype=float))
    return polygons


def markers_stamp(msg) -> float | None:
    """Stamp [s] of the first marker of an array, None when empty."""
    for marker in msg.markers:
        return stamp_to_seconds(marker.header.stamp)
    return None


def path_to_xy(msg) -> np.ndarray:
    """Return the (n, 2) positions [m] of a ``nav_msgs/Path``."""
    return np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses],
                    dtype=float).reshape(-1, 2)


@dataclass
class Recording:
    """What a recorded run holds for its pictures, each stream by stamp [s]."""

    name: str
    frames: list[tuple[float, list[Track]]] = field(default_factory=list)   # /ellipses
    clouds: list[tuple[float, Any]] = field(default_factory=list)           # undecoded clouds
    truth: list[tuple[float, list[np.ndarray]]] = field(default_factory=list)
    odom: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, yaw
    paths: list[tuple[float, np.ndarray]] = field(default_factory=list)      # MPC paths
    goal: np.ndarray | None = None
    frame_id: str = ''           # the fixed frame (odometry's header frame)
    robot_frame: str = ''        # odometry's child frame
    sensor_poses: dict[str, Pose] = field(default_factory=dict)   # recorded by the demo

    def trajectory(self) -> np.ndarray:
        """Return the (n, 4) odometry ``t, x, y, yaw`` sorted by time."""
        return np.array(sorted(self.odom)) if self.odom else np.zeros((0, 4))

    def nearest(self, stream: list[tuple[float, Any]], t: float) -> Any:
        """Return the item of ``stream`` nearest in time to ``t``, None for an empty stream."""
        if not stream:
            return None
        return stream[nearest_index(np.array([s[0] for s in stream]), t)][1]


def _add_message(rec: Recording, topic: str, log_ns: int, msg: Any, topics: dict[str, str]
                 ) -> None:
    """File one bag message into ``rec`` by its topic's role."""
    role = topics.get(topic)
    if role == 'cloud':
        rec.clouds.append((stamp_to_seconds(msg.header.stamp), msg))
    elif role == 'ellipses':
        try:
            tracks = decode_tracks(msg)
        except TableFormatError:
            return
        rec.frames.append((tracks[0].stamp if tracks else log_ns * 1e-9, tracks))
    elif role == 'odom':
        p = msg.pose.pose
        rec.odom.append((stamp_to_seconds(msg.header.stamp), p.position.x, p.position.y,
                         quaternion_to_yaw(p.orientation)))
        rec.frame_id = rec.frame_id or msg.header.frame_id
        rec.robot_frame = rec.robot_frame or msg.child_frame_id
    elif role == 'goal':
        rec.goal = np.array([msg.pose.position.x, msg.pose.position.y])
    elif role == 'truth':
        stamp, polygons = markers_stamp(msg), markers_to_polygons(msg)
        if stamp is not None and polygons:
            rec.truth.append((stamp, polygons))
    elif role == 'path':
        rec.paths.append((stamp_to_seconds(msg.header.stamp), path_to_xy(msg)))


def read_recording(bag_path: str | Path, cloud_topic: str = '/obstacles/points',
                   ellipses_topic: str = '/ellipses', odom_topic: str = '/odom') -> Recording:
    """Read what the pictures need from a recorded bag (missing topics are left out)."""
    reader = open_bag(bag_path)
    topics = {cloud_topic: 'cloud', ellipses_topic: 'ellipses', odom_topic: 'odom',
              '/goal_pose': 'goal', '/sim/ground_truth': 'truth', PATH_TOPIC: 'path'}
    rec = Recording(name=Path(bag_path).name, sensor_poses=recorded_sensor_poses(bag_path))
    for topic, log_ns, msg in reader.deserialized([t for t in topics if t in reader.topics]):
        _add_message(rec, topic, log_ns, msg, topics)
    if not rec.frames:      # no /ellipses: the clouds' instants, without ellipses
        rec.frames = [(t, []) for t, _ in rec.clouds]
    rec.frame_id = rec.frame_id or (rec.clouds[0][1].header.frame_id if rec.clouds else '')
    return rec


def cloud_in_fixed_frame(rec: Recording, cloud: Any, t: float) -> np.ndarray:
    """
    Return the cloud's points [m] in the fixed frame, (0, 2) when its frame cannot be placed.

    A cloud in the robot frame or in a recorded sensor frame (the demo's ``laser``) is moved
    with the odometry pose at ``t``, so the points lie where the ellipses are.
    """
    xy = cloud_to_xy(cloud)
    frame = cloud.header.frame_id
    if frame == rec.frame_id or not frame:
        return xy
    offset = IDENTITY if frame == rec.robot_frame else rec.sensor_poses.get(frame)
    pose = pose_at(rec.trajectory(), t)
    if offset is None or pose is None:
        return np.zeros((0, 2))
    return transform_xy(xy, compose(tuple(pose[1:4]), offset))


def snapshot_of(rec: Recording, index: int, max_points: int = MAX_POINTS) -> Snapshot:
    """Return frame ``index`` of ``rec``: its tracks, the nearest cloud, outlines and path."""
    t, tracks = rec.frames[index]
    snap = Snapshot(t=t, tracks=list(tracks), polygons=rec.nearest(rec.truth, t) or [])
    cloud = rec.nearest(rec.clouds, t)
    if cloud is not None:
        try:
            snap.points = clean_points(cloud_in_fixed_frame(rec, cloud, t), max_points)[0]
        except CloudRejected:
            pass
    plan = rec.nearest(rec.paths, t)
    if plan is not None:
        snap.plan = plan
    return snap


def base_data(rec: Recording, title: str = '') -> RunData:
    """Return the figure's run data without snapshots (trajectory, goal, frame, title)."""
    return RunData(snapshots=[], trajectory=rec.trajectory(), goal=rec.goal,
                   title=title or rec.name, frame_id=rec.frame_id or 'odom',
                   t0=rec.frames[0][0] if rec.frames else None)


def load_run(bag_path: str | Path, n_instants: int = DEFAULT_INSTANTS, **topics: str
             ) -> RunData:
    """Read a bag and return ``n_instants`` evenly spaced snapshots (the GIF's frames)."""
    rec = read_recording(bag_path, **topics)
    data = base_data(rec)
    data.snapshots = [snapshot_of(rec, k)
                      for k in pick_instants([t for t, _ in rec.frames], n_instants)]
    return data


def robot_xy(trajectory: np.ndarray, t: float) -> np.ndarray | None:
    """Return the robot position [m] at ``t`` (last pose at or before it), None without poses."""
    pose = pose_at(trajectory, t)
    return None if pose is None else pose[1:3]


def write_run_figures(frames: Sequence[tuple[float, Sequence[Track]]],
                      snapshot_at: Callable[[int], Snapshot], data: RunData,
                      png_path: str | Path,
                      outlines_at: Callable[[float], list[np.ndarray]] | None = None,
                      n_panels: int = DEFAULT_PANELS) -> tuple[Path, Path]:
    """
    Write the snapshot PNG and its timeline ``<png>_timeline.png``; return both paths.

    :param frames: every frame of the run, ``(t [s], tracks)`` in time order.
    :param snapshot_at: frame index -> its :class:`Snapshot` (points are decoded only for
        the chosen frames).
    :param data: trajectory, goal, frame id and title; its snapshots are replaced.
    :param outlines_at: time -> the true outlines, for the clearance (None: to the ellipses).
    """
    facts = [FrameFacts(t, list(tracks), robot_xy(data.trajectory, t),
                        outlines_at(t) if outlines_at else []) for t, tracks in frames]
    picks = choose_snapshots(facts, data.vehicle_radius, n_panels)
    data.snapshots = [replace(snapshot_at(p.index), caption=p.caption) for p in picks]
    if data.t0 is None and frames:
        data.t0 = frames[0][0]
    png = plot_world(data, png_path)
    timeline = plot_timeline(timeline_rows(frames), timeline_path(png),
                             f'{data.title}\ntrack ids and speeds over time',
                             marks=[s.t for s in data.snapshots], t0=data.t0)
    return png, timeline


def plot_bag(bag_path: str | Path, png_path: str | Path, n_instants: int = DEFAULT_INSTANTS,
             title: str = '', **topics: str) -> Path:
    """
    Draw a recorded run (what ``ellipsoid-nav demo`` leaves next to its bag); return the PNG.

    The timeline goes next to it (:func:`timeline_plot.timeline_path`).
    """
    rec = read_recording(bag_path, **topics)
    truth = rec.truth
    png, _ = write_run_figures(rec.frames, lambda k: snapshot_of(rec, k),
                               base_data(rec, title), png_path,
                               (lambda t: rec.nearest(truth, t)) if truth else None, n_instants)
    return png
