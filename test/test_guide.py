"""The planner's global guide (ellipsoid_planner/guide.py): pure, no rclpy."""
import time

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.guide import (_cells_near, carrot, ellipse_values, guide_goal,
                                     path_guess, segment_is_free, window_goal)
from ellipsoid_planner.mpc import MpcPlanner
import numpy as np
from numpy.testing import assert_allclose
import pytest

GRID = {'resolution': 0.1, 'padding': 4.0, 'lookahead': 1.0, 'escape_radius': 0.5}
WALL = np.array([[0.0, 0.0, 0.4, 2.0, np.pi / 2]])   # 4 m tall, 0.8 m thick, across x = 0
# rows (cx, cy, r1, r2, theta): minor, major, angle of the major axis (ellipsoid_common.ellipse)


def test_free_straight_line_keeps_the_goal():
    goal = np.array([3.0, 3.0])
    result = guide_goal(np.array([-3.0, 3.0]), goal, WALL, **GRID)
    assert not result.engaged
    assert_allclose(result.goal, goal)


def test_wall_across_the_way_gives_a_path_round_it():
    start, goal = np.array([-3.0, 0.2]), np.array([3.0, 0.0])
    result = guide_goal(start, goal, WALL, **GRID)
    assert result.engaged
    assert np.all(ellipse_values(result.path[1:-1], WALL) >= 1.0)      # the path is free
    assert result.path_length > 6.0 + 1.0                             # and goes round
    assert_allclose(np.hypot(*(result.goal - start)), result.path_length, rtol=1e-9)
    # the virtual goal points to a side of the wall, not at it
    direction = (result.goal - start) / result.path_length
    assert abs(direction[1]) > 0.3


def test_goal_enclosed_falls_back_to_the_goal():
    ring = np.array([[3.0, 0.0, 1.0, 1.0, 0.0]])
    goal = np.array([3.0, 0.0])   # inside an ellipse but its own cell is free: reachable
    result = guide_goal(np.array([-3.0, 0.0]), goal, ring, **GRID)
    assert np.all(np.isfinite(result.goal))


def test_carrot_and_path_guess_follow_the_polyline():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    point, length = carrot(path, 1.5)
    assert_allclose(point, [1.0, 0.5])
    assert length == 3.0
    states = path_guess(path, 2.0, np.arange(5) * 0.5)
    assert_allclose(states[-1, :2], [1.0, 2.0])        # stops at the end
    assert_allclose(states[1, :2], [1.0, 0.0])
    assert segment_is_free(np.array([-3.0, 3.0]), np.array([3.0, 3.0]), WALL, 0.05)


def test_mpc_tracks_the_virtual_goal_behind_a_wall():
    planner = MpcPlanner(PlannerConfig(max_cpu_time=1.0))
    wall = Track(id=1, stamp=0.0, cx=0.0, cy=0.0, r1=0.3, r2=2.0, theta=np.pi / 2)
    result = planner.solve(np.array([-3.0, 0.05, 0.0, 0.0]), np.array([3.0, 0.0]), [wall], 0.0)
    assert result.ok and result.guide_engaged
    assert abs(result.goal_used[1]) > 1.0
    unguided = MpcPlanner(PlannerConfig(max_cpu_time=1.0, guide=False))
    plain = unguided.solve(np.array([-3.0, 0.05, 0.0, 0.0]), np.array([3.0, 0.0]), [wall], 0.0)
    assert not plain.guide_engaged
    assert_allclose(plain.goal_used, [3.0, 0.0])


def test_window_goal_keeps_near_goals_and_clips_far_ones_on_the_edge():
    position = np.array([1.0, 2.0])
    assert_allclose(window_goal(position, np.array([21.0, -18.0]), 20.0), [21.0, -18.0])
    assert_allclose(window_goal(position, np.array([1.0 + 4e9, 2.0 + 1e9]), 20.0),
                    [21.0, 7.0])
    assert_allclose(window_goal(position, np.array([1.0, -1e9]), 20.0), [1.0, -18.0])


@pytest.mark.parametrize('distance', [1e4, 1e9])
def test_a_far_goal_keeps_the_grid_in_the_window(distance):
    """Once a MemoryError (1e9 m) and multi-second solves (1e4 m): now a bounded grid."""
    start, goal = np.array([-3.0, 0.2]), np.array([distance, 0.0])
    begin = time.perf_counter()
    result = guide_goal(start, goal, WALL, window=20.0, **GRID)
    elapsed = time.perf_counter() - begin
    assert result.engaged and np.all(np.isfinite(result.goal))
    assert np.all(np.abs(result.path - start) <= 20.0 + GRID['padding'] + 1e-9)
    edge = start + (goal - start) * 20.0 / (distance + 3.0)  # the window's edge toward the goal
    assert_allclose(result.path[-1], edge)
    direction = (result.goal - start) / np.hypot(*(result.goal - start))
    assert abs(direction[1]) > 0.3                          # round the wall, toward the goal
    assert elapsed < 2.0, elapsed


@pytest.mark.parametrize('point, radius', [((0.33, -0.71), 0.5), ((-3.0, 2.0), 0.25),
                                           ((1.96, 0.04), 0.1), ((9.0, 9.0), 0.5)])
def test_the_cells_near_a_point_are_those_a_whole_grid_search_finds(point, radius):
    """The square search round the point: the same cells, order and distances as all cells."""
    xs = -2.0 + 0.1 * np.arange(41)
    ys = -1.0 + 0.1 * np.arange(23)
    grid_x, grid_y = np.meshgrid(xs, ys, indexing='ij')
    distance = np.hypot(grid_x.ravel() - point[0], grid_y.ravel() - point[1])
    expected = np.flatnonzero(distance <= radius)
    cells, near_distance = _cells_near(np.array(point), xs, ys, radius)
    assert np.array_equal(cells, expected)
    assert np.array_equal(near_distance, distance[expected])
