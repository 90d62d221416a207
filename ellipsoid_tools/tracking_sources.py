"""
The frames the tracking benchmark feeds every method: sim lidar with truth, and a real bag.

Sim: each scenario is driven once by our MPC on map sensing (the paper's setting: every
obstacle point, default perception; IPOPT's CPU cap raised so the path does not depend on the
machine's load), at 20 Hz; that vehicle path is then the lidar's path for
every method and both lidar rates, so all trackers see the very same scans (same poses, same
noise seed) and differ only in what they make of them. The lidar is ray-cast from the path at
each frame stamp against the true polygons at that time, and every return knows the obstacle it
hit (``sim_world.sensing.LidarScan.point_obstacle_ids``).

Real bag: ``/projected_stable_scan`` clouds are already in ``odom``; ``/scan`` LaserScans are in
``base_laser_link`` and go to ``odom`` with the odometry pose nearest by stamp composed with the
``/tf_static`` offset of the laser on the robot (as ``ellipsoid-nav replay`` does), their stamps
first corrected by the Neato's scan time offset (:data:`NEATO_SCAN_TIME_OFFSET_S`, as
``scan_time_offset_s`` does in the node and replay).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.nav_conversions import stamp_to_seconds
from ellipsoid_nav.sensor_conversions import cloud_to_xy, odometry_pose, scan_to_xy
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.frontend import sensor_stamp
from ellipsoid_perception.pipeline import clean_points, EllipsoidPerception
from ellipsoid_perception.poses import compose, transform_xy
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.mpc import MpcPlanner
from ellipsoid_tools.replay_inputs import frame_in, static_transforms
import numpy as np
from sim_world.config import LidarConfig, SimConfig
from sim_world.obstacles import ELLIPSES_PER_KIND
from sim_world.scenario import Scenario
from sim_world.sensing import Lidar
from sim_world.world import SimWorld

MAX_CLOUD_POINTS = 100000
# [s] added to the Neato's /scan stamps: its driver stamps a scan at arrival, 0.2 s after it
# was taken; its own /projected_stable_scan (the same scans) is stamped 0.2 s earlier, and the
# scan placed at stamp - 0.2 s lands on that cloud (docs/design.md "Sensor time offset").
NEATO_SCAN_TIME_OFFSET_S = -0.2
# IPOPT CPU cap of the reference drive [s]: far above a solve's need, so the path does not
# depend on how loaded the machine is (the node's 0.04 s would brake on a slow frame).
DRIVE_MAX_CPU_TIME_S = 1.0
# The planner profile of the reference drive: Table I + guide, the default before issue 13,
# kept on purpose (not the fast default) so every sim sequence of the tracking benchmark, and
# with it its numbers, stays comparable with the runs before the default changed.
DRIVE_PLANNER_CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'planner_table1.yaml'


@dataclass
class TruthObject:
    """One true object: static or not, how many ellipse parts it has, whether ids count."""

    obj_id: int
    static: bool
    parts: int = 1
    identity: bool = True        # id switches / IDF1 are counted for it


@dataclass
class TruthFrame:
    """One frame as every method sees it, with the truth the metrics need."""

    stamp: float                 # [s]
    points: np.ndarray           # (n, 2) in the fixed frame [m]
    owner: np.ndarray            # (n,) object id of each point; -1 = unlabelled (ignored)
    states: dict[int, np.ndarray] = field(default_factory=dict)  # id -> (id,x,y,θ,vx,vy,ω)
    robot: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (x, y, yaw) [m, rad]
    # Where the beams came from, (x, y) [m] in the fixed frame, as the perception front end
    # derives it (PerceptionFrontEnd._place); None: unknown (no beams' evidence).
    origin: np.ndarray | None = None


@dataclass
class Sequence:
    """Frames of one source plus its objects; ``info`` says where they came from."""

    name: str
    frames: list[TruthFrame]
    objects: dict[int, TruthObject]
    info: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------- sim

def drive_reference(scenario: Scenario, perception_config: PerceptionConfig,
                    rate_hz: float = 20.0) -> tuple[np.ndarray, str]:
    """
    Drive the scenario with our MPC on map sensing; return ((k, 3) t, x, y path, status).

    The planner is ``DRIVE_PLANNER_CONFIG`` (Table I + guide) but for the CPU cap
    (``DRIVE_MAX_CPU_TIME_S``), so the path, and with it every lidar frame, is the same on any
    machine and load.
    """
    world = SimWorld(scenario, SimConfig(sensing_mode='map', sensor_rate_hz=rate_hz))
    perception = EllipsoidPerception(perception_config)
    planner = MpcPlanner(dataclasses.replace(PlannerConfig.from_yaml(DRIVE_PLANNER_CONFIG),
                                             max_cpu_time=DRIVE_MAX_CPU_TIME_S))
    goal = np.asarray(scenario.goal, dtype=float)[:2]
    observation = world.observe()
    path = [(observation.t, *observation.state[:2])]
    while observation.outcome is None:
        tracks = perception.update(observation.points, observation.t)
        result = planner.solve(observation.state[:4], goal, tracks, observation.t)
        observation = world.step(np.asarray(result.force, dtype=float)[:2])
        path.append((observation.t, *observation.state[:2]))
    return np.asarray(path), str(observation.outcome.status)


def lidar_sequence(scenario: Scenario, path: np.ndarray, rate_hz: float, seed: int = 0,
                   beams: int = 360, noise_m: float = 0.01) -> Sequence:
    """Ray-cast the lidar from ``path`` (t, x, y) at ``rate_hz`` and keep the truth per frame."""
    world = SimWorld(scenario, SimConfig(sensing_mode='lidar'))
    lidar = Lidar(LidarConfig(beams=beams, range_noise_std_m=noise_m))
    rng = np.random.default_rng(seed)
    frames = []
    for stamp in np.arange(0.0, path[-1, 0] + 1e-9, 1.0 / rate_hz):
        origin = [np.interp(stamp, path[:, 0], path[:, 1]),
                  np.interp(stamp, path[:, 0], path[:, 2])]
        scan = lidar.scan(origin, world.polygons(float(stamp)), rng)
        states = {int(row[0]): row for row in world.obstacle_states(float(stamp))}
        frames.append(TruthFrame(float(stamp), scan.points, scan.point_obstacle_ids.astype(int),
                                 states, np.array([*origin, 0.0]), np.array(origin)))
    objects = {spec.id: TruthObject(spec.id, spec.is_static, ELLIPSES_PER_KIND[spec.kind])
               for spec in scenario.obstacles}
    return Sequence(f'{scenario.name}@{rate_hz:g}Hz', frames, objects,
                    {'rate_hz': rate_hz, 'beams': beams, 'noise_m': noise_m})


# ------------------------------------------------------------------------------- real bag

def bag_frames(bag_dir: str | Path, topic: str, odom_topic: str = '/odom',
               scan_time_offset_s: float = 0.0) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Return ``(stamp [s], points (n, 2) in odom [m], robot pose (x, y, yaw))`` per message."""
    return [frame[:3] for frame in bag_frames_with_origin(bag_dir, topic, odom_topic,
                                                          scan_time_offset_s)]


def bag_frames_with_origin(bag_dir: str | Path, topic: str, odom_topic: str = '/odom',
                           scan_time_offset_s: float = 0.0
                           ) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    """
    Return :func:`bag_frames`' tuples plus the sensor origin ``(x, y)`` [m] in odom.

    The origin as the perception front end takes it (``PerceptionFrontEnd._place``):
    the laser frame's origin for a scan, the robot's for a cloud already in odom.

    :param scan_time_offset_s: added to LaserScan stamps (:func:`sensor_stamp`) before the pose
        lookup; the returned stamp is the corrected one. Clouds keep their stamps.
    """
    raw, odom_t, odom_pose, child = [], [], [], ''
    with open_bag(bag_dir) as bag:
        for name, _, msg in bag.deserialized([topic, odom_topic]):
            if name == odom_topic:
                odom_t.append(stamp_to_seconds(msg.header.stamp))
                odom_pose.append(odometry_pose(msg))
                child = child or msg.child_frame_id
            else:
                raw.append(msg)
        tree = static_transforms(bag)
        offsets = {frame: frame_in(tree, child, frame) or (0.0, 0.0, 0.0)
                   for frame in {msg.header.frame_id for msg in raw} - {'odom'}}
    times, poses = np.asarray(odom_t), np.asarray(odom_pose)
    frames = []
    for msg in raw:
        stamp = stamp_to_seconds(msg.header.stamp)
        if hasattr(msg, 'ranges'):          # a LaserScan
            stamp = sensor_stamp(stamp, scan_time_offset_s)
        robot = poses[int(np.argmin(np.abs(times - stamp)))]
        if msg.header.frame_id == 'odom':
            points = clean_points(cloud_to_xy(msg), MAX_CLOUD_POINTS)[0]
            sensor = robot
        else:
            sensor = compose(robot, offsets[msg.header.frame_id])
            points = transform_xy(scan_to_xy(msg), sensor)
        frames.append((stamp, np.asarray(points, dtype=float).reshape(-1, 2), robot,
                       np.asarray(sensor[:2], dtype=float)))
    return frames


def scan_offset_errors(bag_dir: str | Path, offsets_s: list[float],
                       scan_topic: str = '/scan', cloud_topic: str = '/projected_stable_scan'
                       ) -> dict[float, tuple[float, float]]:
    """
    Return, per scan time offset [s], the median and p90 [m] of how far the placed scans miss.

    How the Neato's offset was measured: its driver publishes every scan twice, as the
    LaserScan and as a cloud already in ``odom`` (the same beams in the same order, message by
    message), so scan i placed with the odometry pose at its stamp + offset should land point
    by point on cloud i. The error of a pair is the median point distance; pairs of unequal
    size (a dropped message) and with fewer than 10 points are left out.
    ``python -c "from ellipsoid_tools.tracking_sources import *; print(scan_offset_errors(
    '../shared/realdata/neato_person_follower', [0.0, -0.1, -0.2, -0.3]))"``
    """
    clouds = bag_frames(bag_dir, cloud_topic)
    errors = {}
    for offset in offsets_s:
        scans = bag_frames(bag_dir, scan_topic, scan_time_offset_s=offset)
        per_pair = [float(np.median(np.linalg.norm(scan[1] - cloud[1], axis=1)))
                    for scan, cloud in zip(scans, clouds)
                    if scan[1].shape == cloud[1].shape and len(cloud[1]) >= 10]
        errors[float(offset)] = (float(np.median(per_pair)), float(np.percentile(per_pair, 90)))
    return errors
