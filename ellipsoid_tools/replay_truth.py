"""
Ground truth of a replayed bag: the sim's obstacle states and outlines, looked up by time.

``/sim/obstacle_states`` gives each obstacle's true pose and velocity (for the velocity error
of the replayed tracks), ``/sim/ground_truth`` its outline (which points belong to which
obstacle, and the figure).
"""
from __future__ import annotations

from typing import Any, Sequence

from ellipsoid_nav.ellipse_array import decode_table, TableFormatError
from ellipsoid_nav.nav_conversions import stamp_to_seconds
from ellipsoid_tools.closed_loop import assign_points_to_polygons, GroundTruthFrame
import numpy as np
from sim_world.geometry import polygon_area

OBSTACLE_FIELDS = ('id', 'x', 'y', 'theta', 'vx', 'vy', 'omega')


class TruthTimeline:
    """``/sim/obstacle_states`` tables and ``/sim/ground_truth`` outlines, by time."""

    def __init__(self) -> None:
        self.state_times: list[float] = []
        self.state_log_ns: list[int] = []
        self.state_stamped: list[bool] = []
        self.states: list[np.ndarray] = []
        self.outline_times: list[float] = []
        self.outlines: list[tuple[list[np.ndarray], list[int]]] = []

    def add_states(self, msg: Any, log_time_ns: int) -> None:
        """
        Store one obstacle-state table with its ``stamp`` column when it has one.

        Tables without a stamp get one in :meth:`resolve_times`.
        """
        try:
            fields, rows = decode_table(msg, OBSTACLE_FIELDS)
        except TableFormatError:
            return
        columns = [fields.index(name) for name in OBSTACLE_FIELDS]
        stamped = 'stamp' in fields and len(rows) > 0
        self.state_times.append(float(rows[0, fields.index('stamp')]) if stamped else
                                log_time_ns * 1e-9)
        self.state_log_ns.append(int(log_time_ns))
        self.state_stamped.append(stamped)
        self.states.append(rows[:, columns].astype(float))

    def resolve_times(self, source_log_ns: Sequence[int], source_stamps: Sequence[float]
                      ) -> None:
        """
        Give unstamped tables the stamp of the source message received nearest in time.

        The sim publishes a cloud and its obstacle-state table in the same tick, so the two
        arrive (and are logged) within a fraction of a frame period of each other.
        """
        if not len(source_log_ns):
            return
        log_ns = np.asarray(source_log_ns, dtype=np.int64)
        for k, stamped in enumerate(self.state_stamped):
            if not stamped:
                nearest = int(np.argmin(np.abs(log_ns - self.state_log_ns[k])))
                self.state_times[k] = float(source_stamps[nearest])

    def add_outlines(self, msg: Any) -> None:
        """Store one ground-truth MarkerArray (LINE_STRIP outlines, marker id = obstacle id)."""
        polygons, ids, t = [], [], None
        for marker in msg.markers:
            if marker.type != marker.LINE_STRIP or not marker.points:
                continue
            t = stamp_to_seconds(marker.header.stamp) if t is None else t
            pts = np.array([[p.x, p.y] for p in marker.points], dtype=float)
            if len(pts) > 2 and np.allclose(pts[0], pts[-1]):
                pts = pts[:-1]
            polygons.append(pts)
            ids.append(int(marker.id))
        if t is not None:
            self.outline_times.append(t)
            self.outlines.append((polygons, ids))

    def __bool__(self) -> bool:
        """Return whether any obstacle-state table was recorded."""
        return bool(self.states)

    def frame(self, t: float, points: np.ndarray, max_dt: float = 0.1
              ) -> GroundTruthFrame | None:
        """Return closed_loop's ``GroundTruthFrame`` nearest to ``t``, None when too far."""
        k = int(np.argmin(np.abs(np.asarray(self.state_times) - t)))
        if abs(self.state_times[k] - t) > max_dt:
            return None
        states = self.states[k]
        polygons: list[np.ndarray] = []
        owners = np.zeros(0, dtype=np.int64)
        if self.outlines:
            j = int(np.argmin(np.abs(np.asarray(self.outline_times) - t)))
            if abs(self.outline_times[j] - t) <= max_dt:
                ids = [int(i) for i in states[:, 0]]
                pairs = [(p, ids.index(i)) for p, i in zip(*self.outlines[j]) if i in ids]
                polygons = [p for p, _ in pairs]
                owners = np.asarray([o for _, o in pairs], dtype=np.int64)
        if polygons:
            owner_of_point = assign_points_to_polygons(points, polygons)
            point_obstacle = np.where(owner_of_point >= 0, owners[np.maximum(owner_of_point, 0)],
                                      -1)
        else:
            point_obstacle = np.full(len(points), -1, dtype=np.int64)
        area = float(sum(polygon_area(p) for p in polygons))
        return GroundTruthFrame(polygons, owners, states, point_obstacle, area)
