"""
The guide with its last grid path kept: re-checked every solve, searched again only when needed.

The guide's grid search (:func:`ellipsoid_planner.guide.grid_path`: free mask, components,
Dijkstra) costs ~2.5 ms of a Map-5 solve, the largest part after the NLP, while from one solve
to the next (0.05 s) the vehicle moves a few centimetres and the ellipses hardly at all, so the
last path is nearly always still the way. With ``guide_reuse_solves`` k > 0 a path found by a
search is used again for up to k following solves when

- the goal (inside the window) is within half a grid cell of the one it was searched for,
- the vehicle can enter it: the path cell within ``guide_escape_radius`` of the vehicle with
  the least distance + arc length from it to the goal (the search's own start rule restricted
  to the path's cells, whose arc lengths are their costs to go); when none is that near (the
  MPC does not follow the path exactly: at 8 m/s the vehicle is 0.5-0.8 m off it), the same
  rule within ``guide_lookahead``, reached by a straight segment free of the ``keep_out``
  ellipses, and
- every cell from there on is outside the ``keep_out`` ellipses (the NLP's own, grown by
  vehicle radius + safety margin, not by ``guide_margin``).

The last test is looser than the search's (cells outside the ellipses grown by ``guide_margin``
too): a shortest path touches the grown ellipses, and the perception's centimetre jitter then
blocked a few of its cells in most solves (Map-5: 7 of 45 reuses blocked, min level 0.85-0.96),
so a reused path may come closer than a fresh one by up to the margin, never into the NLP's
constraint. Otherwise, and after k reuses, the grid is searched afresh. A reused path is not
always the shortest (an ellipse that moved away opens a shorter way only at the next search),
so k bounds how long a longer way is kept. With nothing moved it is the fresh search's path.
k = 0 searches every solve, as before.
"""
from __future__ import annotations

import math

from ellipsoid_planner.guide import (ellipse_values, grid_path, guide_result, GuideResult,
                                     segment_is_free, window_goal)
import numpy as np


class GuideMemory:
    """
    The planner's guide: :func:`ellipsoid_planner.guide.guide_goal` plus the last path kept.

    :param reuse_solves: how many solves after a search may reuse its path (0: none).
    The other parameters are :func:`~ellipsoid_planner.guide.guide_goal`'s.
    """

    def __init__(self, *, resolution: float, padding: float, lookahead: float,
                 escape_radius: float, window: float = math.inf, reuse_solves: int = 0):
        self._resolution, self._padding = resolution, padding
        self._lookahead, self._escape_radius = lookahead, escape_radius
        self._window, self._reuse_solves = window, reuse_solves
        self.searches = 0            # grid searches made (tests and profiles read it)
        self.reset()

    def reset(self) -> None:
        """Forget the last path: the next engaged guide searches the grid."""
        self._path: np.ndarray | None = None     # (k, 2) [m] the last path, vehicle first
        self._goal = np.full(2, np.nan)          # [m] the goal it was searched for
        self._reuses = 0                         # solves that reused it so far

    def goal(self, position: np.ndarray, goal: np.ndarray, ellipses: np.ndarray,
             keep_out: np.ndarray | None = None) -> GuideResult:
        """
        Return the goal the MPC should track from ``position`` (as ``guide_goal``).

        :param ellipses: (m, 5) the guide's grown ellipses ``(cx, cy, r1, r2, theta)``.
        :param keep_out: (m, 5) the ellipses a reused path must keep off (default
            ``ellipses``).
        """
        keep_out = ellipses if keep_out is None else np.asarray(keep_out, dtype=float)

        def find_path(start: np.ndarray, end: np.ndarray, grown: np.ndarray):
            return self._find_path(start, end, grown, keep_out.reshape(-1, 5))

        result = guide_result(position, window_goal(position, goal, self._window), ellipses,
                              resolution=self._resolution, lookahead=self._lookahead,
                              find_path=find_path)
        if not result.engaged:
            self.reset()
        return result

    def _find_path(self, position: np.ndarray, goal: np.ndarray, ellipses: np.ndarray,
                   keep_out: np.ndarray) -> np.ndarray | None:
        """Return the last path from ``position`` when it still holds, else a fresh search's."""
        path = self._reused(position, goal, keep_out)
        if path is not None:
            self._reuses += 1
            return path
        self.searches += 1
        path = grid_path(position, goal, ellipses, self._resolution, self._padding,
                         self._escape_radius)
        self._path, self._goal, self._reuses = path, goal.copy(), 0
        return path

    def _reused(self, position: np.ndarray, goal: np.ndarray, keep_out: np.ndarray
                ) -> np.ndarray | None:
        """Return the last path re-entered from ``position``, or None when it may not be used."""
        if self._path is None or self._reuses >= self._reuse_solves or \
                float(np.hypot(*(goal - self._goal))) > 0.5 * self._resolution:
            return None
        cells = self._path[1:]                  # the grid cells, the goal last
        entry = entry_cell(position, cells, max(self._escape_radius, self._resolution))
        if entry is None:                       # off the path: onto it in a straight line
            entry = entry_cell(position, cells, max(self._lookahead, self._resolution))
            if entry is None or not segment_is_free(position, cells[entry], keep_out,
                                                    0.5 * self._resolution):
                return None
        if np.any(ellipse_values(cells[entry:-1], keep_out) < 1.0):
            return None                         # a cell of the way is blocked now
        return np.vstack([position, cells[entry:-1], goal])


def entry_cell(position: np.ndarray, cells: np.ndarray, radius: float) -> int | None:
    """
    Return the index of the path cell the vehicle enters at, or None when none is near.

    The cell within ``radius`` [m] of ``position`` with the least distance + arc length from
    it to the path's end (the search's start rule, :func:`~ellipsoid_planner.guide.grid_path`,
    over the path's own cells, whose arc lengths are their costs to go); the earliest of
    equal ones.
    """
    distance = np.hypot(*(cells - position).T)
    steps = np.hypot(*np.diff(cells, axis=0).T)
    to_go = np.concatenate([np.cumsum(steps[::-1])[::-1], [0.0]])
    total = np.where(distance <= radius, distance + to_go, np.inf)
    best = float(np.min(total))
    if not math.isfinite(best):
        return None
    return int(np.flatnonzero(total <= best + 1e-9)[0])
