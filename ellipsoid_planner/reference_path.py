"""
A global path as the MPC's reference: the carrot a fixed arc length ahead, in order.

A stack with a global planner (Nav2's ``/plan``) hands the planner a polyline instead of a goal.
:class:`ReferencePath` turns it into what the MPC tracks, one point per control period: the
*carrot*, ``lookahead`` metres along the path beyond the point of the path nearest to the
vehicle. The MPC (and its guide, which still steers round ellipses that block the way to the
carrot) is solved toward the carrot exactly as toward a goal; the path's last point is the final
goal, reached only once the carrot has arrived there.

**Progress is monotone.** The nearest point is searched only from the progress made so far
forward, over ``SEARCH_LOOKAHEADS`` lookaheads of path, and progress never decreases: a vehicle
pushed back by an obstacle is not sent back along the path, and a path that loops or crosses
itself is followed in order (the later pass near the same place is not taken for the earlier
one). A vehicle far from the path advances the search by at most that window per period, so
progress settles on the first nearest stretch, never on a later pass of a loop.

Pure numpy, no ROS: ``planner_node``, the closed loop and tests share it.
"""
from __future__ import annotations

import numpy as np

SEARCH_LOOKAHEADS = 2.0   # the nearest point is searched this many lookaheads beyond progress


class ReferencePath:
    """
    A polyline in the fixed frame with the progress made along it so far.

    :param points: (n, 2) path vertices [m], n >= 1, finite (the input guard checks this);
        repeated vertices (zero-length segments) are allowed.
    """

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(self.points) == 0:
            raise ValueError('a reference path needs at least one point')
        lengths = np.hypot(*np.diff(self.points, axis=0).T)
        self.arc = np.concatenate([[0.0], np.cumsum(lengths)])   # arc length at each vertex [m]
        self.progress = 0.0              # arc length of the nearest point so far [m]
        self.carrot = self.points[0].copy()   # the last point handed to the MPC [m]
        self.lookahead = 0.0             # the lookahead of the last carrot [m]

    @property
    def length(self) -> float:
        """Return the path's total arc length [m]."""
        return float(self.arc[-1])

    @property
    def end(self) -> np.ndarray:
        """Return the path's last point, the final goal [m]."""
        return self.points[-1]

    @property
    def at_end(self) -> bool:
        """Tell whether the carrot has reached the path's end (the end is then the goal)."""
        return self.progress + self.lookahead >= self.length

    def point_at(self, s: float) -> np.ndarray:
        """Return the point at arc length ``s`` [m] (clipped to the path)."""
        s = min(max(float(s), 0.0), self.length)
        i = int(np.searchsorted(self.arc, s, side='right')) - 1
        if i >= len(self.points) - 1:
            return self.points[-1].copy()
        span = self.arc[i + 1] - self.arc[i]
        fraction = (s - self.arc[i]) / span if span > 0.0 else 0.0
        return self.points[i] + fraction * (self.points[i + 1] - self.points[i])

    def nearest(self, position: np.ndarray, start: float, window: float) -> float:
        """
        Return the arc length of the path point nearest to ``position`` within a stretch.

        Only the stretch ``[start, start + window]`` [m] of the path is searched; of equally
        near points the first along the path wins.
        """
        if len(self.points) == 1:
            return 0.0
        stop = start + window
        a, b = self.points[:-1], self.points[1:]
        s0, s1 = self.arc[:-1], self.arc[1:]
        span = s1 - s0
        safe = np.where(span > 0.0, span, 1.0)
        along = np.einsum('ij,ij->i', np.asarray(position, dtype=float) - a, b - a) / safe
        # the part of each segment inside the stretch, as arc length [m]
        s = np.clip(s0 + np.where(span > 0.0, along, 0.0), np.maximum(s0, start),
                    np.minimum(s1, stop))
        inside = (s1 >= start) & (s0 <= stop)
        fraction = np.where(span > 0.0, (s - s0) / safe, 0.0)[:, None]
        distance = np.hypot(*(a + fraction * (b - a) - position).T)
        distance[~inside] = np.inf
        return float(s[int(np.argmin(distance))])

    def follow(self, position: np.ndarray, lookahead: float) -> np.ndarray:
        """
        Advance the progress to the nearest point ahead and return the carrot [m].

        :param position: the vehicle position (2,) [m].
        :param lookahead: the carrot's arc length beyond the nearest point [m], > 0.
        """
        near = self.nearest(position, self.progress, SEARCH_LOOKAHEADS * lookahead)
        self.progress = max(self.progress, near)
        self.lookahead = float(lookahead)
        self.carrot = self.point_at(self.progress + lookahead)
        return self.carrot
