"""
``ellipsoid-nav replay BAG``: recorded clouds or scans -> perception (-> MPC) -> a new bag.

Deterministic offline replay (DESIGN §5, §6): the bag's clouds (or scans) go through the same
per-frame front end as ``perception_node`` (:class:`ellipsoid_perception.frontend.
PerceptionFrontEnd`: pose history, stamp rules, update, background step) one after the other
in log-time order, each with its own header stamp, so the same bag and config always give the
same ellipses. Points not in the fixed frame are moved into it with the odometry pose nearest
in time (by header stamp; replay knows the whole bag's odometry beforehand) and the sensor's
offset on the robot from ``--sensor-pose``, else the bag's ``/tf_static``, else the
``sensor_frames`` / ``sensor_poses`` of the perception params recorded in the bag directory
(``ellipsoid-nav demo`` writes them there), else those of ``--config``; a frame none of them
places is rejected and counted as
``unknown_frame`` (as ``perception_node`` does). With ``--planner``
the MPC runs after every frame from the nearest odometry towards ``/goal_pose``.

This module is the loop and the CLI; ``replay_inputs`` reads the bag, ``replay_truth`` holds
the ground truth and ``replay_output`` the results, the output bag and the PNG.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
from pathlib import Path
import sys
from typing import Any, TYPE_CHECKING

from ellipsoid_common.track import Track
import numpy as np

if TYPE_CHECKING:   # the modules below load rclpy messages: imported when a replay runs
    from ellipsoid_perception.frontend import PerceptionFrontEnd
    from ellipsoid_tools.replay_inputs import PoseTimeline
    from ellipsoid_tools.replay_output import FrameRecord, ReplayResult

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'perception.yaml'
DEFAULT_PLANNER_CONFIG = DEFAULT_CONFIG.with_name('planner.yaml')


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
    # [s] added to each scan's stamp (scan_time_offset_s); None = the value in --config
    scan_time_offset_s: float | None = None
    max_frames: int = 0                        # 0 = all
    # Feed only the clouds the recording's perception answered (a recorded /ellipses row with
    # that stamp), so a live run that skipped clouds (latest-only) is reproduced exactly.
    follow_recorded: bool = False
    overwrite: bool = True
    quiet: bool = False


def _make_planner(options: ReplayOptions) -> tuple[Any, Any]:
    """Return the MPC and the node's safety rules, both from ``options.planner_config``."""
    from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
    from ellipsoid_planner.mpc import MpcPlanner
    path = Path(options.planner_config)
    config = PlannerConfig.from_yaml(path) if path.exists() else PlannerConfig()
    rules = PlannerNodeConfig.from_yaml(path) if path.exists() else PlannerNodeConfig()
    return MpcPlanner(config), rules


def _front_end(options: ReplayOptions, inputs: dict[str, Any], tree: dict[str, Any],
               result: ReplayResult) -> PerceptionFrontEnd:
    """Return the front end with a fresh core, the sensor offsets and all of the odometry."""
    from ellipsoid_nav.nav_conversions import stamp_to_seconds
    from ellipsoid_nav.sensor_conversions import CloudRejected, odometry_pose
    from ellipsoid_perception.config import PerceptionConfig, PerceptionNodeConfig
    from ellipsoid_perception.frontend import PerceptionFrontEnd, Rejection
    from ellipsoid_perception.pipeline import EllipsoidPerception
    from ellipsoid_tools.replay_inputs import recorded_sensor_poses, sensor_offsets

    node = PerceptionNodeConfig.from_yaml(options.config)   # its sensor_frames / sensor_poses
    configured = {**node.static_poses(), **recorded_sensor_poses(options.bag)}
    offsets = sensor_offsets((m.header.frame_id for _, m in inputs['source']),
                             inputs['odom'].child_frame, tree, options.sensor_pose, configured)
    front = PerceptionFrontEnd(EllipsoidPerception(PerceptionConfig.from_yaml(options.config)),
                               options.fixed_frame, options.odom_max_dt, None, offsets,
                               inputs['odom'].child_frame or node.base_frame)
    for msg in inputs['odom_msgs']:
        try:
            added = front.add_pose(stamp_to_seconds(msg.header.stamp), msg.header.frame_id,
                                   odometry_pose(msg))
        except CloudRejected as error:
            added = Rejection(error.reason)
        if isinstance(added, Rejection):
            result.skip(added.reason)
    return front


def scan_time_offset(options: ReplayOptions) -> float:
    """Return the offset [s] added to scan stamps: the option, else the config's node value."""
    from ellipsoid_perception.config import PerceptionNodeConfig
    if options.scan_time_offset_s is not None:
        node = PerceptionNodeConfig(scan_time_offset_s=float(options.scan_time_offset_s))
        node.validate()
        return node.scan_time_offset_s
    return PerceptionNodeConfig.from_yaml(options.config).scan_time_offset_s


def _replay_frame(front: PerceptionFrontEnd, log_ns: int, msg: Any, time_offset_s: float | None,
                  result: ReplayResult) -> FrameRecord | None:
    """
    Decode one source message and run it through the front end; None when skipped.

    :param time_offset_s: a scan's time offset [s] (its stamp is corrected); None: a cloud.
    """
    from ellipsoid_nav.nav_conversions import stamp_to_seconds
    from ellipsoid_nav.sensor_conversions import CloudRejected, cloud_to_xy, scan_to_xy
    from ellipsoid_perception.frontend import Rejection, sensor_stamp
    from ellipsoid_tools.replay_output import covered_share, FrameRecord

    is_scan = time_offset_s is not None
    stamp = stamp_to_seconds(msg.header.stamp)
    if is_scan:
        stamp = sensor_stamp(stamp, time_offset_s)
    try:
        points = scan_to_xy(msg) if is_scan else cloud_to_xy(msg)
    except CloudRejected as error:
        result.skip(error.reason)
        return None
    done = front.process(stamp, msg.header.frame_id, points)
    if isinstance(done, Rejection):
        result.skip(done.reason)
        return None
    return FrameRecord(index=len(result.frames), log_time_ns=log_ns, stamp=stamp,
                       n_points=len(done.points), tracks=done.tracks,
                       compute_ms=done.compute_ms,
                       coverage=covered_share(done.tracks, done.points), points=done.points)


def replay_bag(options: ReplayOptions) -> ReplayResult:
    """Replay one bag through perception (and the MPC); see the module docstring."""
    from ellipsoid_nav.bag import open_bag
    from ellipsoid_nav.nav_conversions import stamp_to_seconds
    from ellipsoid_tools.closed_loop import velocity_error_rows
    from ellipsoid_tools.replay_inputs import (load_inputs, recorded_stamps, safe_decode,
                                               static_transforms)
    from ellipsoid_tools.replay_output import OutputBag, ReplayResult, write_png

    source = options.scan_topic or options.cloud_topic
    with open_bag(options.bag) as bag:
        inputs = load_inputs(bag, source, options.odom_topic)
        tree = static_transforms(bag)
    result = ReplayResult(bag=str(options.bag), source_topic=source, source_frame='')
    result.recorded_counts = [len(safe_decode(m)) for _, m in inputs['recorded']]
    front = _front_end(options, inputs, tree, result)
    planner = _make_planner(options) if options.planner else None
    output = OutputBag(options.out, bool(planner), options.overwrite) if options.out else None
    answered = recorded_stamps(inputs['recorded']) if options.follow_recorded else None
    time_offset = scan_time_offset(options) if options.scan_topic else None
    try:
        for log_ns, msg in inputs['source']:
            if options.max_frames and len(result.frames) >= options.max_frames:
                break
            result.source_frame = result.source_frame or msg.header.frame_id
            if answered is not None and stamp_to_seconds(msg.header.stamp) not in answered:
                result.skip('not_in_recording')
                continue
            frame = _replay_frame(front, log_ns, msg, time_offset, result)
            if frame is None:
                continue
            result.frames.append(frame)
            truth = inputs['truth'].frame(frame.stamp, frame.points) if inputs['truth'] else None
            if truth is not None:
                result.velocity_rows.extend(velocity_error_rows(
                    frame.index, frame.stamp, frame.tracks, frame.points, truth))
            if output is not None:
                output.write_frame(log_ns, frame.tracks, options.fixed_frame, msg.header)
            if planner is not None:
                force, frame.plan = _plan(planner, inputs, frame.stamp, frame.tracks, result)
                if force is not None and output is not None:
                    output.write_force(log_ns, force, options.fixed_frame, msg.header)
    finally:
        if output is not None:
            result.out_bag = output.close()
    if options.png:
        png, timeline = write_png(result, inputs, options.config, options.png,
                                  options.fixed_frame)
        result.png, result.timeline_png = str(png), str(timeline)
    return result


def _plan(planner: tuple[Any, Any], inputs: dict[str, Any], stamp: float,
          tracks: list[Track], result: ReplayResult) -> tuple[np.ndarray | None, np.ndarray]:
    """
    Return the command of ``planner_node``'s decision tree and the MPC's (n, 2) path [m].

    The command is None without odometry; the path is empty when no solve ran.

    The same :func:`ellipsoid_planner.supervisor.supervise` as the node: odometry farther than
    ``odom_timeout`` from the frame's stamp gives zero force, no goal or the goal reached the
    brake, a failed solve the rest of the last plan or the brake; the frame's ellipses are
    fresh by construction.
    """
    from ellipsoid_planner.supervisor import PlannerInputs, supervise
    mpc, rules = planner
    odom: PoseTimeline = inputs['odom']
    found = odom.nearest(stamp)
    no_path = np.zeros((0, 2))
    if found is None:
        return None, no_path
    odom_age, index = found
    x, y, _ = odom.poses[index]
    vx, vy = odom.velocities[index]
    command = supervise(mpc, PlannerInputs(stamp, np.array([x, y, vx, vy]), odom_age,
                                           inputs['goal'], tuple(tracks), 0.0), rules)
    if command.result is None:
        return command.force, no_path
    result.mpc_ms.append(float(command.result.solve_ms))
    return command.force, np.asarray(command.result.trajectory, dtype=float)[:, :2]


# ----------------------------------------------------------------------------- CLI

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the flags of ``ellipsoid-nav replay`` to ``parser``."""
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
                             'default: from the bag /tf_static, else the sensor_poses recorded in '
                             'the bag directory (perception_params.yaml, written by the demo), '
                             'else those of --config (a frame none places is rejected: '
                             'unknown_frame)')
    parser.add_argument('--config', default=str(DEFAULT_CONFIG), help='perception YAML')
    parser.add_argument('--scan-time-offset', type=float, default=None, metavar='S',
                        help='seconds added to each scan stamp before the pose lookup and the '
                             'tracker (negative: the stamps are late; the Neato /scan: -0.2); '
                             'default: scan_time_offset_s of --config')
    parser.add_argument('--planner', action='store_true',
                        help='also run the MPC after every frame (writes /cmd_force)')
    parser.add_argument('--planner-config', default=str(DEFAULT_PLANNER_CONFIG))
    parser.add_argument('--out', default='', help='output bag directory (replaced if present)')
    parser.add_argument('--png', default='',
                        help='write a figure of the replay here (snapshots where something '
                             'happens) and its track timeline beside it (<name>_timeline.png)')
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
    if args.scan_time_offset is not None:
        from ellipsoid_perception.config import SCAN_TIME_OFFSET_LIMIT_S
        if not abs(args.scan_time_offset) <= SCAN_TIME_OFFSET_LIMIT_S:   # NaN refused too
            raise SystemExit(f'--scan-time-offset must be within +-{SCAN_TIME_OFFSET_LIMIT_S} s')
    return ReplayOptions(bag=args.bag, cloud_topic=args.cloud_topic, scan_topic=args.scan_topic,
                         odom_topic=args.odom_topic, fixed_frame=args.fixed_frame,
                         config=args.config, planner=args.planner,
                         planner_config=args.planner_config, out=args.out, png=args.png,
                         sensor_pose=sensor_pose, max_frames=args.max_frames,
                         scan_time_offset_s=args.scan_time_offset,
                         follow_recorded=args.follow_recorded)


def run(args: argparse.Namespace) -> int:
    """Run ``ellipsoid-nav replay``; exit code 0 when at least one frame was replayed."""
    from ellipsoid_tools.replay_output import format_summary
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
