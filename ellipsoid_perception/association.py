"""
Association and track-management rules of a laser's tracks (issue 16), beside the feature match.

:class:`~ellipsoid_perception.tracking.Tracker` matches each frame's ellipses to its tracks one
to one; with ``motion_source='points'`` a measurement lying on a track's last points (their
``overlap``) matches it at a cost that falls to zero as the overlap grows. Four rules refine that,
all off by default (``config/perception.yaml`` unchanged), measured on ``bench tracking``:

- **Point fit** (``fit_weight``): when several tracks' points hold ALL of a measurement's
  points (a mover passing a wall piece that it hid a moment ago: both overlaps are 1, both
  costs 0, and the assignment took the mover's track, whose id then moved onto the wall), the
  mean distance of the measurement's points to each track's carried points is added to those
  pairs' cost, so the track the points lie ON wins the tie, not merely one they lie near.
  Only such contested measurements (:func:`contested`): added to every sharing pair, the fit
  flipped close calls of one track between the two legs of a 5 m/s L at 5 Hz (both legs held
  by its points) and doubled the maps' v RMSE there.
- **Static coast** (``static_coast_s``): a track the beams' evidence held static at its last
  measurement (:mod:`ellipsoid_perception.occupancy`) may be hidden for longer than
  ``max_coast_s`` and still be found where it was: a wall behind a passing obstacle for
  1.2-2 s lost its id and came back new. Its prediction does not move. Keyed on speed
  instead (slower than 0.3 m/s for 5 frames; also with |omega| <= 0.3 rad/s, the same) it
  kept more ids (random seeds 0-5, 20 Hz switches per part per 100 frames 0.98 -> 0.83) but
  raised the 5 Hz omega RMSE 0.65 -> 0.79 rad/s and extra tracks per frame 0.34 -> 0.43
  (not analysed).
- **Re-identification** (``reacquire_speed_mps``, :func:`reacquired`): the tracks and
  measurements the assignment left over get a second assignment within a gate that grows
  with each track's unseen time (capped by ``reacquire_max_extra``, only for tracks unseen
  at most ``reacquire_max_unseen_s``). At 5 Hz a piece of a spinning plus or of a partly
  hidden box that coasted 0.4-0.6 s came back 2.0-2.6 (feature distance) from its
  prediction (its centre turns with the body, its filter predicts a line) and started a new
  id beside its still coasting track (``tracking_switches``, sim maps at 5 Hz: 11 of 24
  switches had such a track). The re-identified track's velocity restarts
  (``reacquire_velocity``): its prediction missed, so its velocity is no evidence.
- **Absorbed pieces** (``absorb_min_share``, ``absorb_max_growth_m``): a measurement left
  over that lies on the carried points of a track matched this frame, in the same segment, is
  a piece of that track's object the clustering cut off (the far bar of a plus cut in two by
  the near one): its points join that track's measurement instead of starting a track
  (:mod:`ellipsoid_perception.absorption`, which does the joining; the rule's fields are here
  as the config imports this module).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from ellipsoid_common.config_io import describe
from ellipsoid_perception.nearest import NearestPoints
import numpy as np
from scipy.optimize import linear_sum_assignment

FULL_OVERLAP = 1.0 - 1e-9   # every point of the measurement near the track's points
_NO_MATCH = 1e9             # cost of a pair outside the gate (never chosen)
REACQUIRE_VELOCITY = ('variance', 'zero', 'keep')


@dataclass
class AssociationConfig:
    """The tracker's association refinements (``tracker.association``); all off by default."""

    fit_weight: float = describe(
        0.0, "motion_source 'points': add this x the mean distance [m] of a measurement's "
             "points to a track's carried last points (each capped at registration_gate_m) "
             'to the cost of each pair whose overlap is full when two or more tracks hold all '
             'of that measurement (a tie at cost 0): the one it lies on wins; 0 = off',
        low=0.0, high=100.0)
    static_coast_s: float = describe(
        0.0, "Keep an unseen track this long [s] (past max_coast_s) when the beams' evidence "
             'held it static at its last measurement (evidence.enabled): a static obstacle '
             'hidden behind a passing one is found where it was; 0 = off', low=0.0, high=60.0)
    reacquire_speed_mps: float = describe(
        0.0, 'After the assignment, match each track it left unmatched to a measurement it '
             'left over when their cost is within match_gate + this x the time since the '
             "track's last measurement [m/s x s] (one more assignment of the left-overs): a "
             'piece of a spinning or partly hidden obstacle that coasted 0.4-0.8 s at 5 Hz '
             'comes back 2-3 m (feature distance) from its prediction, as at 20 Hz it comes '
             'back within the gate; never takes a measurement the assignment gave; 0 = off',
        low=0.0, high=20.0)
    reacquire_max_extra: float = describe(
        0.6, 'reacquire_speed_mps: the gate grows by at most this (feature distance [m]): a '
             'track unseen for a second came back 2.8-3.1 from its prediction on ANOTHER '
             'obstacle (sim maps 1 and 5), its own pieces within 2.6', low=0.0, high=10.0)
    reacquire_max_unseen_s: float = describe(
        0.0, 'reacquire_speed_mps: only a track unseen at most this long [s] is re-identified '
             '(a longer coast has a stale prediction, and max_coast_s keeps it matchable '
             'within match_gate); 0 = any', low=0.0, high=60.0)
    reacquire_velocity: str = describe(
        'variance', "reacquire_speed_mps: what a re-identified track's velocity keeps, its "
                    "prediction having missed by more than the gate: 'variance' (a new "
                    "track's velocity variance, the value kept: the next registration sets "
                    "it), 'zero' (also the value set to zero) or 'keep' (unchanged)",
        choices=REACQUIRE_VELOCITY)
    absorb_min_share: float = describe(
        0.0, "motion_source 'points': a measurement the assignment left over that has at "
             'least this share of its points near the carried last points of a track matched '
             "this frame (and lies in the same segment as that track's measurement, when the "
             "pipeline segments) is a piece of that track's object the clustering cut off: "
             "its points join the track's measurement (one covering ellipse, "
             'ellipsoid_perception/absorption.py) instead of starting a new track; 0 = off',
        low=0.0, high=1.0)
    absorb_max_growth_m: float = describe(
        0.5, 'absorb_min_share: a piece is absorbed only if the covering ellipse of the '
             "joined points exceeds neither of the track's last semi-axes by more than this "
             '[m]: the piece lies where the track already was, so its ellipse barely grows '
             '(a larger one would cover space the track never held)', low=0.0, high=10.0)


def shared_costs(cost: np.ndarray, overlap: np.ndarray, fit: np.ndarray | None,
                 gate: float, min_share: float) -> np.ndarray:
    """
    Return the (T, M) match costs with the point overlap (and fit) applied.

    A pair sharing at least ``min_share`` of the measurement's points costs
    ``(1 - overlap) x min(cost, gate)`` (+ ``fit``, already weighted, when given); any other
    pair keeps its feature distance ``cost``.
    """
    shared = overlap >= min_share
    with_overlap = (1.0 - overlap) * np.minimum(cost, gate)
    if fit is not None:
        with_overlap = with_overlap + fit
    return np.where(shared, with_overlap, cost)


def contested(overlap: np.ndarray) -> np.ndarray:
    """Return (T, M): full overlap, on a measurement that two or more tracks fully overlap."""
    full = overlap >= FULL_OVERLAP
    return full & (full.sum(axis=0) >= 2)[None, :]


def point_fit(carried: list[np.ndarray | None], point_sets: list[np.ndarray | None],
              shared: np.ndarray, cap_m: float, weight: float) -> np.ndarray:
    """
    Return ``weight`` x the mean capped nearest distance [m] of each shared pair, (T, M).

    :param carried: each track's last points moved by its prediction (None: none).
    :param point_sets: each measurement's points.
    :param shared: (T, M) the pairs to compute (others are 0).
    :param cap_m: a point farther than this from every carried point counts as this far.
    """
    fit = np.zeros(shared.shape)
    for row in np.flatnonzero(shared.any(axis=1)):
        points = carried[row]
        if points is None or points.shape[0] == 0:
            continue
        nearest = NearestPoints(points)
        for col in np.flatnonzero(shared[row]):
            meas = point_sets[col]
            if meas is None or meas.shape[0] == 0:
                continue
            distance, _ = nearest.query(meas, distance_upper_bound=cap_m)
            fit[row, col] = weight * float(np.mean(np.minimum(distance, cap_m)))
    return fit


def keeps_static(static: bool, unseen_s: float, config: AssociationConfig) -> bool:
    """
    Tell whether ``static_coast_s`` keeps an unseen track.

    :param static: the beams' evidence held the track static at its last measurement.
    :param unseen_s: time since that measurement [s].
    """
    return static and config.static_coast_s > 0.0 and unseen_s <= config.static_coast_s


def reacquired(cost: np.ndarray, pairs: list[tuple[int, int]], unseen_s: np.ndarray,
               gate: float, config: AssociationConfig) -> list[tuple[int, int]]:
    """
    Return more (track, measurement) pairs among those ``pairs`` left unmatched.

    A left-over track may take a left-over measurement whose ``cost`` is within ``gate`` +
    ``reacquire_speed_mps`` x its ``unseen_s`` (time since its last measurement [s]), at most
    ``gate`` + ``reacquire_max_extra``, one to one at the least total cost: the gate grows
    with the time the track went unmeasured, so a frame interval of 0.2 s or a coast of
    0.6 s allows what the prediction may have missed in that time (a spinning part's piece,
    whose centre turns with the body, not the line its filter predicts). The first
    assignment's pairs are never changed.

    :param cost: (T, M) the match costs of the first assignment (before its gate).
    :param unseen_s: (T,) time since each track's last measurement [s].
    """
    if config.reacquire_speed_mps <= 0.0 or cost.size == 0:
        return []
    unseen_s = np.asarray(unseen_s, dtype=float)
    rows = np.setdiff1d(np.arange(cost.shape[0]), [t for t, _ in pairs])
    if config.reacquire_max_unseen_s > 0.0:
        rows = rows[unseen_s[rows] <= config.reacquire_max_unseen_s]
    cols = np.setdiff1d(np.arange(cost.shape[1]), [m for _, m in pairs])
    if rows.size == 0 or cols.size == 0:
        return []
    left = cost[np.ix_(rows, cols)]
    grown = config.reacquire_speed_mps * unseen_s[rows]
    limit = gate + np.minimum(grown, config.reacquire_max_extra)
    return [(int(rows[r]), int(cols[c])) for r, c in gated_assignment(left, limit[:, None])]


def gated_assignment(cost: np.ndarray, limit: float | np.ndarray) -> list[tuple[int, int]]:
    """
    Return the optimal one-to-one (row, column) pairs of ``cost`` among those within ``limit``.

    A pair above ``limit`` (a scalar, or broadcast per row) is never chosen over a gated one,
    and never returned.
    """
    gated = np.where(cost <= limit, cost, _NO_MATCH)
    rows, cols = linear_sum_assignment(gated)
    return [(int(r), int(c)) for r, c in zip(rows, cols) if gated[r, c] < _NO_MATCH]


def restart_velocity(kf: Any, config: AssociationConfig, reset: Callable[[Any], None]) -> None:
    """
    Apply ``reacquire_velocity`` to the Kalman filter ``kf`` of a re-identified track.

    :param reset: gives a filter a new track's velocity variance
        (:func:`~ellipsoid_perception.kalman.reset_velocity_covariance`; passed in, as the
        kalman module imports the config that imports this one).
    """
    if config.reacquire_velocity == 'keep':
        return
    if config.reacquire_velocity == 'zero':
        kf.x[3:6] = 0.0
    reset(kf)


def point_overlap(carried: list[np.ndarray | None], point_sets: list[np.ndarray | None],
                  gate_m: float) -> np.ndarray:
    """
    Share of each measurement's points near each track's last points, (T, M) in [0, 1].

    ``carried`` holds each track's last points already moved by its predicted displacement
    (None: no points); "near" is within ``gate_m`` [m]. A laser's ellipse of the same surface
    may change its size and centre a lot from frame to frame (the clustering splits a wall
    differently, the visible part grows), but its points lie where the track's were: such a
    pair is matched however far apart the feature vectors are.
    """
    sizes = [0 if p is None else p.shape[0] for p in point_sets]
    overlap = np.zeros((len(carried), len(point_sets)))
    if not any(sizes):
        return overlap
    every = np.vstack([p for p in point_sets if p is not None and p.shape[0]])
    owner = np.repeat(np.arange(len(point_sets)), sizes)
    counts = np.bincount(owner, minlength=len(point_sets)).astype(float)
    for row, moved in enumerate(carried):
        if moved is None:
            continue
        lo, hi = moved.min(axis=0) - gate_m, moved.max(axis=0) + gate_m
        near_box = np.all((every >= lo) & (every <= hi), axis=1)
        if not np.any(near_box):
            continue
        distance, _ = NearestPoints(moved).query(every[near_box], distance_upper_bound=gate_m)
        hits = np.bincount(owner[near_box][np.isfinite(distance)], minlength=len(point_sets))
        overlap[row] = hits / np.maximum(counts, 1.0)
    return overlap
