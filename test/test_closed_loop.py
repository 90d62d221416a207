"""The in-process closed loop: ground-truth matching, velocity errors, and a short episode."""
import math

from ellipsoid_common.track import Track
from ellipsoid_tools.closed_loop import (
    assign_points_to_polygons, coverage_and_area, FINAL_STATUSES, GroundTruthFrame, match_track,
    polygon_area, rigid_velocity_at, run_episode, TRAJECTORY_COLUMNS, VELOCITY_ERROR_COLUMNS,
    velocity_error_rows)
import numpy as np
import pytest

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
FAR_SQUARE = SQUARE + np.array([5.0, 0.0])


def test_rigid_velocity_at_adds_the_rotation_term():
    # Obstacle at (1, 2) moving (0.5, 0) and turning 2 rad/s; a point 1 m to its +x moves +y.
    state = np.array([7, 1.0, 2.0, 0.0, 0.5, 0.0, 2.0])
    np.testing.assert_allclose(rigid_velocity_at(np.array([2.0, 2.0]), state), [0.5, 2.0])
    np.testing.assert_allclose(rigid_velocity_at(np.array([1.0, 3.0]), state), [-1.5, 0.0])


def test_points_go_to_the_polygon_they_lie_in_or_nearest():
    points = np.array([[0.5, 0.5], [5.5, 0.5], [3.2, 0.5], [2.0, 0.5]])
    np.testing.assert_array_equal(assign_points_to_polygons(points, [SQUARE, FAR_SQUARE]),
                                  [0, 1, 1, 0])
    assert polygon_area(SQUARE) == pytest.approx(1.0)


def _truth() -> tuple[np.ndarray, GroundTruthFrame]:
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.uniform(0, 1, (50, 2)), rng.uniform(0, 1, (50, 2)) + [5, 0]])
    states = np.array([[1, 0.5, 0.5, 0.0, 1.0, 0.0, 0.0],
                       [2, 5.5, 0.5, 0.0, 0.0, 0.0, 1.0]])
    owner = np.repeat([0, 1], 50)
    return points, GroundTruthFrame([SQUARE, FAR_SQUARE], np.array([0, 1]), states, owner, 2.0)


def test_a_track_matches_the_obstacle_whose_points_it_contains():
    points, truth = _truth()
    over_second = Track(id=3, stamp=0.0, cx=5.5, cy=0.5, r1=0.8, r2=0.8, theta=0.0)
    assert match_track(over_second, points, truth) == 1
    # Contains no point: goes to the nearest polygon.
    empty = Track(id=4, stamp=0.0, cx=1.6, cy=0.5, r1=0.1, r2=0.1, theta=0.0)
    assert match_track(empty, points, truth) == 0


def test_velocity_error_compares_with_the_rigid_velocity_at_the_ellipse_centre():
    points, truth = _truth()
    # One arm of the rotating obstacle 2: centre 0.3 m above its reference point.
    arm = Track(id=5, stamp=0.0, cx=5.5, cy=0.8, r1=0.2, r2=0.5, theta=0.0, vx=-0.3, vy=0.0,
                omega=0.9)
    rows = velocity_error_rows(4, 0.2, [arm], points, truth)
    assert len(rows) == 1
    row = dict(zip(VELOCITY_ERROR_COLUMNS, rows[0]))
    assert row['obstacle_id'] == 2 and row['frame'] == 4
    assert row['true_vx'] == pytest.approx(-0.3) and row['true_vy'] == pytest.approx(0.0)
    assert row['err_v'] == pytest.approx(0.0, abs=1e-12)
    assert row['err_omega'] == pytest.approx(0.1)


def test_coverage_and_area_ratio():
    points = np.array([[0.0, 0.0], [0.5, 0.0], [3.0, 0.0]])
    track = Track(id=1, stamp=0.0, cx=0.0, cy=0.0, r1=1.0, r2=1.0, theta=0.0)
    coverage, ratio = coverage_and_area([track], points, true_area=math.pi / 2)
    assert coverage == pytest.approx(2 / 3)
    assert ratio == pytest.approx(2.0)


def _simple_scenario():
    from sim_world.scenario import ObstacleSpec, Scenario
    box = ObstacleSpec(id=1, kind='box', params={'length': 0.6, 'width': 1.6}, x=1.5, y=0.0,
                       n_points=120)
    # Moves away from the way to the goal: tracked, never in the way.
    mover = ObstacleSpec(id=2, kind='box', params={'length': 0.4, 'width': 0.4}, x=1.5, y=2.2,
                         vx=0.3, vy=0.5, n_points=60)
    return Scenario(name='two-boxes', obstacles=[box, mover], start=(0.0, 0.0),
                    goal=(3.0, 0.0), time_limit_s=8.0, goal_tolerance_m=0.3,
                    vehicle_radius_m=0.2, expected_ellipses=2, optimal_clusters=2)


@pytest.fixture(scope='module')
def episode():
    # deterministic: IPOPT capped by iterations, not CPU time, so any machine runs this episode.
    return run_episode(_simple_scenario(), record_every=5, deterministic=True)


def test_a_short_episode_reaches_the_goal_around_a_box(episode):
    assert episode.status == 'reached', episode.summary()
    assert 0.0 < episode.time_to_goal_s < 8.0
    assert episode.min_clearance_m > 0.0
    end = episode.trajectory[-1]
    assert math.hypot(end[1] - 3.0, end[2]) <= 0.3 + 1e-9


def test_episode_results_are_well_formed(episode):
    n = episode.n_frames
    assert episode.status in FINAL_STATUSES
    assert episode.trajectory.shape == (n + 1, len(TRAJECTORY_COLUMNS))
    assert np.all(np.diff(episode.trajectory[:, 0]) > 0)
    for per_frame in (episode.perception_ms, episode.n_points, episode.n_ellipses,
                      episode.coverage, episode.area_ratio, episode.mpc_ms, episode.mpc_ok):
        assert len(per_frame) == n
    assert np.all(episode.perception_ms > 0) and np.all(episode.mpc_ms > 0)
    assert 'total' in episode.perception_stages
    assert all(len(v) == n for v in episode.perception_stages.values())
    assert np.all(episode.n_points == 180)
    assert np.all(episode.coverage == 1.0)
    assert np.all(episode.area_ratio >= 0.9)
    # The moving box is tracked: after a few frames its estimated velocity is close to truth.
    errors = episode.velocity_errors
    assert errors.shape[1] == len(VELOCITY_ERROR_COLUMNS) and len(errors) >= n
    late = errors[errors[:, 0] >= 5]
    assert np.nanmax(late[:, 5]) < 0.3
    assert [s.frame for s in episode.snapshots][:3] == [0, 5, 10]
    summary = episode.summary()
    assert summary['status'] == 'reached' and summary['n_frames'] == n


def test_a_vehicle_near_its_goal_settles_instead_of_circling():
    """
    Settle at the goal: random-suite seed 1094 once circled it 0.6 m out until the time limit.

    The interior-point solver leaves ~1e-6 multipliers on far, inactive collision constraints,
    which the stall test read as a blocking obstacle, so the sideways detour reward was
    renewed every solve. Only a real multiplier (stall_multiplier) is a block now. Perception
    as in the run that circled (restarts at once), so the planner sees the same ellipses, and
    the planner profile of that run, Table I + guide (the default then): its slow approach is
    what lingered near the goal (the fast default reaches this one in 1.7 s, measured).
    """
    from ellipsoid_tools.paper_tasks import bench_planner_config, suite_scenario
    from ellipsoid_perception.config import PerceptionConfig
    perception = PerceptionConfig()
    perception.clustering.restart_point_iterations = 0
    result = run_episode(suite_scenario(1094), perception, bench_planner_config('table1'),
                         measure_velocity=False, deterministic=True)
    assert result.status == 'reached', result.summary()
    assert result.min_clearance_m > 0.0


def test_deterministic_planner_config_lifts_only_the_cpu_cap():
    from ellipsoid_planner.config import PlannerConfig
    from ellipsoid_tools.closed_loop import deterministic_planner_config
    config = PlannerConfig(max_iter=77)
    det = deterministic_planner_config(config)
    assert det.max_cpu_time >= 1e3 and det.max_iter == 77
    assert config.max_cpu_time == PlannerConfig().max_cpu_time     # the input is not changed
    assert det == PlannerConfig(max_iter=77, max_cpu_time=det.max_cpu_time)


def test_a_deterministic_episode_repeats_bit_for_bit():
    first = run_episode(_simple_scenario(), measure_velocity=False, max_frames=15,
                        deterministic=True)
    again = run_episode(_simple_scenario(), measure_velocity=False, max_frames=15,
                        deterministic=True)
    np.testing.assert_array_equal(first.trajectory, again.trajectory)
