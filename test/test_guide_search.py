"""
The guide's grid search (ellipsoid_planner/guide.py) against the whole-grid search it replaced.

The guide once built an undirected scipy graph over every cell of its grid per solve; it now
builds one over the goal's component only, in the same scan order. The reference below is that
first implementation, so these tests say the new search finds the same costs and predecessors
(hence the same paths) on fixed layouts: a wall, a closed room with rotated bars in it (like
Map-5), random ellipses, a goal walled in.
"""
from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_planner.guide import (_dijkstra, _goal_component, ellipse_values, free_cells,
                                     guide_goal)
import numpy as np
from numpy.testing import assert_allclose
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

GRID = {'resolution': 0.1, 'padding': 4.0, 'lookahead': 1.0, 'escape_radius': 0.5}
ROOM = np.array([[0.0, 3.2, 0.45, 12.6, 0.0], [0.0, -3.2, 0.45, 12.6, 0.0],
                 [-12.2, 0.0, 0.45, 2.9, np.pi / 2], [12.2, 0.0, 0.45, 2.9, np.pi / 2],
                 [-6.0, 0.75, 0.35, 1.45, 0.3], [-6.0, 0.75, 0.35, 1.45, 0.3 + np.pi / 2],
                 [-2.0, -0.75, 0.35, 1.45, 1.1], [-2.0, -0.75, 0.35, 1.45, 1.1 + np.pi / 2],
                 [2.0, 0.75, 0.35, 1.45, 2.0], [2.0, 0.75, 0.35, 1.45, 2.0 - np.pi / 2],
                 [6.0, -0.75, 0.35, 1.45, 0.7], [6.0, -0.75, 0.35, 1.45, 0.7 + np.pi / 2]])
WALL = np.array([[0.0, 0.0, 0.4, 2.0, np.pi / 2]])


def _random_ellipses(seed: int, count: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-4.0, 4.0, (count, 2))
    axes = np.sort(rng.uniform(0.1, 1.5, (count, 2)), axis=1)
    return np.column_stack([centres, axes, rng.uniform(0.0, np.pi, count)])


def _whole_grid_dijkstra(free: np.ndarray, source: int, resolution: float):
    """Return what the first guide computed: scipy's undirected search of the whole grid."""
    nx, ny = free.shape
    index = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, weights = [], [], []
    for di, dj, length in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, np.sqrt(2.0)),
                           (1, -1, np.sqrt(2.0))):
        ia = slice(0, nx - di)
        ib = slice(di, nx)
        ja, jb = (slice(0, ny - dj), slice(dj, ny)) if dj >= 0 else (slice(-dj, ny),
                                                                     slice(0, ny + dj))
        both = free[ia, ja] & free[ib, jb]
        rows.append(index[ia, ja][both])
        cols.append(index[ib, jb][both])
        weights.append(np.full(int(both.sum()), length * resolution))
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(nx * ny, nx * ny)).tocsr()
    return dijkstra(graph, directed=False, indices=source, return_predecessors=True)


def _grid(ellipses: np.ndarray, low, high, resolution: float = 0.1):
    xs = np.arange(low[0], high[0], resolution)
    ys = np.arange(low[1], high[1], resolution)
    return xs, ys, free_cells(xs, ys, ellipses)


@pytest.mark.parametrize('ellipses, low, high, goal', [
    (WALL, (-4.0, -3.0), (4.0, 3.0), (3.0, 0.0)),
    (ROOM, (-13.0, -4.0), (13.0, 4.0), (10.0, 0.0)),
    (ROOM, (-13.0, -4.0), (13.0, 4.0), (-3.7, 1.9)),
    (_random_ellipses(1, 12), (-5.0, -5.0), (5.0, 5.0), (4.6, -4.6)),
    (_random_ellipses(2, 20), (-5.0, -5.0), (5.0, 5.0), (0.0, 0.0)),
    (_random_ellipses(3, 6), (-5.0, -5.0), (5.1, 4.3), (-4.9, 4.2)),
])
def test_the_component_search_finds_what_the_whole_grid_search_found(ellipses, low, high, goal):
    xs, ys, free = _grid(ellipses, low, high)
    source = int(np.argmin(np.abs(xs - goal[0]))) * len(ys) + int(np.argmin(np.abs(ys - goal[1])))
    free.flat[source] = True          # the guide frees the goal cell
    expected_cost, expected_previous = _whole_grid_dijkstra(free, source, 0.1)
    cost, previous = _dijkstra(_goal_component(free, source), source, 0.1)
    reached = np.isfinite(expected_cost)
    assert 0 < reached.sum() < free.size           # a real search, and some cells not reached
    assert np.array_equal(np.isfinite(cost), reached)
    assert_allclose(cost[reached], expected_cost[reached], rtol=0.0, atol=1e-9)
    assert np.array_equal(previous[reached], expected_previous[reached])
    assert np.all(previous[~reached] < 0)


@pytest.mark.parametrize('seed', [4, 5, 6])
def test_the_free_mask_and_levels_match_one_ellipse_at_a_time(seed):
    """All-at-once box search and level table: the per-ellipse loop's mask and minima."""
    ellipses = _random_ellipses(seed, 12)
    xs, ys, free = _grid(ellipses, (-5.0, -5.0), (5.0, 5.0))
    gx, gy = np.meshgrid(xs, ys, indexing='ij')
    levels = np.min([ellipse_level(gx, gy, *row) for row in ellipses], axis=0)
    assert np.array_equal(free, levels >= 1.0)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    assert_allclose(ellipse_values(points, ellipses), levels.ravel(), rtol=1e-12)
    assert np.all(np.isinf(ellipse_values(points[:3], np.zeros((0, 5)))))


def test_the_guide_goes_round_the_room_bars_without_touching_them():
    """A Map-5-like room: an engaged path from start to goal that stays outside every bar."""
    start, goal = np.array([-10.0, 0.0]), np.array([10.0, 0.0])
    result = guide_goal(start, goal, ROOM, window=20.0, **GRID)
    assert result.engaged
    assert_allclose(result.path[-1], goal)
    assert np.all(ellipse_values(result.path[1:-1], ROOM) >= 1.0)
    assert 20.0 < result.path_length < 26.0
