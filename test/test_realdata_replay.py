"""
Real data: ``ellipsoid-nav replay`` of a Humble sqlite3 bag from a Neato person follower.

``../shared/realdata/neato_person_follower`` holds 138 ``/projected_stable_scan`` clouds (already
in ``odom``) and 138 ``/scan`` LaserScans (in ``base_laser_link``, mounted backwards: the bag's
``/tf_static`` gives its pose on the robot) with ``/odom``. Both paths must replay every frame
with every point inside an ellipse (the paper's problem requires coverage 1.0).

Static walls: the tracks seen in at least 25 frames that stay farther than 1.5 m from the robot
(the followed person stays within about 1 m). Their visible part changes with the viewpoint, so
single-frame speeds are noisy; what must hold is that they do not drift: the mean of the
velocity estimates over the track's life (after 3 frames of filter warm-up) is below 0.15 m/s,
and the median speed below 0.6 m/s (measured: |mean v| 0.01-0.09 m/s, median 0.05-0.51 m/s).
Issue 16 asks more of a real laser: over every track aged >= 5 frames farther than 1.5 m from
the robot, the speed p90 <= 0.3 m/s and <= 0.2 such objects per frame above 0.3 m/s, on both
paths with the same file (``tracker.motion_source: points`` is what makes this hold).
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.nav_conversions import stamp_to_seconds
from ellipsoid_tools.replay import replay_bag, ReplayOptions
import numpy as np
import pytest

BAG = Path(__file__).resolve().parent.parent.parent / 'shared' / 'realdata' / \
    'neato_person_follower'
N_FRAMES = 138
WALL_MIN_FRAMES = 25
LIDAR_CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'perception_lidar.yaml'
WALL_MIN_DISTANCE_M = 1.5
WALL_MEDIAN_SPEED_BOUND = 0.15  # [m/s] (measured <= 0.11)
WARMUP = 3                   # frames of a new track before its velocity counts
STATIC_P90_BOUND = 0.3       # [m/s] issue 16: static structure speed p90 (measured 0.11 / 0.16)
MOVING_SPEED = 0.3           # [m/s] a static object above this is reported "moving"
MOVING_PER_FRAME_BOUND = 0.2  # issue 16: "moving" static objects per frame (measured 0.03 / 0.04)

pytestmark = pytest.mark.skipif(not BAG.is_dir(), reason=f'{BAG} not present')


def _robot_positions() -> np.ndarray:
    rows = []
    with open_bag(BAG) as bag:
        for _, _, msg in bag.deserialized(['/odom']):
            rows.append((stamp_to_seconds(msg.header.stamp), msg.pose.pose.position.x,
                         msg.pose.pose.position.y))
    return np.array(rows)


@pytest.fixture(scope='module', params=['clouds', 'scans'])
def replayed(request):
    # A real laser: the lidar parameter file (README, config/perception_lidar.yaml).
    options = ReplayOptions(bag=str(BAG), cloud_topic='/projected_stable_scan',
                            config=str(LIDAR_CONFIG))
    if request.param == 'scans':
        options.scan_topic = '/scan'
    return request.param, replay_bag(options)


def _wall_tracks(result) -> dict[int, np.ndarray]:
    robot = _robot_positions()
    rows = defaultdict(list)
    for frame in result.frames:
        for t in frame.tracks:
            pose = robot[np.argmin(np.abs(robot[:, 0] - t.stamp)), 1:]
            rows[t.id].append((t.vx, t.vy, float(np.hypot(*(pose - (t.cx, t.cy))))))
    walls = {}
    for track_id, values in rows.items():
        a = np.array(values)
        if len(a) >= WALL_MIN_FRAMES and np.median(a[:, 2]) > WALL_MIN_DISTANCE_M:
            walls[track_id] = a[WARMUP:, :2]
    return walls


def test_every_frame_is_replayed(replayed):
    kind, result = replayed
    assert len(result.frames) == N_FRAMES, (kind, result.skipped)
    expected_frame = 'odom' if kind == 'clouds' else 'base_laser_link'
    assert result.source_frame == expected_frame


def test_every_frame_is_covered(replayed):
    kind, result = replayed
    coverage = [f.coverage for f in result.frames]
    assert min(coverage) == 1.0, f'{kind}: frames not fully covered: ' \
        f'{[i for i, c in enumerate(coverage) if c < 1.0]}'
    assert all(f.tracks for f in result.frames if f.n_points)


def test_scans_land_on_the_clouds():
    """The scan path (odometry + tf_static offset) puts points where the projected clouds are."""
    from scipy.spatial import cKDTree
    clouds = replay_bag(ReplayOptions(bag=str(BAG), cloud_topic='/projected_stable_scan',
                                      max_frames=40))
    scans = replay_bag(ReplayOptions(bag=str(BAG), scan_topic='/scan', max_frames=40))
    gaps = [np.median(cKDTree(s.points).query(c.points)[0])
            for c, s in zip(clouds.frames, scans.frames) if len(c.points) and len(s.points)]
    assert np.median(gaps) < 0.15, gaps


def test_static_walls_report_near_zero_speed(replayed):
    """
    Every long-seen wall's speed p90 is within the issue's static bound, its median near 0.

    Per wall, on the tail: a mean velocity let a wall read 1 m/s in one frame of ten pass, and
    failed on one 1.8 m/s frame of 22 that the p90 shows for what it is.
    """
    kind, result = replayed
    walls = _wall_tracks(result)
    assert len(walls) >= 2, f'{kind}: expected the two long-seen walls, got {sorted(walls)}'
    for track_id, velocity in walls.items():
        speeds = np.hypot(velocity[:, 0], velocity[:, 1])
        p90, median_speed = float(np.percentile(speeds, 90)), float(np.median(speeds))
        assert p90 < STATIC_P90_BOUND, f'{kind} track {track_id}: speed p90 {p90:.3f}'
        assert median_speed < WALL_MEDIAN_SPEED_BOUND, \
            f'{kind} track {track_id}: median speed {median_speed:.3f}'


def _far_speeds(result) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the speeds [m/s] of tracks aged >= 5 frames more than 1.5 m from the robot.

    And, per frame, how many of them report more than 0.3 m/s. The followed person stays
    within about 1 m of the robot, so everything farther is static structure.
    """
    robot = _robot_positions()
    speeds, moving = [], []
    for frame in result.frames:
        pose = robot[np.argmin(np.abs(robot[:, 0] - frame.stamp)), 1:]
        far = [float(np.hypot(t.vx, t.vy)) for t in frame.tracks
               if t.age >= 5 and np.hypot(*(pose - (t.cx, t.cy))) > WALL_MIN_DISTANCE_M]
        speeds.extend(far)
        moving.append(sum(s > MOVING_SPEED for s in far))
    return np.array(speeds), np.array(moving)


def test_static_structure_speed_p90(replayed):
    """Issue 16 targets on the real bag, one config for both paths: p90s, not means."""
    kind, result = replayed
    speeds, moving = _far_speeds(result)
    assert speeds.size > 200, kind
    p90 = float(np.percentile(speeds, 90))
    assert p90 <= STATIC_P90_BOUND, f'{kind}: static structure speed p90 {p90:.3f} m/s'
    per_frame = float(np.mean(moving))
    assert per_frame <= MOVING_PER_FRAME_BOUND, f'{kind}: {per_frame:.3f} "moving" per frame'
