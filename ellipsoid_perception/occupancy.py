"""
Static/dynamic evidence from the beams: a log-odds occupancy grid in the fixed frame.

A laser frame says more than where its hits are: every beam also crossed free space from the
sensor to its hit. :class:`OccupancyGrid` keeps that in a square grid of fixed extent around
the sensor (it scrolls with the robot), in the fixed frame, so the robot's own motion does not
move the cells: per frame each cell a beam crossed loses ``free_log_odds`` (carving stops
``carve_margin_m`` short of the hit) and each hit cell gains ``hit_log_odds``, once per frame
whatever the number of beams, clamped to ``[log_odds_min, log_odds_max]``.

Each point of a frame is classified against the grid as it was before the frame:

- **moving** evidence: its cell had log-odds <= ``free_threshold`` (beams passed freely there
  in several frames more than they hit it: something moved in);
- **static** evidence: its cell (or a neighbour) has been occupied without a break for at least
  ``static_after_s``. A cell's occupied streak starts at a hit and ends when the cell goes
  unhit for ``max_gap_s`` (it may be in a shadow: nobody knows it is still occupied) or is
  carved down to log-odds <= 0. The streak, not the log-odds, is the time constant: the
  log-odds saturate after a few hits, so a person standing still for a second would look like
  a wall; a streak of ``static_after_s`` (3 s) is longer than such a pause.

:class:`StaticEvidence` turns the points' evidence into a per-track decision: a track whose
points (those inside its ellipse) are mostly static evidence (``static_share``), with few on
free cells (``moving_veto_share``), is static. Its velocity is held at zero with a small
covariance in the tracker (``Tracker.set_velocity_uncertainty``) and its row carries
``static = 1``; a track that stops being static gets a wide velocity covariance back so it
picks up its motion within a few frames.

Beams are sampled every ``0.75 * cell_m`` along their length (a vectorised ray march: every
beam of a frame in one numpy pass, ~0.5 ms for 360 beams at 10 m), which visits every cell a
beam crosses but for corners it clips.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Protocol, Sequence

from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
from ellipsoid_perception.config import EvidenceConfig
import numpy as np

_STEP_PER_CELL = 0.75       # beam samples per cell side (< 1: no cell skipped along a beam)
_SCROLL_SHARE = 0.125       # recentre when the sensor is this share of the extent off centre
_INSIDE_LEVEL = 1.0 + 1e-9  # a point belongs to a track when its level is <= this


@dataclass
class PointEvidence:
    """What the grid said about each point of one frame, before the frame was added."""

    static: np.ndarray   # (n,) bool: on a cell occupied without a break >= static_after_s
    moving: np.ndarray   # (n,) bool: on free cells (beams passed there before)


class OccupancyGrid:
    """
    The scrolling log-odds grid of :mod:`ellipsoid_perception.occupancy`.

    :param config: the evidence parameters (``cell_m``, ``extent_m``, the log-odds, times).
    """

    def __init__(self, config: EvidenceConfig) -> None:
        self.config = config
        self.size = max(4, int(math.ceil(config.extent_m / config.cell_m)))
        self.reset()

    def reset(self) -> None:
        """Forget every cell (a time jump: the stamps in the cells mean nothing now)."""
        n = self.size
        self.log_odds = np.zeros((n, n), dtype=np.float32)
        self.streak_start = np.full((n, n), np.nan)   # [s] first hit of the current streak
        self.last_hit = np.full((n, n), -np.inf)      # [s] last frame the cell was hit
        self.corner: np.ndarray | None = None         # global cell index of array [0, 0]

    # ------------------------------------------------------------------ frame
    def observe(self, origin_xy: Sequence[float], points: np.ndarray, stamp: float
                ) -> PointEvidence:
        """
        Classify ``points`` against the grid, then add the frame's beams to it.

        :param origin_xy: the sensor origin [m] in the fixed frame at ``stamp``.
        :param points: (n, 2) hits [m] in the fixed frame (each one beam from the origin).
        :param stamp: the frame stamp [s].
        """
        origin = np.asarray(origin_xy, dtype=float)[:2]
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        self._follow(origin)
        evidence = self.classify(points, stamp)
        self._carve(origin, points, stamp)
        return evidence

    def classify(self, points: np.ndarray, stamp: float) -> PointEvidence:
        """Return the static/moving evidence of ``points`` in the grid as it is now."""
        cfg = self.config
        unhit_s = stamp - self.last_hit
        streak_s = np.where(unhit_s <= cfg.max_gap_s, stamp - self.streak_start, 0.0)
        long_occupied = np.nan_to_num(streak_s, nan=0.0) >= cfg.static_after_s
        free = self.log_odds <= cfg.free_threshold
        static = np.zeros(len(points), dtype=bool)
        rows, cols, inside = self._indices(points)
        moving = free[rows, cols]
        reach = cfg.neighbour_cells
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                r = np.clip(rows + di, 0, self.size - 1)
                c = np.clip(cols + dj, 0, self.size - 1)
                static |= long_occupied[r, c]
        return PointEvidence(static & inside, moving & inside)

    # ------------------------------------------------------------------ cells
    def _indices(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return array (row, col) of each point's cell and whether it is inside the grid."""
        cells = np.floor(points / self.config.cell_m).astype(np.int64) - self.corner
        inside = np.all((cells >= 0) & (cells < self.size), axis=1)
        cells = np.clip(cells, 0, self.size - 1)
        return cells[:, 0], cells[:, 1], inside

    def _follow(self, origin: np.ndarray) -> None:
        """Place the grid around the sensor: at the first frame, then when it strays."""
        centre_cell = np.floor(origin / self.config.cell_m).astype(np.int64)
        wanted = centre_cell - self.size // 2
        if self.corner is None:
            self.corner = wanted
            return
        if np.max(np.abs(wanted - self.corner)) > _SCROLL_SHARE * self.size:
            self._shift(wanted - self.corner)
            self.corner = wanted

    def _shift(self, by: np.ndarray) -> None:
        """Move the arrays' contents by ``-by`` cells (the grid follows the robot)."""
        n = self.size
        di, dj = int(by[0]), int(by[1])
        src_i, dst_i = _overlap(di, n)
        src_j, dst_j = _overlap(dj, n)
        for name, fill in (('log_odds', 0.0), ('streak_start', np.nan),
                           ('last_hit', -np.inf)):
            old = getattr(self, name)
            new = np.full_like(old, fill)
            if src_i.start < src_i.stop and src_j.start < src_j.stop:
                new[dst_i, dst_j] = old[src_i, src_j]
            setattr(self, name, new)

    def _carve(self, origin: np.ndarray, points: np.ndarray, stamp: float) -> None:
        """Add the frame: free along each beam, occupied at each hit, once per cell."""
        cfg = self.config
        n_cells = self.size * self.size
        free = np.zeros(n_cells, dtype=bool)
        free_flat = self._beam_cells(origin, points)
        free[free_flat] = True
        rows, cols, inside = self._indices(points)
        hit = np.zeros(n_cells, dtype=bool)
        hit[rows[inside] * self.size + cols[inside]] = True
        free &= ~hit
        log_odds = self.log_odds.reshape(-1)
        log_odds[free] -= cfg.free_log_odds
        log_odds[hit] += cfg.hit_log_odds
        np.clip(log_odds, cfg.log_odds_min, cfg.log_odds_max, out=log_odds)
        streak = self.streak_start.reshape(-1)
        last = self.last_hit.reshape(-1)
        streak[free & (log_odds <= 0.0)] = np.nan
        renewed = hit & (np.isnan(streak) | (stamp - last > cfg.max_gap_s))
        streak[renewed] = stamp
        last[hit] = stamp

    def _beam_cells(self, origin: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Return the flat indices of the grid cells the beams cross (with repeats)."""
        cfg = self.config
        ray = points - origin
        length = np.hypot(ray[:, 0], ray[:, 1])
        carved = length - cfg.carve_margin_m
        step = _STEP_PER_CELL * cfg.cell_m
        counts = np.where(carved > 0.0, np.ceil(carved / step), 0).astype(np.int64)
        total = int(counts.sum())
        if total == 0:
            return np.empty(0, dtype=np.int64)
        beam = np.repeat(np.arange(len(points)), counts)
        first = np.cumsum(counts) - counts
        along = (np.arange(total) - first[beam]) * step      # [m] from the origin
        unit = ray[beam] / length[beam, None]
        samples = origin + unit * along[:, None]
        cells = np.floor(samples / cfg.cell_m).astype(np.int64) - self.corner
        inside = np.all((cells >= 0) & (cells < self.size), axis=1)
        return cells[inside, 0] * self.size + cells[inside, 1]


def _overlap(shift: int, n: int) -> tuple[slice, slice]:
    """Return (source, destination) slices of one axis moved by ``-shift`` cells."""
    if shift >= 0:
        return slice(min(shift, n), n), slice(0, max(n - shift, 0))
    return slice(0, max(n + shift, 0)), slice(min(-shift, n), n)


class VelocityHolder(Protocol):
    """What :class:`StaticEvidence` needs of a tracker (``tracking.Tracker`` is one)."""

    def set_velocity_uncertainty(self, track_ids: Sequence[int], velocity_std: float,
                                 omega_std: float, zero: bool) -> None:
        """Set the named tracks' velocity covariance (and the velocity to 0 if ``zero``)."""


class StaticEvidence:
    """
    The grid plus the per-track static decision of :mod:`ellipsoid_perception.occupancy`.

    :param config: the evidence parameters.
    """

    def __init__(self, config: EvidenceConfig) -> None:
        self.config = config
        self.grid = OccupancyGrid(config)
        self._static_ids: set[int] = set()
        self.last_static_points = 0   # points of the last frame that were static evidence
        self.last_moving_points = 0   # ... and moving evidence

    def reset(self) -> None:
        """Forget the grid and which tracks were static."""
        self.grid.reset()
        self._static_ids = set()

    def observe(self, origin_xy: Sequence[float], points: np.ndarray, stamp: float
                ) -> PointEvidence:
        """Classify the frame's points and add its beams (see :meth:`OccupancyGrid.observe`)."""
        evidence = self.grid.observe(origin_xy, points, stamp)
        self.last_static_points = int(np.count_nonzero(evidence.static))
        self.last_moving_points = int(np.count_nonzero(evidence.moving))
        return evidence

    def static_ids(self, tracks: Sequence[Track], points: np.ndarray,
                   evidence: PointEvidence) -> set[int]:
        """Return the ids of the tracks whose points inside their ellipse are static."""
        cfg = self.config
        found = set()
        for track in tracks:
            inside = ellipse_level(points[:, 0], points[:, 1], track.cx, track.cy, track.r1,
                                   track.r2, track.theta) <= _INSIDE_LEVEL
            count = int(np.count_nonzero(inside))
            if count < cfg.min_points:
                continue
            static = np.count_nonzero(evidence.static[inside]) / count
            moving = np.count_nonzero(evidence.moving[inside]) / count
            if static >= cfg.static_share and moving <= cfg.moving_veto_share:
                found.add(track.id)
        return found

    def apply(self, tracks: Sequence[Track], points: np.ndarray, evidence: PointEvidence,
              tracker: VelocityHolder) -> list[Track]:
        """
        Hold the static tracks' velocities at zero, release the others; return the rows.

        Static rows get zero velocities, the static variances and ``static = 1``.
        """
        cfg = self.config
        static = self.static_ids(tracks, points, evidence)
        released = sorted(self._static_ids - static)
        if released:
            tracker.set_velocity_uncertainty(released, cfg.release_velocity_std,
                                             cfg.release_omega_std, zero=False)
        if static:
            tracker.set_velocity_uncertainty(sorted(static), cfg.static_velocity_std,
                                             cfg.static_omega_std, zero=True)
        self._static_ids = static
        v_var, w_var = cfg.static_velocity_std ** 2, cfg.static_omega_std ** 2
        return [replace(t, vx=0.0, vy=0.0, omega=0.0, var_vx=v_var, var_vy=v_var,
                        var_omega=w_var, static=1) if t.id in static else t for t in tracks]
