"""
Motion from a track's points (``TrackerConfig.motion_source='points'``, issue 16 item 2).

A laser's points on a wall are where its beams hit, so they slide along the wall as the robot
drives and the visible part of the wall slides too; the ellipse centre follows that slide. The
registration must read such a wall as static, and still follow a body that really moves or
turns. The closed-loop tests assert p90s of the static structure's speed (not means: a mean
hides the frames where a wall "moves" at 1 m/s).
"""
from __future__ import annotations

import math
from pathlib import Path

from ellipsoid_perception.config import PerceptionConfig, TrackerConfig
from ellipsoid_perception.geometry import Ellipse
from ellipsoid_perception.registration import best_motion, RigidMotion
from ellipsoid_perception.tracking import Tracker
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_tools.closed_loop import run_episode
import numpy as np
import pytest
from sim_world.config import SimConfig

LIDAR_CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'perception_lidar.yaml'
# The paper's (slow) planner profile: the vehicle drives for ~6 s past the static walls, so the
# p90 is taken over hundreds of static track-frames (the fast default reaches Map-4 in ~1.4 s).
PAPER_PLANNER = LIDAR_CONFIG.with_name('planner_paper.yaml')
GATE_M = 0.2
STATIC_P90_BOUND = 0.2      # [m/s] issue 16 target for sim lidar
WARMUP_FRAMES = 5


def _wall_hits(sensor_x: float, n_beams: int = 40, noise: float = 0.005, seed: int = 0
               ) -> np.ndarray:
    """Return the hits of beams from (sensor_x, 0) on the wall y = 2, x in [-3, 3]."""
    rng = np.random.default_rng(seed)
    angles = np.linspace(0.35, math.pi - 0.35, n_beams)
    x = sensor_x + 2.0 / np.tan(angles)
    keep = np.abs(x) <= 3.0
    points = np.column_stack((x[keep], np.full(np.count_nonzero(keep), 2.0)))
    return points + rng.normal(0.0, noise, points.shape)


def _disc(centre: tuple[float, float], n: int = 20, radius: float = 0.2) -> np.ndarray:
    """Return the front half of a disc's outline (what a laser below it sees) [m]."""
    angles = np.linspace(math.pi, 2.0 * math.pi, n)
    return np.column_stack((centre[0] + radius * np.cos(angles),
                            centre[1] + radius * np.sin(angles)))


def test_sliding_wall_registers_as_static():
    previous, current = _wall_hits(0.0), _wall_hits(0.06, seed=1)   # robot drove 6 cm
    motion = best_motion(previous, current, [RigidMotion(0.06, 0.0)], GATE_M, 8, 0.7)
    assert motion.ok and motion.inlier_share > 0.9
    assert math.hypot(motion.dx, motion.dy) < 0.01
    assert abs(motion.dtheta) < 0.01


def test_moving_disc_is_followed():
    previous, current = _disc((0.0, 1.0)), _disc((0.05, 1.03))
    motion = best_motion(previous, current, [], GATE_M, 8, 0.7, pivot=np.array([0.0, 1.0]))
    assert np.allclose(motion.apply(np.array([[0.0, 1.0]])), [[0.05, 1.03]], atol=0.01)
    assert abs(motion.dtheta) < 0.05     # a disc turning about its centre shows nothing


def test_turning_l_shape_gives_its_rotation():
    arm = np.linspace(0.0, 1.0, 25)
    shape = np.vstack((np.column_stack((arm, np.zeros_like(arm))),
                       np.column_stack((np.zeros_like(arm), arm))))
    angle = 0.08
    c, s = math.cos(angle), math.sin(angle)
    turned = shape @ np.array([[c, s], [-s, c]]) + np.array([0.02, -0.01])
    motion = best_motion(shape, turned, [], GATE_M, 20, 0.7)
    assert motion.dtheta == pytest.approx(angle, abs=0.01)
    assert np.allclose(motion.apply(shape), turned, atol=0.01)


def _wall_speeds(source: str) -> np.ndarray:
    """Return the speeds of a tracked sliding wall (robot at 1 m/s, 20 Hz) [m/s]."""
    tracker = Tracker(TrackerConfig(motion_source=source))
    speeds = []
    for frame in range(40):
        points = _wall_hits(0.05 * frame, seed=frame)
        lo, hi = points[:, 0].min(), points[:, 0].max()
        ellipse = Ellipse(0.5 * (lo + hi), 2.0, 0.05, 0.5 * (hi - lo) + 0.05, 0.0)
        tracks = tracker.update([ellipse], 0.05 * frame, [points])
        assert len(tracks) == 1
        if frame >= WARMUP_FRAMES:
            speeds.append(math.hypot(tracks[0].vx, tracks[0].vy))
    return np.array(speeds)


def test_tracker_reads_a_sliding_wall_as_static_only_from_points():
    assert np.percentile(_wall_speeds('points'), 90) < 0.05
    assert np.percentile(_wall_speeds('centre'), 90) > 0.3   # the centre slides with the view


def test_centre_mode_ignores_point_sets():
    """The default (map sensing, the paper) is unchanged: the point sets are not used."""
    ellipses = [Ellipse(0.0, 0.0, 0.2, 0.5, 0.3)]
    with_points = Tracker().update(ellipses, 0.0, [np.zeros((3, 2))])
    without = Tracker().update(ellipses, 0.0)
    assert with_points == without


@pytest.mark.parametrize('scenario', ['map-1', 'map-4'])
def test_lidar_static_structure_speed_p90(scenario):
    config = PerceptionConfig.from_yaml(LIDAR_CONFIG)
    result = run_episode(scenario, config, PlannerConfig.from_yaml(PAPER_PLANNER),
                         sim_config=SimConfig(sensing_mode='lidar'), deterministic=True,
                         max_frames=80)
    rows = result.velocity_errors
    rows = rows[rows[:, 3] >= WARMUP_FRAMES]
    static = (np.hypot(rows[:, 7], rows[:, 8]) == 0.0) & (rows[:, 9] == 0.0)
    speeds = np.hypot(rows[static, 10], rows[static, 11])
    assert speeds.size > 50
    assert np.percentile(speeds, 90) <= STATIC_P90_BOUND, np.percentile(speeds, 90)
    assert np.mean(speeds > 0.3) <= 0.05


def test_the_free_direction_of_a_straight_wall_is_reported_unobserved():
    previous, current = _wall_hits(0.0), _wall_hits(0.3, seed=1)
    motion = best_motion(previous, current, [], GATE_M, 8, 0.7)
    xx, xy, yy = motion.unobserved
    assert xx == pytest.approx(1.0, abs=0.05)      # along the wall (x): free
    assert abs(xy) < 0.05 and abs(yy) < 0.05       # across it (y): observed
    corner = np.vstack((current, np.column_stack((np.full(20, 3.0), np.linspace(0, 2, 20)))))
    assert max(best_motion(corner, corner, [], GATE_M, 8, 0.7).unobserved) < 0.05
