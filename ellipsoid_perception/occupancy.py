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
  unhit for ``max_gap_s`` (it may be in a shadow: nobody knows it is still occupied), or is
  seen free (carved) in ``streak_free_frames`` frames since its last hit (a spinning body's
  arms hit a cell now and then and leave it free between), or is carved down to log-odds
  <= 0. The streak, not the log-odds, is the time constant: the log-odds saturate after a few
  hits, so a person standing still for a second would look like a wall; a streak of
  ``static_after_s`` (2 s) is longer than such a pause.

:class:`StaticEvidence` turns the points' evidence into a per-track decision: a track whose
points (those inside its ellipse) are mostly static evidence (``static_share``; once static,
``keep_share`` keeps it so), with few on free cells (``moving_veto_share``), is static. Its
velocity is held at zero with a small covariance in the tracker
(``Tracker.set_velocity_uncertainty``) and its row carries ``static = 1``; a track that stops
being static gets a wide velocity covariance back so it picks up its motion within a few
frames. Only the linear velocity is held: a body spinning about a fixed centre (Map-5's pluses)
keeps its cells occupied too, and its omega is the filter's.

Beams are sampled every ``0.75 * cell_m`` along their length (a vectorised ray march: every
beam of a frame in one numpy pass, ~1 ms for 360 beams in a 16 m x 8 m room), which visits
every cell a beam crosses but for corners it clips.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Protocol, Sequence

from ellipsoid_common.config_io import describe
from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
import numpy as np

_STEP_PER_CELL = 0.75       # beam samples per cell side (< 1: no cell skipped along a beam)
_SCROLL_SHARE = 0.125       # recentre when the sensor is this share of the extent off centre
_INSIDE_LEVEL = 1.0 + 1e-9  # a point belongs to a track when its level is <= this


@dataclass
class EvidenceConfig:
    """
    Static/dynamic evidence from the beams: an occupancy grid in the fixed frame.

    Each frame carves the cells from the sensor origin to each hit (free) and marks the hit
    cell (occupied); see :mod:`ellipsoid_perception.occupancy`. A track whose points lie on
    cells occupied without a break for ``static_after_s`` is reported static (velocity zero).
    Needs the sensor origin per frame; without it (or disabled) nothing changes.
    """

    enabled: bool = describe(
        False, 'Keep an occupancy grid along the beams and report tracks on long-occupied '
        'cells as static (vx = vy = 0, small covariance, the static column 1); needs the '
        'sensor origin per frame (a laser: the frame pose)')
    cell_m: float = describe(0.1, 'Grid cell side [m]', above=0.0, high=1.0)
    extent_m: float = describe(
        24.0, 'Side of the square grid kept around the sensor [m] (it scrolls with the '
        'robot; hits beyond it give no evidence)', above=0.0, high=200.0)
    hit_log_odds: float = describe(0.85, 'Log-odds added to a hit cell per frame', above=0.0)
    free_log_odds: float = describe(0.4, 'Log-odds taken from a carved cell per frame',
                                    above=0.0)
    log_odds_max: float = describe(3.5, 'Upper clamp of a cell log-odds', above=0.0)
    log_odds_min: float = describe(-2.0, 'Lower clamp of a cell log-odds', below=0.0)
    free_threshold: float = describe(
        -1.0, 'A point whose cell had log-odds <= this before the frame lies where beams '
        'passed freely: moving evidence', below=0.0)
    carve_margin_m: float = describe(
        0.3, 'Carving stops this short of the hit [m] (range noise and grazing beams must '
        'not free the surface cells)', low=0.0)
    max_gap_s: float = describe(
        1.0, 'An occupied streak of a cell ends when it goes unhit this long [s] (a cell '
        'left in a shadow is not known to stay occupied)', above=0.0)
    streak_free_frames: int = describe(
        2, 'An occupied streak also ends when the cell is seen free (a beam through it) in '
        'this many frames since its last hit: the arms of a spinning obstacle hit a cell now '
        'and then and leave it free between; one grazing beam through a wall cell does not',
        low=1)
    streak_hit_share: float = describe(
        0.3, 'A streak is static evidence only if its cell was hit in at least this share of '
        'the frames since the streak began (0: any): the arms of a body spinning in place '
        're-hit its cells now and then, a wall is hit nearly every frame', low=0.0, high=1.0)
    static_after_s: float = describe(
        2.0, 'A cell is static evidence after this long occupied without a break [s]: longer '
        'than a moving obstacle stands still for a moment (a person who stops for 1 s stays '
        'moving: test/test_occupancy.py)', above=0.0)
    neighbour_cells: int = describe(
        1, 'Cells around a point also looked at for static evidence (0: its own cell; 1: the '
        '3 x 3 block): static if any is long-occupied (sparse beams hit a wall in different '
        'cells each frame)', low=0, high=3)
    static_share: float = describe(
        0.6, "Share of a track's points that must be static evidence for the track to be "
        'static', above=0.0, high=1.0)
    keep_share: float = describe(
        0.3, 'A static track stays static while this share of its points is static evidence '
        '(hysteresis: sparse beams make the share flicker, and each release widens the '
        'velocity covariance)', above=0.0, high=1.0)
    moving_veto_share: float = describe(
        0.1, 'A track with more than this share of its points on free cells is never static',
        low=0.0, high=1.0)
    min_points: int = describe(3, 'Fewest points of a track for a static decision', low=1)
    static_velocity_std: float = describe(
        0.02, 'Velocity std of a static track [m/s] (its velocity is set to zero)', above=0.0)
    release_velocity_std: float = describe(
        1.0, 'Velocity std given back to a track that stops being static [m/s], so its '
        'filter picks its motion up within a few frames', above=0.0)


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
        cells = self.size * self.size          # flat arrays, row-major (x index, y index)
        self.log_odds = np.zeros(cells, dtype=np.float32)
        self.streak_start = np.full(cells, np.nan)   # [s] first hit of the current streak
        self.last_hit = np.full(cells, -np.inf)      # [s] last frame the cell was hit
        self.carved_since_hit = np.zeros(cells, dtype=np.int16)   # frames seen free since
        self.streak_frames = np.zeros(cells, dtype=np.int64)   # frame index the streak began
        self.streak_hits = np.zeros(cells, dtype=np.int64)     # frames hit in the streak
        self.frames = 0                                        # frames added so far
        self.corner: np.ndarray | None = None        # global cell index of cell (0, 0)
        self._mark = np.zeros(cells, dtype=bool)     # scratch: cells a frame's beams crossed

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
        self._add_frame(origin, points, stamp)
        return evidence

    def classify(self, points: np.ndarray, stamp: float) -> PointEvidence:
        """Return the static/moving evidence of ``points`` in the grid as it is now."""
        cfg = self.config
        rows, cols, inside = self._indices(points)
        reach = np.arange(-cfg.neighbour_cells, cfg.neighbour_cells + 1)
        near_rows = np.clip(rows[:, None, None] + reach[None, :, None], 0, self.size - 1)
        near_cols = np.clip(cols[:, None, None] + reach[None, None, :], 0, self.size - 1)
        near = (near_rows * self.size + near_cols).reshape(len(points), reach.size ** 2)
        frames = self.frames - self.streak_frames[near]      # frames since the streak began
        with np.errstate(invalid='ignore'):   # a NaN streak start: no streak
            long_occupied = ((stamp - self.last_hit[near] <= cfg.max_gap_s)
                             & (stamp - self.streak_start[near] >= cfg.static_after_s)
                             & (self.streak_hits[near] >= cfg.streak_hit_share * frames))
        static = np.any(long_occupied, axis=1) & inside
        moving = (self.log_odds[rows * self.size + cols] <= cfg.free_threshold) & inside
        return PointEvidence(static, moving)

    # ------------------------------------------------------------------ cells
    def _indices(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the (x, y) cell index of each point and whether it is inside the grid."""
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
        """Move the cells' contents by ``-by`` cells (the grid follows the robot)."""
        n = self.size
        src_i, dst_i = _overlap(int(by[0]), n)
        src_j, dst_j = _overlap(int(by[1]), n)
        for name, fill in (('log_odds', 0.0), ('streak_start', np.nan),
                           ('last_hit', -np.inf), ('carved_since_hit', 0),
                           ('streak_frames', 0), ('streak_hits', 0)):
            old = getattr(self, name).reshape(n, n)
            new = np.full_like(old, fill)
            if src_i.start < src_i.stop and src_j.start < src_j.stop:
                new[dst_i, dst_j] = old[src_i, src_j]
            setattr(self, name, new.reshape(-1))

    def _add_frame(self, origin: np.ndarray, points: np.ndarray, stamp: float) -> None:
        """Add the frame: free along each beam, occupied at each hit, once per cell."""
        cfg = self.config
        rows, cols, inside = self._indices(points)
        hit = np.unique(rows[inside] * self.size + cols[inside])
        mark = self._mark
        mark[self._beam_cells(origin, points)] = True
        mark[hit] = False                      # a hit this frame wins over a beam through it
        free = np.flatnonzero(mark)
        mark[free] = False
        carved = np.maximum(self.log_odds[free] - cfg.free_log_odds, cfg.log_odds_min)
        self.log_odds[free] = carved
        since = np.minimum(self.carved_since_hit[free] + 1, np.iinfo(np.int16).max)
        self.carved_since_hit[free] = since
        ended = (carved <= 0.0) | (since >= cfg.streak_free_frames)   # seen free: no streak
        self.streak_start[free[ended]] = np.nan
        self.log_odds[hit] = np.minimum(self.log_odds[hit] + cfg.hit_log_odds,
                                        cfg.log_odds_max)
        renewed = np.isnan(self.streak_start[hit]) | (stamp - self.last_hit[hit]
                                                      > cfg.max_gap_s)
        self.streak_start[hit[renewed]] = stamp
        self.streak_frames[hit[renewed]] = self.frames
        self.streak_hits[hit[renewed]] = 0
        self.streak_hits[hit] += 1
        self.last_hit[hit] = stamp
        self.carved_since_hit[hit] = 0
        self.frames += 1

    def _beam_cells(self, origin: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Return the flat indices of the grid cells the beams cross (with repeats)."""
        cfg = self.config
        start = (origin / cfg.cell_m - self.corner).astype(np.float32)     # [cells]
        ray = (points / cfg.cell_m - self.corner).astype(np.float32) - start
        length = np.hypot(ray[:, 0], ray[:, 1])
        carved = length - np.float32(cfg.carve_margin_m / cfg.cell_m)
        counts = np.ceil(np.maximum(carved, 0.0) / _STEP_PER_CELL).astype(np.int64)
        total = int(counts.sum())
        if total == 0:
            return np.empty(0, dtype=np.int64)
        safe = np.maximum(length, np.float32(1e-6))
        first = np.cumsum(counts) - counts
        along = (np.arange(total, dtype=np.float32)
                 - np.repeat(first, counts).astype(np.float32)) * np.float32(_STEP_PER_CELL)
        x = start[0] + np.repeat(ray[:, 0] / safe, counts) * along
        y = start[1] + np.repeat(ray[:, 1] / safe, counts) * along
        inside = (x >= 0.0) & (x < self.size) & (y >= 0.0) & (y < self.size)
        return x[inside].astype(np.int64) * self.size + y[inside].astype(np.int64)


def _overlap(shift: int, n: int) -> tuple[slice, slice]:
    """Return (source, destination) slices of one axis moved by ``-shift`` cells."""
    if shift >= 0:
        return slice(min(shift, n), n), slice(0, max(n - shift, 0))
    return slice(0, max(n + shift, 0)), slice(min(-shift, n), n)


class VelocityHolder(Protocol):
    """What :class:`StaticEvidence` needs of a tracker (``tracking.Tracker`` is one)."""

    def set_velocity_uncertainty(self, track_ids: Sequence[int], velocity_std: float,
                                 zero: bool) -> None:
        """Set the named tracks' (vx, vy) covariance (and them to 0 if ``zero``)."""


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
        """
        Return the ids of the tracks whose points inside their ellipse are static.

        ``static_share`` of the points must be static evidence to become static,
        ``keep_share`` to stay static, and at most ``moving_veto_share`` moving evidence.
        """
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
            needed = cfg.keep_share if track.id in self._static_ids else cfg.static_share
            if static >= needed and moving <= cfg.moving_veto_share:
                found.add(track.id)
        return found

    def apply(self, tracks: Sequence[Track], points: np.ndarray, evidence: PointEvidence,
              tracker: VelocityHolder) -> list[Track]:
        """
        Hold the static tracks' velocities at zero, release the others; return the rows.

        Static rows get ``vx = vy = 0``, variances ``static_velocity_std^2`` and
        ``static = 1``; omega stays the filter's (a body spinning in place keeps its cells).
        """
        cfg = self.config
        static = self.static_ids(tracks, points, evidence)
        released = sorted(self._static_ids - static)
        if released:
            tracker.set_velocity_uncertainty(released, cfg.release_velocity_std, zero=False)
        if static:
            tracker.set_velocity_uncertainty(sorted(static), cfg.static_velocity_std,
                                             zero=True)
        self._static_ids = static
        variance = cfg.static_velocity_std ** 2
        return [replace(t, vx=0.0, vy=0.0, var_vx=variance, var_vy=variance, static=1)
                if t.id in static else t for t in tracks]
