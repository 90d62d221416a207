"""
Range-adaptive segmentation of a laser's points: never bridge a gap wider than the beams allow.

A 2D laser samples a surface at range r once per beam, so neighbouring returns of one surface
are about ``r * dphi / cos(incidence)`` apart (``dphi`` the angle between beams), plus range
noise. A wider gap is empty space: a person 0.25 m in front of a wall at 4 m (1 degree beams:
0.07 m spacing) is a separate object, however a mixture model would like to cover both.

:func:`segment_labels` links every two neighbouring points closer than the gap allowed at the
range of the nearer one (candidates from a k-d tree's nearest neighbours, so it needs no beam
order and works for clouds as well as scans; a surface seen edge-on and the parts of a small
object have their own rules) and returns the connected components. The pipeline then clusters
and fits each segment on its own (:func:`split_labels`): the VB-GMM never puts one component
across two segments, and a segment too small for a mixture is one ellipse directly.

The ranges are measured from the sensor position, which the caller passes (the front end knows
it from the pose it places the frame with); without it there is no segmentation.
"""
from __future__ import annotations

from ellipsoid_common.ellipse import Ellipse, ellipse_level
from ellipsoid_perception.config import SegmentationConfig
from ellipsoid_perception.track_continuation import continuation_owners
import numpy as np
from scipy.spatial import cKDTree

# Noise on a gap between two returns: each end has range noise sigma, the gap 3 sigma * sqrt(2).
_NOISE_SIGMAS = 3.0 * np.sqrt(2.0)
_SMALLEST_SPACING_RAD = np.radians(0.01)   # floor of an estimated beam spacing
_NEIGHBOURS = 10                           # candidate links per point (nearest neighbours)
_CONTAINS_TOL = 1e-9                       # Ellipse.contains' default slack on the level
_ANY = np.logical_or.reduce                # ndarray.any() without its wrapper


def beam_spacing_rad(points: np.ndarray, sensor_xy: np.ndarray,
                     config: SegmentationConfig) -> float:
    """
    Return the angle between beams [rad]: the configured one, or estimated from the frame.

    The estimate (``beam_spacing_deg`` 0) is the median step between the sorted bearings of
    the points seen from the sensor: returns of one surface come from neighbouring beams, so
    most steps are one beam spacing; missing returns (sky, glass) only make a few larger.
    """
    if config.beam_spacing_deg > 0.0:
        return float(np.radians(config.beam_spacing_deg))
    if points.shape[0] < 3:
        return _SMALLEST_SPACING_RAD
    offsets = points - sensor_xy
    bearings = np.sort(np.arctan2(offsets[:, 1], offsets[:, 0]))
    steps = np.diff(bearings)
    steps = steps[steps > 0.0]
    if steps.size == 0:
        return _SMALLEST_SPACING_RAD
    return max(_median(steps), _SMALLEST_SPACING_RAD)


def _median(values: np.ndarray) -> float:
    """
    Return ``np.median`` of finite ``values`` (1-D, not empty), without its wrapper (~40 us).

    The same partition and, for an even count, the same mean of the two middle values.
    """
    half = values.size // 2
    if values.size % 2:
        return float(np.partition(values, half)[half])
    middle = np.partition(values, (half - 1, half))
    return float((middle[half - 1] + middle[half]) / 2.0)


def allowed_gaps(ranges_m: np.ndarray, spacing_rad: float, config: SegmentationConfig
                 ) -> np.ndarray:
    """
    Return the widest gap [m] bridged at each range: beam spacing, incidence and noise.

    ``max(min_gap_m, r * spacing / cos(max_incidence)) + 3 sqrt(2) range_noise_m``.
    """
    per_beam = ranges_m * spacing_rad / np.cos(np.radians(config.max_incidence_deg))
    return np.maximum(per_beam, config.min_gap_m) + _NOISE_SIGMAS * config.range_noise_m


def segment_labels(points: np.ndarray, sensor_xy: np.ndarray,
                   config: SegmentationConfig) -> np.ndarray:
    """
    Return one segment label per point, contiguous ``0..S-1``.

    Two points are linked when they are at most the gap allowed at the range of the nearer
    one apart (:func:`allowed_gaps`); segments are the connected components of those links.
    Then, with ``part_gap_m`` > 0, segments no longer than ``single_extent_m`` that come
    within ``part_gap_m`` of each other are joined (the legs of one person); a longer segment
    joins nothing this way.

    :param points: ``(n, 2)`` finite points [m] in the fixed frame.
    :param sensor_xy: ``(2,)`` sensor position [m] in the same frame.
    """
    n = points.shape[0]
    if n < 2:
        return np.zeros(n, dtype=np.int64)
    sensor_xy = np.asarray(sensor_xy, dtype=float).reshape(2)
    ranges = np.linalg.norm(points - sensor_xy, axis=1)
    spacing_rad = beam_spacing_rad(points, sensor_xy, config)
    tree = cKDTree(points)
    pairs, lengths, spacing = _neighbour_pairs(tree, n)
    ends = (pairs[:, 0], pairs[:, 1])
    gaps = allowed_gaps(ranges, spacing_rad, config)
    links = lengths <= np.minimum(gaps[ends[0]], gaps[ends[1]])
    if config.grazing_incidence_deg > 0.0:
        grazing = _grazing_gaps(ranges, spacing_rad, config)
        sparse = np.minimum(spacing[ends[0]], spacing[ends[1]])
        noise = _NOISE_SIGMAS * config.range_noise_m
        links |= ((lengths <= config.spacing_growth * sparse + noise)
                  & (lengths <= np.minimum(grazing[ends[0]], grazing[ends[1]])))
    segments = _components(n, pairs[links])
    if config.part_gap_m <= 0.0:
        return segments
    # The parts' links join whole segments: components of the segments (their labels are
    # ordered by first point, as the points' components are), not of the points again.
    joined = segments[_part_pairs(points, segments, config)]
    if joined.size == 0:
        return segments
    return _components(int(segments.max()) + 1, joined)[segments]


def _neighbour_pairs(tree: cKDTree, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return candidate links ((m, 2) point indices), their lengths [m] and each point's spacing.

    A laser's returns lie on curves, so the ``_NEIGHBOURS`` nearest points of a return hold
    every return within several beam spacings of it along its surface, well beyond any gap
    that is bridged; a radius query would instead pair everything within the widest gap. The
    spacing (n,) is each point's distance [m] to its nearest other point: the second column
    of the same query (a second ``k=2`` query gave the same numbers at ~0.2 ms a frame).
    """
    k = min(_NEIGHBOURS + 1, n)
    lengths, index = tree.query(tree.data, k=k)
    rows = np.repeat(np.arange(n), k - 1)
    pairs = np.column_stack((rows, index[:, 1:].reshape(-1)))
    return pairs, lengths[:, 1:].reshape(-1), lengths[:, 1]


def _part_pairs(points: np.ndarray, segments: np.ndarray, config: SegmentationConfig
                ) -> np.ndarray:
    """
    Return point pairs that join small segments: both no longer than ``single_extent_m``.

    The pairs are at most ``part_gap_m`` apart (the parts of one small object, a person's
    legs); a longer segment joins nothing this way.
    """
    small = np.flatnonzero(segment_extents(points, segments)[segments] <= config.single_extent_m)
    if small.size < 2:
        return np.empty((0, 2), dtype=np.int64)
    close = cKDTree(points[small]).query_pairs(config.part_gap_m, output_type='ndarray')
    return small[close.reshape(-1, 2)]


def _grazing_gaps(ranges_m: np.ndarray, spacing_rad: float, config: SegmentationConfig
                  ) -> np.ndarray:
    """Return the widest gap [m] a surface at ``grazing_incidence_deg`` leaves."""
    per_beam = ranges_m * spacing_rad / np.cos(np.radians(config.grazing_incidence_deg))
    return per_beam + _NOISE_SIGMAS * config.range_noise_m


def _components(n: int, pairs: np.ndarray) -> np.ndarray:
    """
    Return the connected component of each of ``n`` nodes linked by ``pairs`` ((m, 2)).

    Min-label hooking with pointer jumping, all in numpy: each round every link pulls both
    of its roots to the smaller one, then every node jumps to its root; O(log n) rounds of
    vector work, ~10x cheaper on a frame's few hundred points than building a scipy sparse
    graph. Labels are contiguous ``0..C-1``.
    """
    label = np.arange(n)
    a, b = pairs[:, 0], pairs[:, 1]
    while a.size:
        low = np.minimum(label[a], label[b])
        hooked = label.copy()
        np.minimum.at(hooked, label[a], low)
        np.minimum.at(hooked, label[b], low)
        while True:                      # pointer jumping to the roots
            jumped = hooked[hooked]
            if not _ANY(jumped != hooked):   # np.array_equal without its wrapper
                break
            hooked = jumped
        if not _ANY(hooked != label):
            break
        label = hooked
    # Every label is now a root (label[r] == r), so numbering the roots in increasing order
    # is np.unique's inverse (~0.1 ms a call here) in two vector operations.
    roots = label == np.arange(n)
    return (np.cumsum(roots) - 1)[label].astype(np.int64)


def segment_extents(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Return each segment's length [m]: the diagonal of its axis-aligned bounding box."""
    count = int(segments.max()) + 1 if segments.size else 0
    low = np.full((count, 2), np.inf)
    high = np.full((count, 2), -np.inf)
    np.minimum.at(low, segments, points)
    np.maximum.at(high, segments, points)
    return np.linalg.norm(high - low, axis=1)


def single_segments(points: np.ndarray, segments: np.ndarray, config: SegmentationConfig
                    ) -> np.ndarray:
    """
    Return a per-point mask: the point's segment is one ellipse, without the mixture.

    That is a segment with fewer than ``min_points_to_cluster`` points or no longer than
    ``single_extent_m`` (the diagonal of its axis-aligned bounding box).
    """
    count = np.bincount(segments)
    extent = segment_extents(points, segments)
    single = (count < config.min_points_to_cluster) | (extent <= config.single_extent_m)
    return single[segments]


def track_groups(points: np.ndarray, segments: np.ndarray, predicted: list[Ellipse],
                 config: SegmentationConfig) -> np.ndarray:
    """
    Return the segments with the pieces of one tracked object joined, contiguous ``0..S-1``.

    :func:`track_groups_and_tips` without the tip mask.
    """
    return track_groups_and_tips(points, segments, predicted, config)[0]


def track_groups_and_tips(points: np.ndarray, segments: np.ndarray, predicted: list[Ellipse],
                          config: SegmentationConfig, sensor_xy: np.ndarray | None = None,
                          speeds_mps: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the segments with the pieces of one tracked object joined, and a per-point tip mask.

    A segment is a piece of the track whose predicted ellipse, each semi-axis grown by
    ``track_margin_m``, holds the largest share of its points, if that share is at least
    ``track_min_share``; the pieces of one track become one segment. Each segment joins at
    most one track, so two tracks are never chained into one group, and a segment inside no
    grown ellipse (a person beside a wall: the wall's ellipse is thin and the margin is
    smaller than the gap) stays apart. The joined points lie inside the grown ellipse, so the
    union is never much larger than what the track already covered. With ``tip_max_points``
    a tiny segment inside no grown ellipse but within reach of a compact track joins it too
    (:func:`_tip_owners`), and the points of every tiny segment in a group are the mask's
    True ones: the caller gives them the cluster of the group's nearest other point, so the
    mixture never makes them a cluster (and a track) of their own. With
    ``continuation.max_gap_m`` (and ``sensor_xy``) a segment of no track that continues a thin
    track's line past an occluder's shadow joins it the same way, its points tips too
    (:func:`~ellipsoid_perception.track_continuation.continuation_owners`).

    :param predicted: the tracks' ellipses carried to this frame's stamp.
    :param sensor_xy: ``(2,)`` sensor position [m], for the shadow test (None: no
        continuations).
    :param speeds_mps: each predicted track's speed [m/s], for the continuations (None: any).
    :returns: contiguous group labels ``(n,)`` and the tip mask ``(n,)``.
    """
    no_tips = np.zeros(segments.shape, dtype=bool)
    if config.track_margin_m <= 0.0 or not predicted or segments.size == 0:
        return segments, no_tips
    count = int(segments.max()) + 1
    sizes = np.bincount(segments, minlength=count).astype(float)
    inside = _inside_grown(points, predicted, config.track_margin_m)      # (T, n)
    rows, columns = np.nonzero(inside)
    shares = np.bincount(rows * count + segments[columns], minlength=len(predicted) * count
                         ).reshape(len(predicted), count) / sizes
    owner = np.argmax(shares, axis=0)
    owned = shares[owner, np.arange(count)] >= config.track_min_share
    tips = np.zeros(count, dtype=bool)
    if config.tip_max_points > 0:
        tip_owner = _tip_owners(points, segments, sizes, predicted, config)
        reached = ~owned & (tip_owner >= 0)
        owner = np.where(reached, tip_owner, owner)
        owned |= reached
        tips = owned & (sizes <= config.tip_max_points)
    continued = _continuations(points, segments, ~owned, predicted, sensor_xy, config,
                               speeds_mps)
    owner = np.where(continued >= 0, continued, owner)
    owned |= continued >= 0
    tips |= continued >= 0
    group = np.where(owned, owner, len(predicted) + np.arange(count))
    groups = np.unique(group, return_inverse=True)[1].reshape(-1)[segments].astype(np.int64)
    return groups, tips[segments]


def _continuations(points: np.ndarray, segments: np.ndarray, candidates: np.ndarray,
                   predicted: list[Ellipse], sensor_xy: np.ndarray | None,
                   config: SegmentationConfig, speeds_mps: np.ndarray | None) -> np.ndarray:
    """Return the thin track each candidate segment continues past a shadow, or -1."""
    if config.continuation.max_gap_m <= 0.0 or sensor_xy is None or not candidates.any():
        return np.full(candidates.size, -1, dtype=np.int64)
    sensor_xy = np.asarray(sensor_xy, dtype=float).reshape(2)
    return continuation_owners(points, segments, candidates, predicted, sensor_xy,
                               beam_spacing_rad(points, sensor_xy, config),
                               config.continuation, speeds_mps)


def _inside_grown(points: np.ndarray, predicted: list[Ellipse], margin_m: float) -> np.ndarray:
    """
    Return ``(T, n)``: which points each ellipse, both semi-axes grown by ``margin_m``, holds.

    ``Ellipse.contains`` of every grown ellipse in one broadcast ``ellipse_level`` (the same
    arithmetic, the cosines per ellipse as there) instead of a loop over the tracks.
    """
    cx, cy, r1, r2, theta = (np.array(column, dtype=float)[:, None]
                             for column in zip(*((e.cx, e.cy, e.r1 + margin_m, e.r2 + margin_m,
                                                  e.theta) for e in predicted)))
    cos_t = np.array([np.cos(e.theta) for e in predicted])[:, None]
    sin_t = np.array([np.sin(e.theta) for e in predicted])[:, None]
    level = ellipse_level(points[None, :, 0], points[None, :, 1], cx, cy, r1, r2, theta,
                          cos=lambda _: cos_t, sin=lambda _: sin_t)
    return level <= 1.0 + _CONTAINS_TOL


def _tip_owners(points: np.ndarray, segments: np.ndarray, sizes: np.ndarray,
                predicted: list[Ellipse], config: SegmentationConfig) -> np.ndarray:
    """
    Return the track (index into ``predicted``) each tiny segment is a tip of, or -1.

    A tip has at most ``tip_max_points`` points, all within ``tip_reach_scale * r2 +
    track_margin_m`` of the centre of a compact track (``r2 <= tip_track_max_r2_m``); of
    several such tracks the nearest centre wins. A rotating cross or L covered by one arm's
    ellipse shows the tip of another arm alone, up to the arm's length away from that ellipse;
    as its own segment it starts a track that later takes the obstacle's ellipse (an id
    switch). Grouped with the track its points stay covered by the track's cluster.
    """
    count = sizes.size
    owner = np.full(count, -1, dtype=np.int64)
    compact = [k for k, e in enumerate(predicted) if e.r2 <= config.tip_track_max_r2_m]
    small = np.flatnonzero(sizes <= config.tip_max_points)
    if not compact or small.size == 0:
        return owner
    centres = np.array([[predicted[k].cx, predicted[k].cy] for k in compact])
    reach = np.array([config.tip_reach_scale * predicted[k].r2 for k in compact])
    reach += config.track_margin_m
    in_small = np.isin(segments, small)
    # farthest point of each small segment from each compact centre: (tracks, segments)
    distance = np.linalg.norm(points[in_small][None, :, :] - centres[:, None, :], axis=2)
    farthest = np.zeros((len(compact), count))
    for row in range(len(compact)):
        np.maximum.at(farthest[row], segments[in_small], distance[row])
    farthest[:, np.setdiff1d(np.arange(count), small)] = np.inf
    nearest = np.argmin(farthest, axis=0)
    reached = farthest[nearest, np.arange(count)] <= reach[nearest]
    owner[reached] = np.asarray(compact)[nearest[reached]]
    return owner


def stray_reach(points: np.ndarray, sensor_xy: np.ndarray | None,
                config: SegmentationConfig) -> np.ndarray | float:
    """
    Return how far [m] a stray tiny piece at each point may be from a bigger segment.

    ``tip_gap_m``, or with ``tip_gap_grazing`` (and the sensor position) the wider gap a
    surface seen at ``grazing_incidence_deg`` leaves at the point's range
    (:func:`_grazing_gaps`): the returns of a surface seen edge-on grow apart along it by
    range x beam spacing / cos(incidence), so its last ones fall off alone however far out a
    fixed reach ends.

    :param points: the whole frame's ``(n, 2)`` points [m] (the beam spacing comes from them).
    :returns: ``tip_gap_m`` (float) or one reach per point ``(n,)``.
    """
    if not config.tip_gap_grazing or sensor_xy is None or config.grazing_incidence_deg <= 0.0:
        return config.tip_gap_m
    sensor_xy = np.asarray(sensor_xy, dtype=float).reshape(2)
    ranges = np.linalg.norm(points - sensor_xy, axis=1)
    grazing = _grazing_gaps(ranges, beam_spacing_rad(points, sensor_xy, config), config)
    return np.maximum(config.tip_gap_m, grazing)


def stray_tips(points: np.ndarray, segments: np.ndarray, tips: np.ndarray,
               config: SegmentationConfig, sensor_xy: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the segments with stray tiny pieces joined to a near bigger one, and the tip mask.

    A segment of at most ``tip_max_points`` points that is no tip yet (a piece of no track)
    and comes within its reach (:func:`stray_reach`: ``tip_gap_m``, or wider with range) of a
    segment with more points joins the segment of its nearest such point, and its points
    become tips (:func:`attach_tips` gives them that point's cluster). A far or steeply seen
    surface falls into 1-3 point pieces, and each would otherwise be a track of its own.

    :param sensor_xy: ``(2,)`` sensor position [m] for the range-dependent reach (None:
        ``tip_gap_m`` everywhere).
    """
    if config.tip_max_points <= 0 or config.tip_gap_m <= 0.0 or segments.size < 2:
        return segments, tips
    sizes = np.bincount(segments)
    small = (sizes[segments] <= config.tip_max_points) & ~tips
    anchors = np.flatnonzero(sizes[segments] > config.tip_max_points)
    if not small.any() or anchors.size == 0:
        return segments, tips
    distance, nearest = cKDTree(points[anchors]).query(points[small])
    count = sizes.size
    best = np.full(count, np.inf)
    np.minimum.at(best, segments[small], distance)
    target = np.arange(count)
    reach = stray_reach(points, sensor_xy, config)
    close = distance <= (reach[small] if np.ndim(reach) else reach)
    chosen = close & (distance <= best[segments[small]])   # the segment's nearest point
    target[segments[small][chosen]] = segments[anchors[nearest[chosen]]]
    joined = np.zeros(count, dtype=bool)
    joined[segments[small][chosen]] = True
    tips = tips | joined[segments]
    merged = np.unique(target[segments], return_inverse=True)[1].reshape(-1).astype(np.int64)
    return merged, tips


def attach_tips(points: np.ndarray, segments: np.ndarray, labels: np.ndarray,
                tips: np.ndarray) -> np.ndarray:
    """
    Return contiguous labels with each tip point in the cluster of its group's nearest point.

    So the tip of an arm is covered by the ellipse of the track it belongs to (one id) rather
    than by its own; a group with nothing but tips keeps them as one cluster of their own.

    :param labels: ``(n,)`` cluster labels of the points that are not tips (tips: any).
    :param tips: ``(n,)`` mask from :func:`track_groups_and_tips`.
    """
    labels = labels.copy()
    base = ~tips
    for segment in np.unique(segments[tips]):
        own = np.flatnonzero(base & (segments == segment))
        tip = np.flatnonzero(tips & (segments == segment))
        if own.size == 0:
            labels[tip] = -1                     # its own cluster (split_labels below)
            continue
        nearest = cKDTree(points[own]).query(points[tip])[1]
        labels[tip] = labels[own[nearest]]
    return split_labels(segments, labels)


def split_labels(segments: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """
    Return contiguous labels of the (segment, cluster label) pairs: no cluster spans segments.

    :param segments: ``(n,)`` segment of each point.
    :param labels: ``(n,)`` clustering label of each point (any ints).
    """
    if segments.size == 0:
        return segments.astype(np.int64)
    # One integer per pair, ordered as the pairs are (segment first): the labels of
    # np.unique(pairs, axis=0) at a fraction of its cost (it sorts structured rows).
    low = int(labels.min())
    key = segments.astype(np.int64) * (int(labels.max()) - low + 1) + (labels - low)
    return np.unique(key, return_inverse=True)[1].reshape(-1).astype(np.int64)
