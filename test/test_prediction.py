"""
The predicted-obstacle cloud (Nav2 costmap input): the sampling, its coverage, the node's topic.

* Sampling: every point of every predicted ellipse is within ``spacing`` of a cloud point, no
  cloud point lies outside the predicted ellipses, and the times run ``0, dt, ..., horizon``.
* Coverage of the truth (issue 14 target): for the moving obstacles of Map-3 and Map-4 in map
  sensing, tracked in-process for a few frames, the cloud covers >= 99 % of each true polygon's
  area at every predicted time ``t + k dt`` (the sim's ground-truth polygons at that time).
  Covered = within ``spacing`` of a cloud point, measured on a 1 cm grid inside the polygon.
* ``perception_node`` publishes it in the fixed frame as x, y, z float32 once a subscriber is
  there.
"""
from __future__ import annotations

import math
import threading
import time

from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
from ellipsoid_nav.perception_node import PerceptionNode
from ellipsoid_nav.sensor_conversions import cloud_to_xy, xy_to_cloud
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.pipeline import EllipsoidPerception
from ellipsoid_perception.prediction import (boundary_points, predicted_ellipses,
                                             predicted_points, PredictionConfig, unique_rows)
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from scipy.spatial import cKDTree
from sensor_msgs.msg import PointCloud2, PointField
from sim_world.geometry import points_in_polygon
from sim_world.scenario import load_scenario
from sim_world.world import SimWorld

WARM_UP_FRAMES = 8          # frames of tracking before the prediction is judged
JUDGED_FRAMES = 4           # frames judged after the warm-up
MIN_COVERAGE = 0.99


def _track(**kw) -> Track:
    base = {'id': 1, 'stamp': 10.0, 'cx': 1.0, 'cy': -0.5, 'r1': 0.3, 'r2': 0.9, 'theta': 0.4,
            'vx': 1.5, 'vy': -0.4, 'omega': 0.8}
    return Track(**{**base, **kw})


def _grid_inside(level_fn, lo, hi, pitch=0.01) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], pitch), np.arange(lo[1], hi[1], pitch))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    return grid[level_fn(grid)]


def test_times_run_from_zero_to_the_horizon():
    times = PredictionConfig(prediction_horizon_s=1.0, prediction_dt_s=0.1).times()
    assert len(times) == 11
    assert times[0] == 0.0 and times[-1] == pytest.approx(1.0)
    assert PredictionConfig(prediction_horizon_s=0.0).times().tolist() == [0.0]


def test_poses_follow_the_tracks_motion():
    track = _track()
    shapes = predicted_ellipses([track], 10.0, [0.0, 0.5])
    assert [s[0] for s in shapes] == [0.0, 0.5]
    cx, cy, r1, r2, theta = shapes[1][2]
    assert (cx, cy, theta) == pytest.approx((1.0 + 0.75, -0.5 - 0.2, 0.4 + 0.4))
    assert (r1, r2) == (0.3, 0.9)


@pytest.mark.parametrize('spacing', [0.05, 0.1])
def test_every_point_of_every_predicted_ellipse_is_within_spacing(spacing):
    config = PredictionConfig(prediction_spacing_m=spacing, prediction_horizon_s=0.6,
                              prediction_dt_s=0.2)
    track = _track()
    cloud = predicted_points([track], track.stamp, config)
    tree = cKDTree(cloud)
    for _, _, (cx, cy, r1, r2, theta) in predicted_ellipses([track], track.stamp,
                                                            config.times()):
        inside = _grid_inside(
            lambda p: ellipse_level(p[:, 0], p[:, 1], cx, cy, r1, r2, theta) <= 1.0,
            (cx - r2, cy - r2), (cx + r2, cy + r2), pitch=spacing / 7)
        distance, _ = tree.query(inside)
        assert distance.max() <= spacing
    # ... and no point lies outside every predicted ellipse (nothing marked for nothing).
    levels = np.min([ellipse_level(cloud[:, 0], cloud[:, 1], *shape)
                     for _, _, shape in predicted_ellipses([track], track.stamp,
                                                           config.times())], axis=0)
    assert levels.max() <= 1.0 + 1e-9


def test_boundary_samples_are_close_enough_and_on_the_ellipse():
    edge = boundary_points(0.0, 0.0, 0.2, 3.0, 1.0, 0.025)
    gaps = np.hypot(*np.diff(np.vstack([edge, edge[:1]]), axis=0).T)
    assert gaps.max() <= 0.025 + 1e-12
    assert np.allclose(ellipse_level(edge[:, 0], edge[:, 1], 0.0, 0.0, 0.2, 3.0, 1.0), 1.0)


def test_lattice_points_are_stored_once():
    rows = np.array([[3, -2], [3, -2], [-1, 5], [3, -2], [0, 0]])
    assert sorted(map(tuple, unique_rows(rows))) == [(-1, 5), (0, 0), (3, -2)]
    config = PredictionConfig()
    static = _track(vx=0.0, vy=0.0, omega=0.0)
    one_time = predicted_points([static], static.stamp, PredictionConfig(
        prediction_horizon_s=0.0))
    many = predicted_points([static], static.stamp, config)
    n_edge = len(boundary_points(1.0, -0.5, 0.3, 0.9, 0.4, config.prediction_spacing_m / 2))
    assert len(many) == len(one_time) + (len(config.times()) - 1) * n_edge


def test_unusable_tracks_are_skipped_and_the_cap_drops_far_times():
    bad = [_track(id=2, vx=math.nan), _track(id=3, r1=0.0), _track(id=4, cx=math.inf)]
    assert predicted_points(bad, 10.0, PredictionConfig()).shape == (0, 2)
    full = predicted_points([_track()], 10.0, PredictionConfig())
    capped = predicted_points([_track()], 10.0, PredictionConfig(prediction_max_points=1500))
    assert 0 < len(capped) <= 1500 < len(full)


@pytest.mark.parametrize('field, value', [('prediction_horizon_s', -1.0),
                                          ('prediction_dt_s', 0.0),
                                          ('prediction_spacing_m', math.nan),
                                          ('predicted_cloud_topic', '')])
def test_config_refuses_bad_values(field, value):
    with pytest.raises(ValueError):
        PredictionConfig(**{field: value}).validate()


def _polygon_grid(polygon: np.ndarray, pitch: float = 0.01) -> np.ndarray:
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], pitch) + pitch / 2,
                         np.arange(lo[1], hi[1], pitch) + pitch / 2)
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    return grid[points_in_polygon(grid, polygon)]


def _coverages(scenario: str) -> list[tuple[int, float, int, float]]:
    """Return ``(frame, dt, obstacle id, coverage)`` of the moving obstacles, judged frames."""
    world = SimWorld(load_scenario(scenario))
    moving = {obs.obstacle_id for obs in world.obstacles
              if (obs.vx, obs.vy, obs.omega) != (0.0, 0.0, 0.0)}
    assert moving, f'{scenario} has no moving obstacle'
    perception = EllipsoidPerception(PerceptionConfig())
    config = PredictionConfig()
    spacing = config.prediction_spacing_m
    observation = world.observe()
    rows = []
    for frame in range(WARM_UP_FRAMES + JUDGED_FRAMES):
        tracks = perception.update(observation.points, observation.t)
        if frame >= WARM_UP_FRAMES:
            tree = cKDTree(predicted_points(tracks, observation.t, config))
            for dt in config.times():
                for obstacle_id, polygon in world.polygons(observation.t + dt):
                    if obstacle_id in moving:
                        distance, _ = tree.query(_polygon_grid(polygon),
                                                 distance_upper_bound=2 * spacing)
                        rows.append((frame, float(dt), obstacle_id,
                                     float(np.mean(distance <= spacing))))
        observation = world.step(np.zeros(2))
    return rows


@pytest.mark.parametrize('scenario', ['map-3', 'map-4'])
def test_predicted_cloud_covers_the_moving_obstacles(scenario):
    rows = _coverages(scenario)
    assert len(rows) >= JUDGED_FRAMES * len(PredictionConfig().times())
    worst = min(rows, key=lambda row: row[3])
    assert worst[3] >= MIN_COVERAGE, (
        f'{scenario}: frame {worst[0]}, t + {worst[1]:.1f} s, obstacle {worst[2]}: '
        f'{100 * worst[3]:.2f} % covered')


def _two_bars() -> np.ndarray:
    rng = np.random.default_rng(7)
    return np.vstack([np.column_stack((cx + rng.uniform(-0.2, 0.2, 150),
                                       rng.uniform(-1.5, 1.5, 150))) for cx in (-3.0, 3.0)])


def test_perception_node_publishes_the_predicted_cloud_in_the_fixed_frame():
    context = Context()
    rclpy.init(context=context)
    node = PerceptionNode(context=context)
    tester = rclpy.create_node('prediction_tester', context=context)
    received: list[PointCloud2] = []
    tester.create_subscription(PointCloud2, '/ellipses/predicted_points', received.append, 5)
    source = tester.create_publisher(PointCloud2, '/obstacles/points', 5)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(tester)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        bars = _two_bars()
        deadline, stamp = time.monotonic() + 10.0, 100.0
        while not received and time.monotonic() < deadline:
            stamp += 0.05
            source.publish(xy_to_cloud(bars, 'odom', stamp))
            time.sleep(0.1)
        assert received, 'no predicted cloud within 10 s'
        msg = received[-1]
        assert msg.header.frame_id == 'odom'
        assert [(f.name, f.datatype) for f in msg.fields] == [
            ('x', PointField.FLOAT32), ('y', PointField.FLOAT32), ('z', PointField.FLOAT32)]
        points = cloud_to_xy(msg)
        distance, _ = cKDTree(points).query(bars)
        assert distance.max() <= PredictionConfig().prediction_spacing_m
        # Its parameters are the node's, checked by their rules and applied when accepted.
        refused = node.set_parameters([Parameter('prediction_spacing_m', value=math.nan)])
        assert not refused[0].successful and 'prediction_spacing_m' in refused[0].reason
        assert node.set_parameters([Parameter('prediction_horizon_s', value=0.5)])[0].successful
        assert node.predicted.config.prediction_horizon_s == 0.5
    finally:
        executor.shutdown(timeout_sec=5.0)
        spinner.join(timeout=5.0)
        node.destroy_node()
        tester.destroy_node()
        rclpy.shutdown(context=context)
