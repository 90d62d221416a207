"""``ellipsoid-nav replay BAG``: recorded clouds or scans -> perception (-> MPC) -> a new bag.

Deterministic offline replay (DESIGN §5, §6): the bag's clouds (or scans) are fed through the
perception core one after the other in log-time order, each with its own header stamp, so the
same bag and config always give the same ellipses. Points not in the fixed frame are moved into
it with the odometry pose nearest in time (by header stamp); a scan's sensor offset on the
robot comes from the bag's ``/tf_static`` when it has one (else ``--sensor-pose``). With
``--planner`` the MPC runs after every frame from the nearest odometry towards ``/goal_pose``.

Outputs: a bag with ``/ellipses``, ``/ellipses/markers`` (and ``/cmd_force``) at the input
messages' log times, a printed summary (frames, ellipses per frame, ms per frame, coverage per
frame, velocity error against ``/sim/obstacle_states`` when recorded) and an optional PNG.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ellipsoid_common.track import Track

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'perception.yaml'
DEFAULT_PLANNER_CONFIG = DEFAULT_CONFIG.with_name('planner.yaml')
OBSTACLE_FIELDS = ('id', 'x', 'y', 'theta', 'vx', 'vy', 'omega')
WARMUP_FRAMES = 5            # velocity errors are reported from this frame on
COVERAGE_TOL = 1e-6          # level-set slack when counting covered points


# ----------------------------------------------------------------------------- small helpers

def stamp_seconds(stamp: Any) -> float:
    """``builtin_interfaces/Time`` -> seconds [s]."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def yaw_of(q: Any) -> float:
    """Yaw [rad] of a quaternion (rotation about z)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def compose(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """Return the 2D pose ``a ∘ b`` (``b`` expressed in ``a``'s frame), each ``(x, y, yaw)``."""
    ax, ay, ayaw = a
    bx, by, byaw = b
    c, s = math.cos(ayaw), math.sin(ayaw)
    return ax + c * bx - s * by, ay + s * bx + c * by, ayaw + byaw


def covered_share(tracks: Sequence[Track], points: np.ndarray) -> float:
    """Share of ``points`` inside at least one track's ellipse (1.0 for no points)."""
    if len(points) == 0:
        return 1.0
    inside = np.zeros(len(points), dtype=bool)
    for tr in tracks:
        c, s = math.cos(tr.theta), math.sin(tr.theta)
        d = points - np.array([tr.cx, tr.cy])
        along, across = d @ np.array([c, s]), d @ np.array([-s, c])
        inside |= (along / max(tr.r2, 1e-12)) ** 2 + (across / max(tr.r1, 1e-12)) ** 2 \
            <= 1.0 + COVERAGE_TOL
    return float(inside.mean())


def percentile(values: Iterable[float], q: float) -> float:
    """``np.percentile`` that returns NaN for no values."""
    data = np.asarray(list(values), dtype=float)
    return float(np.percentile(data, q)) if data.size else float('nan')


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
        self.stamps.append(stamp_seconds(msg.header.stamp))
        self.poses.append((p.position.x, p.position.y, yaw_of(p.orientation)))
        self.velocities.append((msg.twist.twist.linear.x, msg.twist.twist.linear.y))
        self.child_frame = self.child_frame or msg.child_frame_id

    def __len__(self) -> int:
        return len(self.stamps)

    def nearest(self, t: float) -> tuple[float, int] | None:
        """Return ``(|dt| [s], index)`` of the pose nearest to ``t``, None when empty."""
        if not self.stamps:
            return None
        index = int(np.argmin(np.abs(np.asarray(self.stamps) - t)))
        return abs(self.stamps[index] - t), index


def static_transforms(bag: Any) -> dict[str, tuple[str, tuple[float, float, float]]]:
    """Return ``child -> (parent, (x, y, yaw))`` from the bag's ``/tf_static`` (last one wins).

    ``tf2_msgs`` is not installed for rclpy here, so the CDR is decoded with ``rosbags``'
    Jazzy typestore; a bag without ``/tf_static`` (or without rosbags) gives ``{}``.
    """
    if '/tf_static' not in bag.topics:
        return {}
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        return {}
    store = get_typestore(Stores.ROS2_JAZZY)
    tree: dict[str, tuple[str, tuple[float, float, float]]] = {}
    for message in bag.messages(['/tf_static']):
        try:
            decoded = store.deserialize_cdr(message.data, 'tf2_msgs/msg/TFMessage')
        except Exception:  # noqa: BLE001 - a broken tf message only loses the offset
            continue
        for tf in decoded.transforms:
            t, q = tf.transform.translation, tf.transform.rotation
            tree[tf.child_frame_id] = (tf.header.frame_id, (t.x, t.y, yaw_of(q)))
    return tree


def frame_in(tree: dict[str, tuple[str, tuple[float, float, float]]], base: str,
             frame: str) -> tuple[float, float, float] | None:
    """Pose of ``frame`` in ``base`` by chaining static transforms upwards; None if unrelated."""
    chain = []
    current = frame
    for _ in range(64):
        if current == base:
            pose = (0.0, 0.0, 0.0)
            for step in reversed(chain):
                pose = compose(pose, step)
            return pose
        if current not in tree:
            return None
        parent, step = tree[current]
        chain.append(step)
        current = parent
    return None


# ----------------------------------------------------------------------------- results

@dataclass
class FrameRecord:
    """One replayed frame."""

    index: int
    log_time_ns: int
    stamp: float                  # [s] source header stamp
    n_points: int
    tracks: list[Track]
    compute_ms: float
    coverage: float
    points: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))


@dataclass
class ReplayResult:
    """What a replay produced; :meth:`summary` is what the CLI prints."""

    bag: str
    source_topic: str
    source_frame: str
    frames: list[FrameRecord] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)
    velocity_rows: list[list[float]] = field(default_factory=list)  # closed_loop columns
    mpc_ms: list[float] = field(default_factory=list)
    out_bag: str = ''
    png: str = ''
    recorded_counts: list[int] = field(default_factory=list)

    def velocity_errors(self, warmup_frames: int = WARMUP_FRAMES
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Per-track |v̂ − v| [m/s] and |ω̂ − ω| [rad/s] from frame ``warmup_frames`` on."""
        rows = np.asarray(self.velocity_rows, dtype=float).reshape(-1, 13)
        rows = rows[rows[:, 0] >= warmup_frames]
        return rows[:, 5], rows[:, 6]

    def summary(self) -> dict[str, Any]:
        """Key numbers of the replay (medians, p95, ranges)."""
        counts = [len(f.tracks) for f in self.frames]
        ms = [f.compute_ms for f in self.frames]
        coverage = [f.coverage for f in self.frames]
        out: dict[str, Any] = {
            'bag': self.bag, 'source': self.source_topic, 'source_frame': self.source_frame,
            'frames': len(self.frames), 'skipped': dict(self.skipped),
            'points_per_frame_median': (statistics.median([f.n_points for f in self.frames])
                                        if self.frames else 0),
            'ellipses_per_frame': {'mean': float(np.mean(counts)) if counts else 0.0,
                                   'min': min(counts, default=0), 'max': max(counts, default=0)},
            'ms_per_frame': {'median': percentile(ms, 50), 'p95': percentile(ms, 95)},
            'coverage': {'min': min(coverage, default=1.0),
                         'mean': float(np.mean(coverage)) if coverage else 1.0,
                         'frames_fully_covered': int(sum(c >= 1.0 for c in coverage))},
            'track_ids': len({t.id for f in self.frames for t in f.tracks}),
        }
        if self.velocity_rows:
            err_v, err_w = self.velocity_errors()
            out['velocity_error'] = {
                'after_frame': WARMUP_FRAMES, 'samples': int(err_v.size),
                'v_median': percentile(err_v, 50), 'v_p95': percentile(err_v, 95),
                'omega_median': percentile(err_w, 50), 'omega_p95': percentile(err_w, 95)}
        if self.mpc_ms:
            out['mpc_ms'] = {'median': percentile(self.mpc_ms, 50),
                             'p95': percentile(self.mpc_ms, 95)}
        if self.recorded_counts:
            out['recorded_ellipses_frames'] = len(self.recorded_counts)
        if self.out_bag:
            out['out_bag'] = self.out_bag
        if self.png:
            out['png'] = self.png
        return out


# ----------------------------------------------------------------------------- ground truth

class TruthTimeline:
    """``/sim/obstacle_states`` tables and ``/sim/ground_truth`` outlines, by time."""

    def __init__(self) -> None:
        self.state_times: list[float] = []
        self.state_log_ns: list[int] = []
        self.state_stamped: list[bool] = []
        self.states: list[np.ndarray] = []
        self.outline_times: list[float] = []
        self.outlines: list[tuple[list[np.ndarray], list[int]]] = []

    def add_states(self, msg: Any, log_time_ns: int) -> None:
        """Store one obstacle-state table with its ``stamp`` column when it has one.

        Tables without a stamp get one in :meth:`resolve_times`.
        """
        from ellipsoid_nav.ellipse_array import TableFormatError, decode_table
        try:
            fields, rows = decode_table(msg, OBSTACLE_FIELDS)
        except TableFormatError:
            return
        columns = [fields.index(name) for name in OBSTACLE_FIELDS]
        stamped = 'stamp' in fields and len(rows) > 0
        self.state_times.append(float(rows[0, fields.index('stamp')]) if stamped else
                                log_time_ns * 1e-9)
        self.state_log_ns.append(int(log_time_ns))
        self.state_stamped.append(stamped)
        self.states.append(rows[:, columns].astype(float))

    def resolve_times(self, source_log_ns: Sequence[int], source_stamps: Sequence[float]
                      ) -> None:
        """Give unstamped tables the stamp of the source message received nearest in time.

        The sim publishes a cloud and its obstacle-state table in the same tick, so the two
        arrive (and are logged) within a fraction of a frame period of each other.
        """
        if not len(source_log_ns):
            return
        log_ns = np.asarray(source_log_ns, dtype=np.int64)
        for k, stamped in enumerate(self.state_stamped):
            if not stamped:
                nearest = int(np.argmin(np.abs(log_ns - self.state_log_ns[k])))
                self.state_times[k] = float(source_stamps[nearest])

    def add_outlines(self, msg: Any) -> None:
        """Store one ground-truth MarkerArray (LINE_STRIP outlines, marker id = obstacle id)."""
        polygons, ids, t = [], [], None
        for marker in msg.markers:
            if marker.type != marker.LINE_STRIP or not marker.points:
                continue
            t = stamp_seconds(marker.header.stamp) if t is None else t
            pts = np.array([[p.x, p.y] for p in marker.points], dtype=float)
            if len(pts) > 2 and np.allclose(pts[0], pts[-1]):
                pts = pts[:-1]
            polygons.append(pts)
            ids.append(int(marker.id))
        if t is not None:
            self.outline_times.append(t)
            self.outlines.append((polygons, ids))

    def __bool__(self) -> bool:
        return bool(self.states)

    def frame(self, t: float, points: np.ndarray, max_dt: float = 0.1):
        """Return closed_loop's ``GroundTruthFrame`` nearest to ``t``, None when too far."""
        from ellipsoid_tools.closed_loop import GroundTruthFrame, assign_points_to_polygons
        from sim_world.geometry import polygon_area
        k = int(np.argmin(np.abs(np.asarray(self.state_times) - t)))
        if abs(self.state_times[k] - t) > max_dt:
            return None
        states = self.states[k]
        polygons: list[np.ndarray] = []
        owners = np.zeros(0, dtype=np.int64)
        if self.outlines:
            j = int(np.argmin(np.abs(np.asarray(self.outline_times) - t)))
            if abs(self.outline_times[j] - t) <= max_dt:
                ids = [int(i) for i in states[:, 0]]
                pairs = [(p, ids.index(i)) for p, i in zip(*self.outlines[j]) if i in ids]
                polygons = [p for p, _ in pairs]
                owners = np.asarray([o for _, o in pairs], dtype=np.int64)
        if polygons:
            owner_of_point = assign_points_to_polygons(points, polygons)
            point_obstacle = np.where(owner_of_point >= 0, owners[np.maximum(owner_of_point, 0)],
                                      -1)
        else:
            point_obstacle = np.full(len(points), -1, dtype=np.int64)
        area = float(sum(polygon_area(p) for p in polygons))
        return GroundTruthFrame(polygons, owners, states, point_obstacle, area)


# ----------------------------------------------------------------------------- replay

@dataclass
class ReplayOptions:
    """Everything :func:`replay_bag` needs (the CLI flags)."""

    bag: str
    cloud_topic: str = '/obstacles/points'
    scan_topic: str = ''                       # non-empty: replay scans instead of clouds
    odom_topic: str = '/odom'
    fixed_frame: str = 'odom'
    config: str = str(DEFAULT_CONFIG)
    planner: bool = False
    planner_config: str = str(DEFAULT_PLANNER_CONFIG)
    out: str = ''                              # output bag directory ('' = none)
    png: str = ''
    sensor_pose: tuple[float, float, float] | None = None   # sensor in the odom child frame
    odom_max_dt: float = 0.5                   # [s] largest stamp gap to the pose used
    max_frames: int = 0                        # 0 = all
    # Feed only the clouds the recording's perception answered (a recorded /ellipses row with
    # that stamp), so a live run that skipped clouds (latest-only) is reproduced exactly.
    follow_recorded: bool = False
    overwrite: bool = True
    quiet: bool = False


def _load_inputs(bag: Any, options: ReplayOptions) -> dict[str, Any]:
    """Read the source messages, odometry, goal, truth and recorded ellipses in one pass."""
    source = options.scan_topic or options.cloud_topic
    if source not in bag.topics:
        raise SystemExit(f'replay: {bag.path} has no topic {source} '
                         f'(topics: {", ".join(sorted(bag.topics))})')
    wanted = [source, options.odom_topic, '/goal_pose', '/sim/obstacle_states',
              '/sim/ground_truth', '/ellipses']
    inputs: dict[str, Any] = {'source': [], 'odom': PoseTimeline(), 'goal': None,
                              'truth': TruthTimeline(), 'recorded': []}
    for topic, log_ns, msg in bag.deserialized([t for t in wanted if t in bag.topics]):
        if topic == source:
            inputs['source'].append((log_ns, msg))
        elif topic == options.odom_topic:
            inputs['odom'].add(msg)
        elif topic == '/goal_pose':
            inputs['goal'] = np.array([msg.pose.position.x, msg.pose.position.y])
        elif topic == '/sim/obstacle_states':
            inputs['truth'].add_states(msg, log_ns)
        elif topic == '/sim/ground_truth':
            inputs['truth'].add_outlines(msg)
        elif topic == '/ellipses':
            inputs['recorded'].append((log_ns, msg))
    inputs['truth'].resolve_times([log_ns for log_ns, _ in inputs['source']],
                                  [stamp_seconds(m.header.stamp) for _, m in inputs['source']])
    return inputs


class _FixedFrameMover:
    """Moves a message's points into the fixed frame (DESIGN §5), counting what it cannot."""

    def __init__(self, options: ReplayOptions, odom: PoseTimeline,
                 tree: dict[str, tuple[str, tuple[float, float, float]]]) -> None:
        self.options = options
        self.odom = odom
        self.tree = tree
        self.sensor_offsets: dict[str, tuple[float, float, float]] = {}

    def sensor_offset(self, frame_id: str) -> tuple[float, float, float]:
        """Pose of the message frame in the odometry child frame (tf_static, flag or zero)."""
        if frame_id not in self.sensor_offsets:
            offset = None
            if self.options.sensor_pose is not None:
                offset = tuple(self.options.sensor_pose)
            elif self.odom.child_frame:
                offset = frame_in(self.tree, self.odom.child_frame, frame_id)
            self.sensor_offsets[frame_id] = offset or (0.0, 0.0, 0.0)
        return self.sensor_offsets[frame_id]

    def __call__(self, points: np.ndarray, frame_id: str, stamp: float) -> np.ndarray | str:
        """Return fixed-frame points, or the reason (a counter key) they cannot be placed."""
        from ellipsoid_nav.sensor_conversions import transform_xy
        if frame_id == self.options.fixed_frame:
            return points
        found = self.odom.nearest(stamp)
        if found is None:
            return 'no_odometry'
        dt, index = found
        if dt > self.options.odom_max_dt:
            return 'stale_odometry'
        pose = compose(self.odom.poses[index], self.sensor_offset(frame_id))
        return transform_xy(points, pose)


def _decode(msg: Any, is_scan: bool, max_points: int) -> np.ndarray:
    from ellipsoid_nav.sensor_conversions import cloud_to_xy, scan_to_xy, stride_cap
    if is_scan:
        return stride_cap(scan_to_xy(msg), max_points)
    return cloud_to_xy(msg, max_points)[0]


class _OutputBag:
    """The replay's output bag: ellipses, markers, optional force commands."""

    def __init__(self, path: str, planner: bool, overwrite: bool) -> None:
        from ellipsoid_nav.bag import BagWriter, make_qos_dict
        self.writer = BagWriter(path, overwrite=overwrite,
                                custom_data={'ellipsoid_tools.replay': 'perception replay'})
        qos = [make_qos_dict('reliable', 'volatile', 5)]
        self.writer.add_topic('/ellipses', 'std_msgs/msg/Float64MultiArray', qos)
        self.writer.add_topic('/ellipses/markers', 'visualization_msgs/msg/MarkerArray', qos)
        if planner:
            self.writer.add_topic('/cmd_force', 'geometry_msgs/msg/WrenchStamped',
                                  [make_qos_dict('reliable', 'volatile', 10)])

    def write_frame(self, log_ns: int, tracks: list[Track], frame_id: str, header: Any) -> None:
        from ellipsoid_nav.ellipse_array import encode_tracks
        from ellipsoid_nav.marker_conversions import tracks_to_markers
        self.writer.write_message('/ellipses', encode_tracks(tracks), log_ns)
        self.writer.write_message('/ellipses/markers',
                                  tracks_to_markers(tracks, frame_id, header.stamp), log_ns)

    def write_force(self, log_ns: int, force: np.ndarray, frame_id: str, header: Any) -> None:
        from geometry_msgs.msg import WrenchStamped
        msg = WrenchStamped()
        msg.header.stamp = header.stamp
        msg.header.frame_id = frame_id
        msg.wrench.force.x, msg.wrench.force.y = float(force[0]), float(force[1])
        self.writer.write_message('/cmd_force', msg, log_ns)

    def close(self) -> str:
        return str(self.writer.close())


def _make_planner(options: ReplayOptions) -> Any:
    from ellipsoid_planner.config import PlannerConfig
    from ellipsoid_planner.mpc import MpcPlanner
    config = PlannerConfig.from_yaml(options.planner_config) \
        if Path(options.planner_config).exists() else PlannerConfig()
    return MpcPlanner(config)


def _recorded_stamps(recorded: list[tuple[int, Any]]) -> set[float]:
    """Return the source stamps [s] that recorded ``/ellipses`` messages answer."""
    return {track.stamp for _, msg in recorded for track in _safe_decode(msg)}


def replay_bag(options: ReplayOptions) -> ReplayResult:
    """Replay one bag through perception (and the MPC); see the module docstring."""
    from ellipsoid_nav.bag import open_bag
    from ellipsoid_tools.closed_loop import velocity_error_rows
    from ellipsoid_nav.sensor_conversions import CloudRejected
    from ellipsoid_perception.config import PerceptionConfig
    from ellipsoid_perception.pipeline import EllipsoidPerception

    config = PerceptionConfig.from_yaml(options.config)
    with open_bag(options.bag) as bag:
        inputs = _load_inputs(bag, options)
        tree = static_transforms(bag)
    is_scan = bool(options.scan_topic)
    source = options.scan_topic or options.cloud_topic
    result = ReplayResult(bag=str(options.bag), source_topic=source, source_frame='')
    result.recorded_counts = [len(_safe_decode(m)) for _, m in inputs['recorded']]
    mover = _FixedFrameMover(options, inputs['odom'], tree)
    core = EllipsoidPerception(config)
    planner = _make_planner(options) if options.planner else None
    output = _OutputBag(options.out, bool(planner), options.overwrite) if options.out else None
    last_stamp = None
    answered = _recorded_stamps(inputs['recorded']) if options.follow_recorded else None
    try:
        for log_ns, msg in inputs['source']:
            if options.max_frames and len(result.frames) >= options.max_frames:
                break
            result.source_frame = result.source_frame or msg.header.frame_id
            stamp = stamp_seconds(msg.header.stamp)
            if answered is not None and stamp not in answered:
                result.skipped['not_in_recording'] = result.skipped.get('not_in_recording',
                                                                        0) + 1
                continue
            try:
                points = _decode(msg, is_scan, config.max_points)
            except CloudRejected as error:
                result.skipped[error.reason] = result.skipped.get(error.reason, 0) + 1
                continue
            placed = mover(points, msg.header.frame_id, stamp)
            if isinstance(placed, str):
                result.skipped[placed] = result.skipped.get(placed, 0) + 1
                continue
            if last_stamp is not None and stamp == last_stamp:
                result.skipped['duplicate_stamp'] = result.skipped.get('duplicate_stamp', 0) + 1
                continue
            if last_stamp is not None and stamp < last_stamp:
                core.reset()     # a bag loop: time went backwards (DESIGN §5)
            last_stamp = stamp
            started = time.perf_counter()
            tracks = list(core.update(placed, stamp))
            elapsed_ms = (time.perf_counter() - started) * 1e3
            frame = FrameRecord(index=len(result.frames), log_time_ns=log_ns, stamp=stamp,
                                n_points=len(placed), tracks=tracks, compute_ms=elapsed_ms,
                                coverage=covered_share(tracks, placed), points=placed)
            result.frames.append(frame)
            if inputs['truth']:
                truth = inputs['truth'].frame(stamp, placed)
                if truth is not None:
                    result.velocity_rows.extend(
                        velocity_error_rows(frame.index, stamp, tracks, placed, truth))
            if output is not None:
                output.write_frame(log_ns, tracks, options.fixed_frame, msg.header)
            if planner is not None:
                force = _plan(planner, inputs, stamp, tracks, result)
                if force is not None and output is not None:
                    output.write_force(log_ns, force, options.fixed_frame, msg.header)
    finally:
        if output is not None:
            result.out_bag = output.close()
    if options.png:
        result.png = str(_write_png(result, inputs, options))
    return result


def _safe_decode(msg: Any) -> list[Track]:
    from ellipsoid_nav.ellipse_array import TableFormatError, decode_tracks
    try:
        return decode_tracks(msg)
    except TableFormatError:
        return []


def _plan(planner: Any, inputs: dict[str, Any], stamp: float, tracks: list[Track],
          result: ReplayResult) -> np.ndarray | None:
    """One MPC solve from the odometry nearest to ``stamp``; None without odometry or goal."""
    odom: PoseTimeline = inputs['odom']
    found = odom.nearest(stamp)
    if found is None or inputs['goal'] is None:
        return None
    _, index = found
    x, y, _ = odom.poses[index]
    vx, vy = odom.velocities[index]
    solved = planner.solve(np.array([x, y, vx, vy]), inputs['goal'], tracks, stamp)
    result.mpc_ms.append(float(solved.solve_ms))
    return solved.force


def _write_png(result: ReplayResult, inputs: dict[str, Any], options: ReplayOptions) -> Path:
    from ellipsoid_tools.run_plot import RunData, plot_run, snapshots_from_frames
    snapshots = snapshots_from_frames((f.stamp, f.points, f.tracks) for f in result.frames)
    truth: TruthTimeline = inputs['truth']
    for snap in snapshots:
        if truth.outlines:
            j = int(np.argmin(np.abs(np.asarray(truth.outline_times) - snap.t)))
            snap.polygons = truth.outlines[j][0]
    odom: PoseTimeline = inputs['odom']
    trajectory = np.array([(t, p[0], p[1]) for t, p in sorted(zip(odom.stamps, odom.poses))]) \
        if len(odom) else np.zeros((0, 3))
    title = f'replay of {Path(options.bag).name} ({result.source_topic}, {len(result.frames)} ' \
            f'frames)'
    data = RunData(snapshots=snapshots, trajectory=trajectory, goal=inputs['goal'], title=title)
    return plot_run(data, options.png)


# ----------------------------------------------------------------------------- CLI

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``ellipsoid-nav replay``."""
    parser.add_argument('bag', help='bag directory, bare .mcap or sqlite3 .db3')
    source = parser.add_mutually_exclusive_group()
    source.add_argument('--cloud-topic', default='/obstacles/points',
                        help='PointCloud2 topic to replay (default %(default)s)')
    source.add_argument('--scan-topic', default='',
                        help='replay this LaserScan topic instead of clouds (e.g. /scan)')
    parser.add_argument('--odom-topic', default='/odom',
                        help='odometry for clouds/scans not in the fixed frame')
    parser.add_argument('--fixed-frame', default='odom', help='fixed frame (default odom)')
    parser.add_argument('--sensor-pose', default='',
                        help='x,y,yaw of the sensor in the odometry child frame [m, rad]; '
                             'default: from the bag /tf_static, else 0,0,0')
    parser.add_argument('--config', default=str(DEFAULT_CONFIG), help='perception YAML')
    parser.add_argument('--planner', action='store_true',
                        help='also run the MPC after every frame (writes /cmd_force)')
    parser.add_argument('--planner-config', default=str(DEFAULT_PLANNER_CONFIG))
    parser.add_argument('--out', default='', help='output bag directory (replaced if present)')
    parser.add_argument('--png', default='', help='write a figure of the replay here')
    parser.add_argument('--max-frames', type=int, default=0, help='stop after N frames')
    parser.add_argument('--follow-recorded', action='store_true',
                        help="feed only the clouds the recording's perception answered (its "
                             '/ellipses stamps): reproduces a live run that skipped clouds')
    parser.add_argument('--json', action='store_true', help='print the summary as JSON')


def options_from_args(args: argparse.Namespace) -> ReplayOptions:
    """Build :class:`ReplayOptions` from parsed flags."""
    sensor_pose = None
    if args.sensor_pose:
        values = [float(v) for v in args.sensor_pose.split(',')]
        if len(values) != 3:
            raise SystemExit('--sensor-pose needs x,y,yaw')
        sensor_pose = (values[0], values[1], values[2])
    return ReplayOptions(bag=args.bag, cloud_topic=args.cloud_topic, scan_topic=args.scan_topic,
                         odom_topic=args.odom_topic, fixed_frame=args.fixed_frame,
                         config=args.config, planner=args.planner,
                         planner_config=args.planner_config, out=args.out, png=args.png,
                         sensor_pose=sensor_pose, max_frames=args.max_frames,
                         follow_recorded=args.follow_recorded)


def format_summary(summary: dict[str, Any]) -> str:
    """Human-readable lines of a replay summary."""
    e = summary['ellipses_per_frame']
    lines = [
        f"replay {summary['bag']}: {summary['frames']} frames of {summary['source']} "
        f"(frame {summary['source_frame'] or '?'}), skipped {summary['skipped'] or 'none'}",
        f"  ellipses per frame: mean {e['mean']:.2f}, min {e['min']}, max {e['max']}; "
        f"{summary['track_ids']} track ids",
        f"  ms per frame: median {summary['ms_per_frame']['median']:.1f}, "
        f"p95 {summary['ms_per_frame']['p95']:.1f}",
        f"  coverage per frame: min {summary['coverage']['min']:.3f}, mean "
        f"{summary['coverage']['mean']:.3f}, fully covered "
        f"{summary['coverage']['frames_fully_covered']}/{summary['frames']}",
    ]
    if 'velocity_error' in summary:
        v = summary['velocity_error']
        lines.append(f"  velocity error after frame {v['after_frame']} ({v['samples']} samples): "
                     f"|dv| median {v['v_median']:.3f} p95 {v['v_p95']:.3f} m/s, |dw| median "
                     f"{v['omega_median']:.3f} p95 {v['omega_p95']:.3f} rad/s")
    if 'mpc_ms' in summary:
        lines.append(f"  MPC ms: median {summary['mpc_ms']['median']:.1f}, "
                     f"p95 {summary['mpc_ms']['p95']:.1f}")
    if 'out_bag' in summary:
        lines.append(f"  wrote {summary['out_bag']}")
    if 'png' in summary:
        lines.append(f"  figure {summary['png']}")
    return '\n'.join(lines)


def run(args: argparse.Namespace) -> int:
    """Run ``ellipsoid-nav replay``; exit code 0 when at least one frame was replayed."""
    result = replay_bag(options_from_args(args))
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        print(format_summary(summary))
    if not result.frames:
        print('replay: no frame could be replayed', file=sys.stderr)
        return 1
    return 0
