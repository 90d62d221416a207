"""Static/dynamic evidence from the beams: the occupancy grid and the static track decision."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from ellipsoid_perception.config import EvidenceConfig, PerceptionConfig
from ellipsoid_perception.frontend import PerceptionFrontEnd
from ellipsoid_perception.occupancy import OccupancyGrid
from ellipsoid_perception.pipeline import EllipsoidPerception
import numpy as np
import pytest

LIDAR_YAML = Path(__file__).resolve().parents[1] / 'config' / 'perception_lidar.yaml'
RATE_HZ = 10.0
BEAMS = 360
WALL = ((-6.0, 2.0), (6.0, 2.0))      # a wall along y = 2 m [m]
PERSON_RADIUS_M = 0.2


def cast(origin: np.ndarray, walls: list, circles: list, rng: np.random.Generator,
         max_range_m: float = 10.0, noise_m: float = 0.01) -> np.ndarray:
    """Return the hits [m] of BEAMS beams from ``origin`` on segments and circles (x, y, r)."""
    angles = np.arange(BEAMS) * 2.0 * np.pi / BEAMS
    u = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    best = np.full(BEAMS, np.inf)
    for a, b in walls:
        a, b = np.asarray(a) - origin, np.asarray(b) - origin
        d = b - a
        denom = u[:, 0] * d[1] - u[:, 1] * d[0]
        with np.errstate(divide='ignore', invalid='ignore'):
            t = (a[0] * d[1] - a[1] * d[0]) / denom
            s = (a[0] * u[:, 1] - a[1] * u[:, 0]) / denom
        ok = (t > 0) & (s >= 0) & (s <= 1)
        best = np.where(ok & (t < best), t, best)
    for cx, cy, r in circles:
        c = np.array([cx, cy]) - origin
        along = u @ c
        disc = along ** 2 - (c @ c - r * r)
        with np.errstate(invalid='ignore'):
            t = along - np.sqrt(disc)
        ok = (disc >= 0) & (t > 0)
        best = np.where(ok & (t < best), t, best)
    keep = best < max_range_m
    ranges = best[keep] + rng.normal(0.0, noise_m, np.count_nonzero(keep))
    return origin + u[keep] * ranges[:, None]


def lidar_perception() -> EllipsoidPerception:
    """Return the shipped laser configuration with the beams' evidence enabled."""
    config = PerceptionConfig.from_yaml(LIDAR_YAML)
    config.evidence.enabled = True
    return EllipsoidPerception(config)


def nearest(tracks: list, xy: tuple[float, float]):
    """Return the track whose centre is nearest ``xy`` (None when there is none)."""
    if not tracks:
        return None
    return min(tracks, key=lambda t: np.hypot(t.cx - xy[0], t.cy - xy[1]))


# ------------------------------------------------------------------------------ the grid

def test_a_beam_carves_free_cells_and_marks_its_hit():
    config = EvidenceConfig(enabled=True)
    grid = OccupancyGrid(config)
    for k in range(5):
        grid.observe((0.0, 0.0), np.array([[3.0, 0.05]]), 0.1 * k)

    def log_odds(x: float, y: float) -> float:
        cell = np.floor(np.array([x, y]) / config.cell_m).astype(int) - grid.corner
        return float(grid.log_odds[cell[0] * grid.size + cell[1]])

    free = [log_odds(x, 0.05) for x in np.arange(0.05, 3.0 - config.carve_margin_m, 0.1)]
    assert max(free) == pytest.approx(-5 * config.free_log_odds)
    assert log_odds(3.0, 0.05) == pytest.approx(config.log_odds_max)   # 5 hits, clamped
    assert log_odds(3.5, 0.05) == 0.0                                  # behind the hit
    assert log_odds(1.0, 1.0) == 0.0                                   # beside the beam


def test_a_point_where_beams_passed_is_moving_and_a_long_hit_cell_static():
    config = EvidenceConfig(enabled=True)
    grid = OccupancyGrid(config)
    wall = np.array([[4.0, y] for y in np.arange(-1.0, 1.0, 0.05)])
    n_frames = int(config.static_after_s * RATE_HZ) + 2
    for k in range(n_frames):
        grid.observe((0.0, 0.0), wall, k / RATE_HZ)
    evidence = grid.classify(np.array([[4.0, 0.0], [2.0, 0.0], [0.0, 3.0]]),
                             n_frames / RATE_HZ)
    assert evidence.static.tolist() == [True, False, False]
    assert evidence.moving.tolist() == [False, True, False]   # (0, 3): never seen


def test_an_empty_frame_gives_no_evidence_and_changes_nothing():
    grid = OccupancyGrid(EvidenceConfig(enabled=True))
    grid.observe((0.0, 0.0), np.array([[2.0, 0.0]]), 0.0)
    before = grid.log_odds.copy()
    evidence = grid.observe((0.0, 0.0), np.empty((0, 2)), 0.1)
    assert evidence.static.shape == evidence.moving.shape == (0,)
    assert np.array_equal(grid.log_odds, before)
    perception = lidar_perception()
    assert perception.update(np.empty((0, 2)), 0.0, sensor_origin=(0.0, 0.0)) == []
    points = np.array([[2.0, 0.0], [2.0, 0.1], [2.1, 0.2]])
    assert perception.update(points, 0.1, sensor_origin=(np.nan, 0.0))[0].static == 0


def test_the_grid_scrolls_with_the_sensor_and_keeps_its_cells():
    config = EvidenceConfig(enabled=True, extent_m=12.0)
    grid = OccupancyGrid(config)
    rng = np.random.default_rng(0)
    walls = [((-5.0, 2.0), (60.0, 2.0))]
    stamps = np.arange(0.0, 30.0, 1.0 / RATE_HZ)
    for stamp in stamps:          # 1 m/s along the wall: 30 m, 2.5 grid extents
        points = cast(np.array([stamp, 0.0]), walls, [], rng, max_range_m=5.0)
        evidence = grid.observe((stamp, 0.0), points, float(stamp))
    near = np.abs(points[:, 0] - stamps[-1]) < 1.5     # in view for > static_after_s
    assert np.mean(evidence.static[near]) > 0.9
    assert not np.any(evidence.moving)


# ------------------------------------------------------------------------------ tracks

def test_without_a_sensor_origin_the_output_is_todays():
    rng = np.random.default_rng(1)
    config = PerceptionConfig.from_yaml(LIDAR_YAML)
    plain = EllipsoidPerception(config)
    with_grid = lidar_perception()
    for k in range(8):
        points = cast(np.array([0.1 * k, 0.0]), [WALL], [(1.0, -1.5, PERSON_RADIUS_M)], rng)
        assert with_grid.update(points, k / RATE_HZ) == plain.update(points, k / RATE_HZ)


def test_a_wall_seen_from_a_moving_sensor_is_static_with_zero_velocity():
    rng = np.random.default_rng(2)
    perception = lidar_perception()
    flags, speeds = [], []
    for k in range(60):           # 6 s at 0.5 m/s along the wall
        origin = np.array([-1.5 + 0.05 * k, 0.0])
        stamp = k / RATE_HZ
        tracks = perception.update(cast(origin, [WALL], [], rng, max_range_m=5.0), stamp,
                                   sensor_origin=origin)
        if stamp > perception.config.evidence.static_after_s + 0.5:
            wall = nearest(tracks, (origin[0], 2.0))
            flags.append(wall.static)
            speeds.append(np.hypot(wall.vx, wall.vy))
    assert min(flags) == 1
    assert max(speeds) == 0.0


def test_an_object_moving_into_free_space_is_never_static():
    rng = np.random.default_rng(3)
    perception = lidar_perception()
    origin = np.array([0.0, 0.0])
    moving_points = []
    for k in range(70):           # a person crosses space the beams saw free, 0.5 m/s
        person = (-3.0 + 0.05 * k, 1.0, PERSON_RADIUS_M)
        stamp = k / RATE_HZ
        tracks = perception.update(cast(origin, [WALL], [person], rng), stamp,
                                   sensor_origin=origin)
        assert nearest(tracks, person[:2]).static == 0
        moving_points.append(perception.last_stats.n_moving_points)
    # Its points lie where beams passed before: moving evidence (the wall has none).
    assert np.median(moving_points[10:]) >= 4


def plus_arms(centre: tuple[float, float], angle: float, half_length: float = 1.2) -> list:
    """Return the two bars of a plus turned by ``angle`` [rad] about ``centre``, as segments."""
    c = np.asarray(centre)
    bars = []
    for phi in (angle, angle + np.pi / 2):
        d = half_length * np.array([np.cos(phi), np.sin(phi)])
        bars.append((tuple(c - d), tuple(c + d)))
    return bars


@pytest.mark.parametrize('hit_share, ever_static', [(0.3, False), (0.0, True)])
def test_a_plus_spinning_in_place_is_not_static(hit_share: float, ever_static: bool):
    rng = np.random.default_rng(6)
    perception = lidar_perception()
    perception.config.evidence.streak_hit_share = hit_share
    origin = np.array([0.0, -3.0])
    rate_hz = 5.0                 # Map-5's pluses: a quarter turn per second
    flags = []
    for k in range(40):
        stamp = k / rate_hz
        walls = [WALL, *plus_arms((0.0, 0.0), np.pi / 2 * stamp)]
        tracks = perception.update(cast(origin, walls, [], rng), stamp, sensor_origin=origin)
        flags.append(nearest(tracks, (0.0, 0.0)).static)
    # Its arms re-hit the same cells every second, so they stay "occupied"; only the share of
    # frames they are hit in tells them from a wall.
    assert any(flags) == ever_static


def walk_with_a_stop(stop_s: float, evidence: bool, seed: int) -> list[tuple[float, object]]:
    """Return ``(true vx, person track)`` per frame: 1 m/s for 2 s, a stop, 1 m/s for 2 s."""
    perception = (lidar_perception() if evidence
                  else EllipsoidPerception(PerceptionConfig.from_yaml(LIDAR_YAML)))
    rng = np.random.default_rng(seed)
    origin = np.array([0.0, -1.0])
    x, out = -3.0, []
    for stamp in np.arange(0.0, WALK_S + stop_s + WALK_S, 1.0 / RATE_HZ):
        vx = 0.0 if WALK_S <= stamp < WALK_S + stop_s else 1.0
        tracks = perception.update(cast(origin, [WALL], [(x, 0.8, PERSON_RADIUS_M)], rng),
                                   float(stamp), sensor_origin=origin)
        out.append((vx, nearest(tracks, (x, 0.8))))
        x += vx / RATE_HZ
    return out


WALK_S = 2.0


def test_a_person_who_stops_for_a_second_is_never_static():
    with_grid = walk_with_a_stop(1.0, True, seed=4)
    without = walk_with_a_stop(1.0, False, seed=4)
    assert all(track.static == 0 for _, track in with_grid)
    assert [t.vx for _, t in with_grid] == pytest.approx([t.vx for _, t in without], abs=1e-9)


def test_a_person_static_for_long_is_released_and_gets_its_velocity_back():
    stop_s = 5.0
    with_grid = walk_with_a_stop(stop_s, True, seed=5)
    without = walk_with_a_stop(stop_s, False, seed=5)
    resume = int(round((WALK_S + stop_s) * RATE_HZ))
    assert sum(track.static for _, track in with_grid[resume - 20:resume]) >= 15
    assert all(track.static == 0 for _, track in with_grid[resume + 2:])
    # From the third frame of walking on, never slower to see the motion than without the
    # grid (its release gives the filter back a wide velocity covariance).
    for (vx, held), (_, free) in zip(with_grid[resume + 2:], without[resume + 2:]):
        assert abs(held.vx - vx) <= abs(free.vx - vx) + 0.05


def test_the_front_end_gives_the_core_the_sensor_origin():
    seen = []

    class Core:
        wants_sensor_origin = True

        def update(self, points, stamp, sensor_origin=None):
            seen.append(sensor_origin)
            return []

        def reset(self):
            pass

    front = PerceptionFrontEnd(Core(), sensor_offsets={'laser': (0.1, 0.0, 0.0)})
    front.add_pose(0.0, 'odom', (1.0, 2.0, np.pi / 2))
    front.process(0.0, 'laser', np.array([[1.0, 0.0]]))
    front.process(0.1, 'odom', np.array([[1.0, 0.0]]))       # a projected cloud: the robot
    front.process(0.2, 'odom', np.array([[1.0, 0.0]]), sensor_origin=(5.0, 6.0))
    assert seen[0] == pytest.approx((1.0, 2.1))
    assert seen[1] == pytest.approx((1.0, 2.0))
    assert seen[2] == (5.0, 6.0)


def test_the_evidence_config_is_validated():
    config = PerceptionConfig()
    config.evidence = dataclasses.replace(config.evidence, static_share=1.5)
    with pytest.raises(ValueError, match='static_share'):
        config.validate()
