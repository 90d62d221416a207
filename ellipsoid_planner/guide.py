"""
A coarse global guide for the MPC: which way round the ellipses, not how.

The paper's MPC looks 1 s ahead and tracks the goal directly, so an obstacle whose far side is
farther from the goal than its near side (a wall across the way, the pocket of an L) is a local
minimum it cannot leave: every sideways step first increases the distance to the goal. The
guide removes that trap without changing the MPC itself: on a grid over the enlarged ellipses
(as they stand now) it computes the shortest path to the goal (8-connected Dijkstra), takes the
point ``lookahead`` metres along it (the *carrot*) and hands the MPC a *virtual goal* in the
direction of the carrot,

    ``g_virtual = p + L_path * (carrot - p) / |carrot - p|``

with ``L_path`` the remaining path length. Where the straight line to the goal is free the guide
returns the goal itself, so the MPC behaves exactly as in the paper; and because the virtual goal
keeps the true remaining distance, the Q = I tracking cost pulls as hard as it would without
obstacles (no slowing down). The path also gives the MPC a cold start that goes the right way
round (:func:`path_guess`), used when a warm solve fails or cuts through an ellipse.
Moving ellipses enter the grid where they are now; the MPC still predicts their motion.

The guide looks only at a square *window* of half-size ``window`` round the vehicle: a goal
outside it is replaced by :func:`window_goal`, the point where the line to the goal leaves the
window, so the grid spans at most ``window + padding`` from the vehicle and the straight-line
test at most the window's diagonal, whatever the goal distance (a goal 1e9 m away once sized a
grid that did not fit in memory).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from ellipsoid_common.ellipse import ellipse_level
import numpy as np
from scipy.ndimage import label
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

_DIAGONAL = float(np.sqrt(2.0))
# The 8 grid moves (row, column, length [cells]) in the order each cell's edges are scanned:
# the neighbours of higher flat index, then those of lower, each ascending: the order scipy's
# undirected Dijkstra scanned the whole-grid one-way graph the guide first built (its rows, then
# its transpose's), kept so that even ties between equally short paths meet the same scan.
_MOVES = ((0, 1, 1.0), (1, -1, _DIAGONAL), (1, 0, 1.0), (1, 1, _DIAGONAL),
          (-1, -1, _DIAGONAL), (-1, 0, 1.0), (-1, 1, _DIAGONAL), (0, -1, 1.0))
_EIGHT_CONNECTED = np.ones((3, 3), dtype=bool)


@dataclass
class GuideResult:
    """What the guide decided for one solve."""

    goal: np.ndarray          # (2,) the goal the MPC should track [m]
    engaged: bool             # False: the straight line was free (goal unchanged)
    path: np.ndarray          # (k, 2) the grid path from near the vehicle to the goal [m]
    path_length: float        # [m] (straight-line distance when not engaged)


def window_goal(position: np.ndarray, goal: np.ndarray, window: float) -> np.ndarray:
    """
    Return ``goal``, or where the segment to it leaves the square window round ``position``.

    The window is ``position ± window`` [m] per axis; a goal inside it (or on its edge) is
    returned unchanged, so nearby goals behave exactly as without a window.

    :param position: vehicle position (2,) [m].
    :param goal: the goal (2,) [m].
    :param window: half-size of the window [m], > 0; ``inf`` = no window.
    """
    position = np.asarray(position, dtype=float)
    goal = np.asarray(goal, dtype=float)
    offset = goal - position
    reach = float(np.max(np.abs(offset)))      # Chebyshev distance [m]
    if reach <= window:
        return goal
    return position + offset * (window / reach)


def ellipse_values(points: np.ndarray, ellipses: np.ndarray) -> np.ndarray:
    """
    Return the smallest ellipse quadratic form over ``ellipses`` per point (< 1: inside one).

    All ellipses at once (an (n, m) table): one numpy pass instead of one per ellipse, the
    straight-line test of every solve.

    :param points: (n, 2) [m].
    :param ellipses: (m, 5) rows ``(cx, cy, r1, r2, theta)`` (minor, major, angle of r2)
        [m, rad].
    """
    if len(ellipses) == 0:
        return np.full(len(points), np.inf)
    cx, cy, r1, r2, theta = (column[None, :] for column in np.asarray(ellipses).T)
    levels = ellipse_level(points[:, 0:1], points[:, 1:2], cx, cy, r1, r2, theta)   # (n, m)
    return levels.min(axis=1)


def free_cells(xs: np.ndarray, ys: np.ndarray, ellipses: np.ndarray) -> np.ndarray:
    """
    Return the ``(len(xs), len(ys))`` mask of grid cells whose centre is in no ellipse.

    The same test as ``ellipse_values(centres) >= 1``, but each ellipse is evaluated only on
    the cells of its axis-aligned bounding box (a cell outside it cannot be inside), which for
    the long thin walls of a map is a small share of the grid; the boxes of all ellipses are
    found in one numpy pass.

    :param xs: cell centre x coordinates, increasing [m].
    :param ys: cell centre y coordinates, increasing [m].
    :param ellipses: (m, 5) rows ``(cx, cy, r1, r2, theta)`` [m, rad].
    """
    free = np.ones((len(xs), len(ys)), dtype=bool)
    ellipses = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    cx, cy, r1, r2, theta = ellipses.T
    c, s = np.cos(theta), np.sin(theta)
    half_x, half_y = np.hypot(r2 * c, r1 * s), np.hypot(r2 * s, r1 * c)   # [m]
    i0s, i1s = np.searchsorted(xs, (cx - half_x, cx + half_x), side='left')
    j0s, j1s = np.searchsorted(ys, (cy - half_y, cy + half_y), side='left')
    i1s, j1s = np.minimum(i1s + 1, len(xs)), np.minimum(j1s + 1, len(ys))
    for k in np.flatnonzero((i0s < i1s) & (j0s < j1s)):
        i0, i1, j0, j1 = i0s[k], i1s[k], j0s[k], j1s[k]
        q = ellipse_level(xs[i0:i1, None], ys[None, j0:j1], *ellipses[k])
        free[i0:i1, j0:j1] &= q >= 1.0
    return free


def segment_is_free(start: np.ndarray, end: np.ndarray, ellipses: np.ndarray,
                    step: float) -> bool:
    """Tell whether no point of the segment, sampled every ``step`` [m], lies inside an ellipse."""
    length = float(np.hypot(*(end - start)))
    n = max(2, int(np.ceil(length / step)) + 1)
    samples = start + np.linspace(0.0, 1.0, n)[:, None] * (end - start)
    return bool(np.all(ellipse_values(samples, ellipses) >= 1.0))


def grid_path(start: np.ndarray, goal: np.ndarray, ellipses: np.ndarray, resolution: float,
              padding: float, escape_radius: float) -> np.ndarray | None:
    """
    Return the shortest 8-connected grid path (k, 2) [m] from near ``start`` to ``goal``.

    The grid spans the box around start, goal and the ellipses (plus two cells), but at most
    ``padding`` [m] beyond the start-goal box; a cell is blocked when its centre is inside an
    ellipse. The goal cell is always free. The vehicle may stand
    inside an enlarged ellipse (margins, estimate noise), so the path starts at the free cell
    within ``escape_radius`` [m] that minimises (distance to it + its cost to go). ``None`` when
    no free cell there reaches the goal.
    """
    reach = np.max(ellipses[:, 2:4], axis=1)[:, None]       # [m] a box round each ellipse
    low = np.maximum(np.minimum(np.minimum(start, goal), np.min(ellipses[:, 0:2] - reach, axis=0))
                     - 2.0 * resolution, np.minimum(start, goal) - padding)
    high = np.minimum(np.maximum(np.maximum(start, goal), np.max(ellipses[:, 0:2] + reach, axis=0))
                      + 2.0 * resolution, np.maximum(start, goal) + padding)
    shape = np.maximum(np.ceil((high - low) / resolution).astype(int) + 1, 2)  # (nx, ny)
    xs = low[0] + resolution * np.arange(shape[0])
    ys = low[1] + resolution * np.arange(shape[1])
    free = free_cells(xs, ys, ellipses).ravel()
    goal_cell = _cell(goal, low, resolution, shape)
    free[goal_cell] = True
    component = _goal_component(free.reshape(shape), goal_cell)
    near, near_distance = _cells_near(start, xs, ys, max(escape_radius, resolution))
    if not component.flat[near].any():      # walled off from the goal: no search needed
        return None
    cost_to_go, predecessors = _dijkstra(component, goal_cell, resolution)
    total = cost_to_go[near] + near_distance     # finite: a near cell is in the component
    cell = int(near[np.argmin(total)])
    cells = [cell]
    while cell != goal_cell and len(cells) <= free.size:
        cell = int(predecessors[cell])
        if cell < 0:
            return None
        cells.append(cell)
    rows, columns = np.divmod(np.asarray(cells), shape[1])
    path = np.stack([xs[rows], ys[columns]], axis=-1)
    path[-1] = goal
    return np.vstack([start, path])


def _cells_near(point: np.ndarray, xs: np.ndarray, ys: np.ndarray, radius: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the flat indices (increasing) of the cells within ``radius`` of ``point``, distances.

    Only the cells of the square round ``point`` are measured, not the whole grid (~25k cells
    on Map-5, a tenth of the guide's time): the same cells in the same order.
    """
    i0, i1 = np.searchsorted(xs, (point[0] - radius, point[0] + radius), side='left')
    j0, j1 = np.searchsorted(ys, (point[1] - radius, point[1] + radius), side='left')
    i0, j0 = max(i0 - 1, 0), max(j0 - 1, 0)
    i1, j1 = min(i1 + 1, len(xs)), min(j1 + 1, len(ys))
    distance = np.hypot(xs[i0:i1, None] - point[0], ys[None, j0:j1] - point[1])
    rows, columns = np.nonzero(distance <= radius)
    return (i0 + rows) * len(ys) + (j0 + columns), distance[rows, columns]


def _cell(point: np.ndarray, low: np.ndarray, resolution: float, shape: np.ndarray) -> int:
    index = np.clip(np.round((point - low) / resolution).astype(int), 0, shape - 1)
    return int(index[0] * shape[1] + index[1])


def _goal_component(free: np.ndarray, source: int) -> np.ndarray:
    """
    Return the (nx, ny) mask of the free cells 8-connected to cell ``source`` (flat index).

    Dijkstra from the goal reaches these cells only, so the graph is built on them alone: on
    Map-5 about a third of the grid (the room between the walls).
    """
    labels, _ = label(free, structure=_EIGHT_CONNECTED)
    return labels == labels.flat[source]


def _component_graph(component: np.ndarray, resolution: float
                     ) -> tuple[csr_matrix, np.ndarray]:
    """
    Return the 8-connected graph of the ``component`` cells and their flat indices (m,).

    Row and column ``k`` of the graph is the ``k``-th component cell in flat order; every
    edge appears in both directions (a directed graph that is symmetric), in :data:`_MOVES`
    order within a row. Edge lengths are in metres. Every row has 8 entries: a move off the
    component is a self loop, which Dijkstra never relaxes (a node's edges are scanned after it
    is settled), so no edge has to be masked out and the rows need no counting.
    """
    nx, ny = component.shape
    count = int(np.count_nonzero(component))
    own = np.arange(count, dtype=np.int32)
    number = np.full((nx + 2, ny + 2), -1, dtype=np.int32)     # a border of no-cells round it
    number[1:-1, 1:-1][component] = own
    neighbour = np.empty((count, len(_MOVES)), dtype=np.int32)
    for k, (di, dj, _) in enumerate(_MOVES):
        neighbour[:, k] = number[1 + di:nx + 1 + di, 1 + dj:ny + 1 + dj][component]
    np.copyto(neighbour, own[:, None], where=neighbour < 0)
    lengths = resolution * np.array([length for _, _, length in _MOVES])    # [m]
    indptr = np.arange(0, len(_MOVES) * count + 1, len(_MOVES), dtype=np.int32)
    graph = csr_matrix((np.tile(lengths, count), neighbour.ravel(), indptr), shape=(count, count))
    return graph, np.flatnonzero(component)


def _dijkstra(component: np.ndarray, source: int, resolution: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return cost to go [m] and predecessor of every cell of the grid, from cell ``source``.

    ``component`` is the (nx, ny) mask of the free cells 8-connected to ``source``
    (:func:`_goal_component`); the others have cost ``inf`` and predecessor -9999 (scipy's
    mark). Searching the component alone, built per call as :func:`_component_graph` does, is
    several times cheaper than a graph of the whole grid, with the same edges scanned in the
    same order, so the same costs and predecessors.
    """
    graph, cells = _component_graph(component, resolution)
    start = int(np.searchsorted(cells, source))
    cost, predecessors = dijkstra(graph, directed=True, indices=start,
                                  return_predecessors=True)
    cost_to_go = np.full(component.size, np.inf)
    cost_to_go[cells] = cost
    previous = np.full(component.size, -9999, dtype=np.int64)
    reached = predecessors >= 0
    previous[cells[reached]] = cells[predecessors[reached]]
    return cost_to_go, previous


def carrot(path: np.ndarray, lookahead: float) -> tuple[np.ndarray, float]:
    """Return the point ``lookahead`` [m] along ``path`` and the whole path length [m]."""
    steps = np.hypot(*np.diff(path, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    length = float(arc[-1])
    target = min(lookahead, length)
    k = int(np.clip(np.searchsorted(arc, target), 1, len(path) - 1))
    share = (target - arc[k - 1]) / max(steps[k - 1], 1e-12)
    return path[k - 1] + share * (path[k] - path[k - 1]), length


def guide_goal(position: np.ndarray, goal: np.ndarray, ellipses: np.ndarray, *,
               resolution: float, padding: float, lookahead: float,
               escape_radius: float, window: float = math.inf) -> GuideResult:
    """
    Return the goal the MPC should track from ``position`` (see the module docstring).

    :param position: vehicle position (2,) [m].
    :param goal: the true goal (2,) [m]; one outside the window is replaced by
        :func:`window_goal`.
    :param ellipses: (m, 5) enlarged ellipses ``(cx, cy, r1, r2, theta)`` at the present.
    :param resolution: grid cell size [m].
    :param padding: grid margin around the start-goal box [m].
    :param lookahead: arc length of the carrot along the path [m].
    :param escape_radius: how far from the vehicle the path may start [m].
    :param window: half-size of the square window round the vehicle the guide looks at [m].
    """
    def search(start: np.ndarray, end: np.ndarray, obstacles: np.ndarray) -> np.ndarray | None:
        return grid_path(start, end, obstacles, resolution, padding, escape_radius)

    return guide_result(position, window_goal(position, goal, window), ellipses,
                        resolution=resolution, lookahead=lookahead, find_path=search)


def guide_result(position: np.ndarray, goal: np.ndarray, ellipses: np.ndarray, *,
                 resolution: float, lookahead: float, find_path) -> GuideResult:
    """
    Return the guide's answer with ``find_path(position, goal, ellipses)`` as its path finder.

    The one policy of :func:`guide_goal` (straight when free, else the path's virtual goal,
    straight again when there is no path) whatever finds the path: a fresh grid search, or
    :class:`ellipsoid_planner.guide_memory.GuideMemory`'s re-checked last path.

    :param goal: the goal already inside the window (:func:`window_goal`) [m].
    """
    position = np.asarray(position, dtype=float)
    ellipses = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    straight = straight_result(position, goal)
    if straight_is_free(position, goal, ellipses, resolution):
        return straight
    path = find_path(position, goal, ellipses)
    return straight if path is None else path_result(position, goal, path, lookahead)


def straight_result(position: np.ndarray, goal: np.ndarray) -> GuideResult:
    """Return the guide's answer when it does not engage: the goal itself, straight to it."""
    return GuideResult(goal, False, np.vstack([position, goal]),
                       float(np.hypot(*(goal - position))))


def straight_is_free(position: np.ndarray, goal: np.ndarray, ellipses: np.ndarray,
                     resolution: float) -> bool:
    """Tell whether the guide stays off: no ellipse, or the straight line to the goal is free."""
    return len(ellipses) == 0 or segment_is_free(position, goal, ellipses, 0.5 * resolution)


def path_result(position: np.ndarray, goal: np.ndarray, path: np.ndarray, lookahead: float
                ) -> GuideResult:
    """
    Return the engaged guide's answer for ``path``: the virtual goal towards its carrot.

    The virtual goal lies towards the point ``lookahead`` [m] along the path, as far from the
    vehicle as the path is long; it is the goal itself when the path is no longer than that.
    """
    point, length = carrot(path, lookahead)
    heading = point - position
    norm = float(np.hypot(*heading))
    if norm < 1e-6 or length <= lookahead:
        return GuideResult(goal, True, path, length)
    return GuideResult(position + length * heading / norm, True, path, length)


def path_guess(path: np.ndarray, speed: float, times: np.ndarray) -> np.ndarray:
    """
    Return (len(times), 4) states moving along ``path`` at ``speed`` [m/s], stopping at its end.

    The MPC's cold start after a failure or a cut through an obstacle: a guess that already
    goes the guide's way round.
    """
    steps = np.hypot(*np.diff(path, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    s = np.minimum(speed * times, arc[-1])
    x = np.interp(s, arc, path[:, 0])
    y = np.interp(s, arc, path[:, 1])
    moving = speed * times < arc[-1]
    vx = np.where(moving, np.gradient(x, times) if len(times) > 1 else 0.0, 0.0)
    vy = np.where(moving, np.gradient(y, times) if len(times) > 1 else 0.0, 0.0)
    return np.stack([x, y, vx, vy], axis=-1)
