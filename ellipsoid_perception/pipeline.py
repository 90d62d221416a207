"""
The one entry point of perception: points in, tracked ellipses with velocities out.

``EllipsoidPerception(config).update(points_xy, stamp) -> list[Track]`` runs, per frame:
input validation (finite rows, size cap) -> with ``segmentation.enabled`` and the sensor position
given, range-adaptive segments (:mod:`ellipsoid_perception.segmentation`; each is clustered and
refined on its own) -> clustering (VB-GMM or a baseline) -> one covering
Khachiyan ellipse per cluster -> refinement (Alg. 1) -> tracking (matching and Kalman-filtered
velocities) -> with ``config.evidence.enabled`` and a ``sensor_origin``, the beams' static
evidence (:mod:`ellipsoid_perception.occupancy`: tracks on long-occupied cells held static).
``ellipses_only(points)`` stops before tracking (benchmarks, tests, the paper's tables).

Coverage is guaranteed, not hoped for: every cluster ellipse contains its points (``mvee``
rescales), every merged ellipse contains both inputs (``refinement``), and as a last line each
output ellipse is checked against the points of the clusters it stands for and, in the rare case
of a shortfall from solver tolerance, grown about its centre to cover them.
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
import contextlib
from dataclasses import dataclass, fields
import logging
import time
from typing import Any, Protocol

from ellipsoid_common.sampling import strided_subsample
from ellipsoid_common.track import Track
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.free_space import Beams, split_bridging
from ellipsoid_perception.geometry import Ellipse
from ellipsoid_perception.mvee import mvee_many
from ellipsoid_perception.occupancy import PointEvidence, StaticEvidence
from ellipsoid_perception.refinement import refine_groups, RefinementResult, UnionCache
from ellipsoid_perception.segmentation import (attach_tips, segment_labels, single_segments,
                                               split_labels, stray_tips, track_groups_and_tips)
import numpy as np

_LOG = logging.getLogger(__name__)
_COVER_MARGIN = 1e-12


class ClustererLike(Protocol):
    """What the pipeline needs of a clusterer (``clustering.make_clusterer`` returns one)."""

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        """Return one label >= 0 per point."""

    def reset(self) -> None:
        """Forget any warm-start state."""


class TrackerLike(Protocol):
    """What the pipeline needs of a tracker (``tracking.Tracker`` is one)."""

    def update(self, ellipses: list[Ellipse], stamp: float) -> list[Track]:
        """
        Match the frame's ellipses to tracks; return the current tracks.

        A tracker whose config has ``motion_source == 'points'`` is also given, as a third
        argument, the (n, 2) points each ellipse covers.
        """

    def reset(self) -> None:
        """Drop every track."""


@dataclass
class FrameStats(Mapping):
    """
    What the last ``update``/``ellipses_only`` call did: stage times [ms] and counts.

    Also a read-only mapping (``dict(stats)``, ``stats['total_ms']``) so tools that log or
    aggregate stage times need not know the class.
    """

    clustering_ms: float = 0.0
    mvee_ms: float = 0.0
    refinement_ms: float = 0.0
    tracking_ms: float = 0.0
    total_ms: float = 0.0
    n_points_in: int = 0            # rows given
    n_dropped_nonfinite: int = 0    # rows dropped for a NaN/inf x or y
    n_dropped_cap: int = 0          # rows dropped by the max_points downsampling
    n_segments: int = 0             # range-adaptive segments (0: not segmented)
    n_clusters: int = 0
    n_ellipses: int = 0             # after refinement
    n_merges: int = 0
    n_free_space_rejected: int = 0  # merges undone: free beams deep inside (free_space_depth_m)
    n_free_space_splits: int = 0    # clusters added by bisecting those free beams reached into
    n_unions_reused: int = 0        # merges whose SDP was skipped (congruent pair, last frame)
    n_cover_fixes: int = 0          # output ellipses grown by the final coverage check
    clustering_iterations: int = 0  # VB-GMM iterations this frame (0 for other methods)
    clustering_cold: int = 0        # 1: the VB-GMM started cold this frame
    clustering_restarted: int = 0   # 1: a background restart replaced the warm model
    background_ms: float = 0.0      # run_background() after this frame (off its path)
    evidence_ms: float = 0.0        # occupancy grid: classify the points, carve the beams
    n_static_points: int = 0        # points on long-occupied cells (static evidence)
    n_moving_points: int = 0        # points where beams passed freely before (moving evidence)
    n_static_tracks: int = 0        # tracks reported static (velocity held at zero)
    n_held_back: int = 0            # unconfirmed pieces not published (tracker.confirm_frames)

    def __getitem__(self, key: str) -> Any:
        if key not in self._names():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    @classmethod
    def _names(cls) -> tuple[str, ...]:
        names = cls.__dict__.get('_field_names')
        if names is None:       # once per class: dataclasses.fields() costs ~3 us a call
            names = tuple(f.name for f in fields(cls))
            setattr(cls, '_field_names', names)
        return names


def clean_points(points_xy: np.ndarray, max_points: int) -> tuple[np.ndarray, int, int]:
    """
    Return the usable (n, 2) points, the count of non-finite rows and of capped rows.

    This is the one place where non-finite rows are dropped and the ``max_points`` cap is
    applied: every caller (the node, replay, the closed loop, benchmarks, tests) reaches the
    core through :meth:`EllipsoidPerception.update` or :meth:`~EllipsoidPerception.ellipses_only`,
    and the core must not trust its input anyway. The adapters only decode wire formats.

    Accepts (n, 2) or (n, >=2) arrays (x, y are the first two columns; z and the rest are
    ignored) and an empty array of any shape. Rows with a non-finite x or y are dropped; above
    ``max_points`` rows are kept by :func:`ellipsoid_common.sampling.strided_subsample`
    (deterministic, spread over the whole cloud).

    :raises ValueError: for arrays that are not (n, >=2).
    """
    array = np.asarray(points_xy, dtype=float)
    if array.size == 0:
        return np.empty((0, 2)), 0, 0
    if array.ndim != 2 or array.shape[1] < 2:
        raise ValueError(f'points must be (n, 2) or (n, >=2), got shape {array.shape}')
    xy = array[:, :2]
    finite = np.all(np.isfinite(xy), axis=1)
    n_nonfinite = int(array.shape[0] - np.count_nonzero(finite))
    xy = xy[finite]
    capped = strided_subsample(xy, max_points)
    return np.ascontiguousarray(capped), n_nonfinite, int(xy.shape[0] - capped.shape[0])


def _usable_position(xy: Sequence[float] | np.ndarray | None) -> np.ndarray | None:
    """
    Return ``xy`` as a finite (2,) position [m], or None (not given, wrong shape, NaN).

    The one validity rule of a sensor origin for every stage that uses it (segmentation, the
    beams' evidence), applied once per frame in ``update``.
    """
    if xy is None:
        return None
    position = np.asarray(xy, dtype=float).reshape(-1)
    return position if position.shape == (2,) and np.isfinite(position).all() else None


def _grow_to_cover(ellipse: Ellipse, points: np.ndarray) -> tuple[Ellipse, bool]:
    """Return ``ellipse`` grown about its centre to contain ``points`` (and if it had to)."""
    farthest = float(ellipse.level(points).max())
    if farthest <= 1.0:
        return ellipse, False
    return ellipse.scaled(np.sqrt(farthest) * (1.0 + _COVER_MARGIN)), True


class EllipsoidPerception:
    """
    Points in, tracked ellipses out; holds the clusterer's and tracker's frame-to-frame state.

    :param config: every parameter; ``PerceptionConfig()`` (the paper's Table I + ours) if None.
    :param clusterer: a clusterer to use instead of ``make_clusterer(config.clustering)``.
    :param tracker: a tracker to use instead of ``Tracker(config.tracker)``.
    """

    def __init__(self, config: PerceptionConfig | None = None, *,
                 clusterer: ClustererLike | None = None,
                 tracker: TrackerLike | None = None) -> None:
        self.config = config if config is not None else PerceptionConfig()
        self.config.validate()
        if clusterer is None:
            from ellipsoid_perception.clustering import make_clusterer
            clusterer = make_clusterer(self.config.clustering)
        if tracker is None:
            from ellipsoid_perception.tracking import Tracker
            tracker = Tracker(self.config.tracker)
        self._clusterer = clusterer
        self._tracker = tracker
        self._thread_pools: Any = None   # threadpoolctl controller, made on the first frame
        refinement = self.config.refinement
        self._union_cache = (UnionCache(refinement.reuse_tolerance) if refinement.reuse_unions
                             else None)
        self.last_stats = FrameStats()
        # The (n, 2) points the last frame used (after clean_points): what its ellipses cover.
        self.last_points = np.empty((0, 2))
        # The points each of the last frame's ellipses covers, when the tracker measures motion
        # from points (TrackerConfig.motion_source 'points'); None otherwise.
        self._point_sets: list[np.ndarray] | None = None
        self._want_point_sets = getattr(self.config.tracker, 'motion_source', '') == 'points'
        self._evidence = (StaticEvidence(self.config.evidence) if self.config.evidence.enabled
                          else None)

    @property
    def wants_sensor_origin(self) -> bool:
        """Whether ``update`` uses a ``sensor_origin`` (evidence, segmentation, merge check)."""
        return (self._evidence is not None or bool(self.config.segmentation.enabled)
                or self._wants_beams)

    @property
    def _wants_beams(self) -> bool:
        """Whether a free-space check (merge veto or cluster split) needs this frame's beams."""
        config = self.config.refinement
        return config.free_space_depth_m > 0.0 or config.free_space_split_depth_m > 0.0

    def reset(self) -> None:
        """Forget warm starts and tracks (e.g. when time jumps back)."""
        self._clusterer.reset()
        self._tracker.reset()
        if self._evidence is not None:
            self._evidence.reset()
        if self._union_cache is not None:
            self._union_cache.clear()

    def update(self, points_xy: np.ndarray, stamp: float,
               sensor_origin: Sequence[float] | None = None) -> list[Track]:
        """
        Return the tracks after the frame of ``points_xy`` taken at ``stamp`` [s].

        An empty (or all non-finite) cloud still ticks the tracker, so unseen tracks age out.

        :param points_xy: (n, 2) or (n, >=2) points [m] in the fixed frame.
        :param stamp: the cloud's stamp [s] (velocities use stamps, never arrival time).
        :param sensor_origin: where the beams came from, ``(x, y)`` [m] in the fixed frame at
            ``stamp``: the ranges of the range-adaptive segmentation (``config.segmentation``)
            and the beams of the static evidence (``config.evidence``); None = unknown (the
            frame is neither segmented nor carved).
        """
        started = time.perf_counter()
        sensor_origin = _usable_position(sensor_origin)
        with self._limited_threads():
            ellipses = self._ellipses(points_xy, sensor_origin, float(stamp))
            evidence = self._observe_beams(sensor_origin, float(stamp))
            tick = time.perf_counter()
            if self._point_sets is not None:
                tracks = self._tracker.update(ellipses, float(stamp), self._point_sets,
                                              **self._segment_argument())
            else:
                tracks = self._tracker.update(ellipses, float(stamp))
            if evidence is not None:
                tracks = self._evidence.apply(tracks, self.last_points, evidence,
                                              self._tracker)
                self.last_stats.n_static_tracks = sum(t.static for t in tracks)
        self.last_stats.n_held_back = int(getattr(self._tracker, 'held_back', 0))
        self.last_stats.tracking_ms = (time.perf_counter() - tick) * 1e3
        self.last_stats.total_ms = (time.perf_counter() - started) * 1e3
        return tracks

    def _observe_beams(self, sensor_origin: Sequence[float] | None, stamp: float
                       ) -> PointEvidence | None:
        """Add this frame's beams to the occupancy grid; return the points' evidence."""
        if self._evidence is None or sensor_origin is None:   # validated once, in update
            return None
        tick = time.perf_counter()
        evidence = self._evidence.observe(sensor_origin, self.last_points, stamp)
        stats = self.last_stats
        stats.n_static_points = self._evidence.last_static_points
        stats.n_moving_points = self._evidence.last_moving_points
        stats.evidence_ms = (time.perf_counter() - tick) * 1e3
        return evidence

    def run_background(self) -> float:
        """
        Do the last frame's deferred work now; return its wall time [ms].

        That is a step of the VB-GMM's background restart (``restart_point_iterations``),
        which prepares a model for later frames and never changes the frame just returned.
        A node calls it after publishing, so it runs while the planner solves; when nobody
        calls it the next ``update`` does it first, with the same result. The time is also
        kept in ``last_stats.background_ms``.
        """
        run = getattr(self._clusterer, 'run_background', None)
        if run is None:
            return 0.0
        started = time.perf_counter()
        with self._limited_threads():
            try:
                run()
            except Exception as error:  # noqa: BLE001 - deferred work must not lose frames
                _LOG.warning('clustering background work failed (%s: %s); warm state reset',
                             type(error).__name__, error)
                self._clusterer.reset()
        self.last_stats.background_ms = (time.perf_counter() - started) * 1e3
        return self.last_stats.background_ms

    def ellipses_only(self, points_xy: np.ndarray,
                      sensor_origin: Sequence[float] | None = None) -> list[Ellipse]:
        """
        Return the frame's ellipses (clustering + Khachiyan + refinement), no tracking.

        Uses (and warms) the same clusterer state as ``update``; ``sensor_origin`` as there.
        """
        started = time.perf_counter()
        with self._limited_threads():
            ellipses = self._ellipses(points_xy, _usable_position(sensor_origin))
        self.last_stats.total_ms = (time.perf_counter() - started) * 1e3
        return ellipses

    def _limited_threads(self) -> contextlib.AbstractContextManager:
        """
        Return a context capping BLAS/OpenMP threads at ``config.max_threads`` (0: no cap).

        Every matrix of a frame is tiny (2x2 blocks, (n, K) with K <= 30), so library threads
        never help, and their spin-waiting on a shared 2-core machine slowed whole frames
        5-20x (measured). The cap is lifted after the frame, so nothing else in the process is
        affected. The controller is made on the first frame (~1 ms), after the clusterer's
        imports, and entering its limit costs ~15 us.
        """
        if self.config.max_threads <= 0:
            return contextlib.nullcontext()
        if self._thread_pools is None:
            from threadpoolctl import ThreadpoolController
            self._thread_pools = ThreadpoolController()
        return self._thread_pools.limit(limits=int(self.config.max_threads))

    # ------------------------------------------------------------------ stages
    def _ellipses(self, points_xy: np.ndarray, sensor_xy: np.ndarray | None,
                  stamp: float | None = None) -> list[Ellipse]:
        """
        Validate, cluster, fit and refine; fill ``last_stats`` (all but tracking/total).

        ``stamp`` [s] is the frame's, for the track-guided grouping (None: no tracks guide it).
        """
        stats = FrameStats()
        self.last_stats = stats
        stats.n_points_in = int(np.asarray(points_xy).shape[0]) if np.ndim(points_xy) else 0
        points, stats.n_dropped_nonfinite, stats.n_dropped_cap = clean_points(
            points_xy, self.config.max_points)
        self.last_points = points
        self._point_sets = [] if self._want_point_sets else None
        self._ellipse_segments: list[int] | None = None    # segment of each ellipse
        if points.shape[0] == 0:
            return []

        tick = time.perf_counter()
        labels, segment_of = self._segmented_labels(points, sensor_xy, stamp)
        stats.n_segments = 0 if segment_of is None else int(segment_of.max()) + 1
        order = np.argsort(labels, kind='stable')
        bounds = np.flatnonzero(np.diff(labels[order])) + 1
        members = np.split(order, bounds)
        stats.n_clusters = len(members)
        stats.clustering_ms = (time.perf_counter() - tick) * 1e3
        stats.clustering_iterations = int(getattr(self._clusterer, 'last_n_iter', 0))
        stats.clustering_cold = int(bool(getattr(self._clusterer, 'last_cold', False)))
        stats.clustering_restarted = int(bool(getattr(self._clusterer, 'last_restarted', False)))

        tick = time.perf_counter()
        cluster_ellipses = mvee_many([points[m] for m in members], self.config.mvee)
        beams = self._beams(points, sensor_xy)
        if beams is not None:
            refinement = self.config.refinement
            members, cluster_ellipses, parents = split_bridging(
                points, members, cluster_ellipses, beams, refinement.free_space_split_depth_m,
                self.config.mvee, refinement.free_space_split_rounds,
                refinement.free_space_min_points)
            stats.n_free_space_splits = len(members) - stats.n_clusters
            segment_of = segment_of[parents] if segment_of is not None else None
        stats.mvee_ms = (time.perf_counter() - tick) * 1e3

        tick = time.perf_counter()
        cache = self._union_cache
        hits_before = cache.hits if cache is not None else 0
        refined = self._refine(cluster_ellipses, segment_of, beams)
        if cache is not None:
            stats.n_unions_reused = cache.hits - hits_before
            cache.next_frame()
        ellipses = []
        self._ellipse_segments = None if segment_of is None else [
            int(segment_of[group[0]]) for group in refined.groups]
        for ellipse, group in zip(refined.ellipses, refined.groups):
            if len(group) > 1:   # single clusters are covered by mvee already
                ellipse, grown = _grow_to_cover(
                    ellipse, points[np.concatenate([members[k] for k in group])])
                stats.n_cover_fixes += int(grown)
            ellipses.append(ellipse)
            if self._point_sets is not None:
                self._point_sets.append(points[np.concatenate([members[k] for k in group])])
        stats.n_merges = refined.n_merges
        stats.n_free_space_rejected = refined.n_free_space_rejected
        stats.n_ellipses = len(ellipses)
        stats.refinement_ms = (time.perf_counter() - tick) * 1e3
        return ellipses

    def _segment_argument(self) -> dict:
        """
        Return the tracker's ``segments`` keyword: each ellipse's segment, when it uses them.

        Only for ``tracker.association.absorb_min_share`` (the pieces it joins are of one
        segment), so a tracker without the keyword is still driven as before.
        """
        association = getattr(self.config.tracker, 'association', None)
        if getattr(association, 'absorb_min_share', 0.0) <= 0.0:
            return {}
        return {'segments': self._ellipse_segments}

    def _segmented_labels(self, points: np.ndarray, sensor_xy: np.ndarray | None,
                          stamp: float | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """
        Return contiguous cluster labels and the segment of each cluster (None: unsegmented).

        With segmentation, the clusterer sees only the points of the segments too big for one
        ellipse (:func:`~ellipsoid_perception.segmentation.single_segments`; one fit, so its
        warm start carries over frames), its labels are split where they span segments, and
        every other segment is one cluster. With ``track_margin_m`` the pieces of one tracked
        object are one segment first
        (:func:`~ellipsoid_perception.segmentation.track_groups_and_tips`, the tracker's
        ellipses carried to ``stamp``); a lone tip of a tracked obstacle (``tip_max_points``)
        skips the clustering and joins the cluster of its track's nearest point.
        """
        config = self.config.segmentation
        sensor = sensor_xy              # validated by the caller (_usable_position)
        if not config.enabled or sensor is None:
            return self._cluster(points), None
        segments = segment_labels(points, sensor, config)
        tips = np.zeros(segments.shape, dtype=bool)
        predict = getattr(self._tracker, 'predicted_ellipses', None)  # a TrackerLike may lack it
        if config.track_margin_m > 0.0 and stamp is not None and callable(predict):
            speeds = getattr(self._tracker, 'track_speeds', None)
            segments, tips = track_groups_and_tips(
                points, segments, predict(stamp, config.track_min_age), config, sensor,
                speeds(config.track_min_age) if callable(speeds) else None)
        segments, tips = stray_tips(points, segments, tips, config, sensor)
        labels = np.zeros_like(segments)
        base = np.flatnonzero(~tips)
        mixture = base[~single_segments(points[base], segments[base], config)]
        if mixture.size:
            labels[mixture] = self._cluster(points[mixture])
        labels[base] = split_labels(segments[base], labels[base])
        labels = attach_tips(points, segments, labels, tips) if tips.any() else labels
        segment_of = np.zeros(int(labels.max()) + 1, dtype=np.int64)
        segment_of[labels] = segments
        return labels, segment_of

    def _beams(self, points: np.ndarray, sensor_xy: np.ndarray | None) -> Beams | None:
        """Return the frame's beams for the merges' free-space check (None: off or no origin)."""
        if sensor_xy is None or not self._wants_beams:
            return None
        return Beams.from_returns(sensor_xy, points,
                                  self.config.refinement.free_space_hit_margin_m)

    def _refine(self, ellipses: list[Ellipse], segment_of: np.ndarray | None,
                beams: Beams | None = None) -> RefinementResult:
        """
        Run the refinement over all ellipses, or within each segment (``segment_of`` given).

        Within segments unless ``segmentation.merge_across_segments``: a merged ellipse would
        otherwise bridge the gap the segmentation kept open. The groups index ``ellipses``.
        """
        config, cache = self.config.refinement, self._union_cache
        if segment_of is None or self.config.segmentation.merge_across_segments:
            return refine_groups(ellipses, config, cache, beams)
        result = RefinementResult([], [])
        for segment in np.unique(segment_of):
            index = np.flatnonzero(segment_of == segment)
            part = refine_groups([ellipses[k] for k in index], config, cache, beams)
            result.ellipses.extend(part.ellipses)
            result.groups.extend([int(index[k]) for k in group] for group in part.groups)
            result.n_merges += part.n_merges
            result.n_passes = max(result.n_passes, part.n_passes)
            result.n_rejected += part.n_rejected
            result.n_free_space_rejected += part.n_free_space_rejected
        return result

    def _cluster(self, points: np.ndarray) -> np.ndarray:
        """Return contiguous labels 0..K-1; one cluster if the clusterer fails or misbehaves."""
        try:
            labels = np.asarray(self._clusterer.fit_predict(points))
        except Exception as error:  # noqa: BLE001 - a clusterer failure must not lose a frame
            _LOG.warning('clustering failed on %d points (%s: %s); using one cluster',
                         points.shape[0], type(error).__name__, error)
            self._clusterer.reset()
            return np.zeros(points.shape[0], dtype=np.int64)
        if labels.shape != (points.shape[0],):
            _LOG.warning('clusterer returned labels of shape %s for %d points; using one '
                         'cluster', labels.shape, points.shape[0])
            return np.zeros(points.shape[0], dtype=np.int64)
        return np.unique(labels, return_inverse=True)[1].reshape(-1)
