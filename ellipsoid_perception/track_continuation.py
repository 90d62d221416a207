"""
Join the piece of a thin tracked surface that an occluder's shadow cut off (issue 16).

A laser sees a wall or a bar only where nothing nearer hides it. When an obstacle passes in
front, the visible part of the wall shrinks on one side of the shadow and a new piece appears on
the other side: outside the track's ellipse (which follows the visible part) and away from the
track's last points, so neither the track-guided grouping
(:func:`~ellipsoid_perception.segmentation.track_groups_and_tips`) nor the point overlap
reaches it, and it started a new track: an id switch (``extra-piece`` in ``python -m
ellipsoid_tools.tracking_switches``). The same happens to an arm of a rotating plus behind its
other arm.

A segment that no track owns is a *continuation* of a thin slow track (``r1 <=
max_track_r1_m``, ``r2 >= 3 r1``, slower than ``max_track_speed_mps``: a moving or turning
bar's predicted line is not where its pieces are) when

- every one of its points lies within ``r1 + line_tolerance_m`` of the track's major axis
  (the same line, not a person 0.25 m in front of the wall: that is farther than 0.1 m),
- its centre lies beyond the end of the track's ellipse and its nearest point at most
  ``max_gap_m`` past that end, and
- the beams do not see through the gap: at each sample along the line across it this frame
  has a return at the same bearing (within 0.75 of a beam spacing) no farther than the line
  plus ``_SEEN_THROUGH_M`` (the occluder's shadow, or the surface itself at the gap's ends).
  A gap the beams see through (a doorway, a person standing at the end of the wall, the space
  beyond a bar's end) is empty, and the piece stays apart.

The piece then joins the track's group and its points the nearest cluster of that group (as a
tip does), so the track's one ellipse spans the shadow along its own line.
"""
from __future__ import annotations

from dataclasses import dataclass

from ellipsoid_common.config_io import describe
from ellipsoid_common.ellipse import Ellipse
import numpy as np

_SEEN_THROUGH_M = 0.1       # [m] a return this much beyond the line saw through it
_SAMPLE_STEP_M = 0.05       # [m] between samples along a gap
_MAX_SAMPLES = 200          # samples per gap at most
_ELONGATION = 3.0           # a thin track has r2 >= this x r1
_BEARING_SHARE = 0.75       # a return within this share of a beam spacing is at the bearing


@dataclass
class ContinuationConfig:
    """Shadow continuations of thin tracks (``segmentation.continuation``); off by default."""

    max_gap_m: float = describe(
        0.0, 'A segment of no track on the major axis of a thin track (a wall, a bar), '
             'beyond the end of its predicted ellipse by at most this [m] with no beam seeing '
             'through the gap between (a nearer return at every bearing: a shadow), is a piece '
             'of that track (an occluder cut it off) and joins its cluster; 0 = off',
        low=0.0, high=20.0)
    max_track_r1_m: float = describe(
        0.2, 'max_gap_m: only a track with a minor semi-axis of at most this [m] (and r2 >= 3 '
             'r1) is thin enough to continue along its line', above=0.0, high=5.0)
    max_track_speed_mps: float = describe(
        0.5, 'max_gap_m: only a track slower than this [m/s] continues (a wall, a parked '
             "object): a moving or turning bar's predicted line is not where its pieces are",
        above=0.0, high=100.0)
    line_tolerance_m: float = describe(
        0.1, "max_gap_m: a continuation's points are within the track's r1 + this [m] of its "
             'major axis (a person 0.25 m before a wall is not on it)', above=0.0, high=1.0)


def continuation_owners(points: np.ndarray, segments: np.ndarray, candidates: np.ndarray,
                        predicted: list[Ellipse], sensor_xy: np.ndarray | None,
                        spacing_rad: float, config: ContinuationConfig,
                        speeds_mps: np.ndarray | None = None) -> np.ndarray:
    """
    Return the track (index into ``predicted``) each candidate segment continues, or -1.

    :param points: the frame's ``(n, 2)`` points [m].
    :param segments: ``(n,)`` segment labels ``0..S-1``.
    :param candidates: ``(S,)`` True for the segments that may join (owned by no track).
    :param predicted: the tracks' ellipses carried to this frame.
    :param sensor_xy: ``(2,)`` sensor position [m] (None: nothing is a continuation).
    :param spacing_rad: the angle between beams [rad].
    :param speeds_mps: each predicted track's speed [m/s] (None: all count as slow).
    """
    count = candidates.size
    owner = np.full(count, -1, dtype=np.int64)
    slow = np.ones(len(predicted), dtype=bool) if speeds_mps is None else \
        np.asarray(speeds_mps) <= config.max_track_speed_mps
    thin = [k for k, e in enumerate(predicted)
            if slow[k] and e.r1 <= config.max_track_r1_m and e.r2 >= _ELONGATION * e.r1]
    if config.max_gap_m <= 0.0 or sensor_xy is None or not thin or not candidates.any():
        return owner
    sensor_xy = np.asarray(sensor_xy, dtype=float).reshape(2)
    offsets = points - sensor_xy
    returns = _Returns(np.arctan2(offsets[:, 1], offsets[:, 0]),
                       np.linalg.norm(offsets, axis=1), _BEARING_SHARE * spacing_rad)
    for segment in np.flatnonzero(candidates):
        piece = points[segments == segment]
        gaps = [_gap_along(piece, predicted[k], config) for k in thin]
        for rank in np.argsort(gaps):
            if not np.isfinite(gaps[rank]):
                break
            if not returns.sees_through(_gap_samples(piece, predicted[thin[rank]]), sensor_xy):
                owner[segment] = thin[rank]
                break
    return owner


def _axes(ellipse: Ellipse) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the centre, the unit major-axis direction and the unit minor-axis direction."""
    return ellipse.center, *ellipse.rotation.T


def _gap_along(piece: np.ndarray, ellipse: Ellipse, config: ContinuationConfig) -> float:
    """
    Return the gap [m] from the ellipse's end to the piece along its axis (inf: no continuation).

    Finite only for a piece on the axis (``r1 + line_tolerance_m``) whose centre is past the
    end and whose near end is at most ``max_gap_m`` past it (a gap below 0: they overlap).
    """
    centre, along, across = _axes(ellipse)
    a = (piece - centre) @ along
    if np.max(np.abs((piece - centre) @ across)) > ellipse.r1 + config.line_tolerance_m:
        return np.inf
    side = 1.0 if np.mean(a) >= 0.0 else -1.0
    if side * np.mean(a) <= ellipse.r2:
        return np.inf
    gap = float(np.min(side * a)) - ellipse.r2
    return gap if gap <= config.max_gap_m else np.inf


def _gap_samples(piece: np.ndarray, ellipse: Ellipse) -> np.ndarray:
    """Return points [m] along the axis from the ellipse's end to the piece's near end."""
    centre, along, _ = _axes(ellipse)
    a = (piece - centre) @ along
    side = 1.0 if np.mean(a) >= 0.0 else -1.0
    start, stop = ellipse.r2, float(np.min(side * a))
    if stop <= start:
        return np.empty((0, 2))
    count = min(_MAX_SAMPLES, int(np.ceil((stop - start) / _SAMPLE_STEP_M)) + 1)
    return centre + side * np.linspace(start, stop, count)[:, None] * along


class _Returns:
    """The frame's returns by bearing: did a beam pass through a point, or end before it."""

    def __init__(self, bearings: np.ndarray, ranges: np.ndarray, half_width_rad: float
                 ) -> None:
        order = np.argsort(bearings)
        self._bearings, self._ranges = bearings[order], ranges[order]
        self._half_width = half_width_rad

    def sees_through(self, samples: np.ndarray, sensor_xy: np.ndarray) -> bool:
        """
        Tell whether a beam saw through any sample: no return at its bearing this near.

        A sample is not seen through when a return at its bearing is nearer than it plus
        ``_SEEN_THROUGH_M`` (the surface itself, or something in front of it).
        """
        if samples.shape[0] == 0:
            return False
        offsets = samples - sensor_xy
        bearing = np.arctan2(offsets[:, 1], offsets[:, 0])
        limit = np.linalg.norm(offsets, axis=1) + _SEEN_THROUGH_M
        low = np.searchsorted(self._bearings, bearing - self._half_width, side='left')
        high = np.searchsorted(self._bearings, bearing + self._half_width, side='right')
        for lo, hi, far in zip(low, high, limit):
            if hi <= lo or np.min(self._ranges[lo:hi]) > far:
                return True
        return False
