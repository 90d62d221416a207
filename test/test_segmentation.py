"""
Range-adaptive segmentation: gaps wider than the beams leave are never bridged.

Scans are ray-cast here from a sensor at the origin with 1 degree beams and 1 cm range noise
(seeded), against a wall (a line) and a person (a 0.15 m circle).
"""
from __future__ import annotations

from pathlib import Path

from ellipsoid_common.ellipse import Ellipse
from ellipsoid_perception import segmentation
from ellipsoid_perception.config import PerceptionConfig, SegmentationConfig
from ellipsoid_perception.pipeline import EllipsoidPerception
from ellipsoid_perception.segmentation import (segment_labels, split_labels, stray_tips,
                                               track_groups)
import numpy as np
import pytest

LIDAR_CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'perception_lidar.yaml'
SENSOR = np.zeros(2)
BEAM_RAD = np.radians(1.0)
NOISE_M = 0.01


def wall_ranges(bearings: np.ndarray, wall_x: float) -> np.ndarray:
    """Return the range [m] along each bearing to the wall x = ``wall_x`` (inf: misses)."""
    cos = np.cos(bearings)
    return np.where(cos > 1e-9, wall_x / np.maximum(cos, 1e-9), np.inf)


def room_ranges(bearings: np.ndarray, front_x: float) -> np.ndarray:
    """Return the ranges [m] to the walls of a room x in [-2, front_x], y in [-2, 2] m."""
    cos, sin = np.cos(bearings), np.sin(bearings)
    with np.errstate(divide='ignore'):
        walls = [np.where(cos > 1e-9, front_x / cos, np.inf),
                 np.where(cos < -1e-9, -2.0 / cos, np.inf),
                 np.where(sin > 1e-9, 2.0 / sin, np.inf),
                 np.where(sin < -1e-9, -2.0 / sin, np.inf)]
    return np.min(walls, axis=0)


def circle_ranges(bearings: np.ndarray, centre: tuple[float, float], radius: float
                  ) -> np.ndarray:
    """Return the range [m] along each bearing to the circle's near side (inf: misses)."""
    d = np.column_stack((np.cos(bearings), np.sin(bearings)))
    c = np.asarray(centre)
    along = d @ c
    miss2 = c @ c - along ** 2
    hit = (miss2 <= radius ** 2) & (along > 0.0)
    return np.where(hit, along - np.sqrt(np.maximum(radius ** 2 - miss2, 0.0)), np.inf)


def scan_points(ranges: np.ndarray, bearings: np.ndarray, seed: int = 0) -> np.ndarray:
    """Return the (n, 2) returns of the finite ranges, with range noise."""
    keep = np.isfinite(ranges)
    noisy = ranges[keep] + np.random.default_rng(seed).normal(0.0, NOISE_M, keep.sum())
    return np.column_stack((noisy * np.cos(bearings[keep]), noisy * np.sin(bearings[keep])))


def person_before_wall(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Return a full scan of a room and a person mask: the person's back 0.25 m before a wall.

    The sensor is 4.25 m from that wall; 360 beams, a 4 x 6.25 m room. Without segmentation
    the lidar config's VB-GMM covers the person and ~50 wall points with one 2.3 m ellipse.
    """
    bearings = (np.arange(-180.0, 180.0, 1.0) + 0.3) * BEAM_RAD
    person = circle_ranges(bearings, (3.85, 0.0), 0.15)
    walls = room_ranges(bearings, 4.25)
    ranges = np.minimum(person, walls)
    return scan_points(ranges, bearings, seed), person <= walls


def lidar_perception(segmentation: bool = True) -> PerceptionConfig:
    """Return config/perception_lidar.yaml with its segmentation values, switched on or off."""
    config = PerceptionConfig.from_yaml(LIDAR_CONFIG)
    config.segmentation.enabled = segmentation
    return config


def lidar_config() -> SegmentationConfig:
    """Return the lidar segmentation settings (config/perception_lidar.yaml), switched on."""
    return lidar_perception().segmentation


def inside(ellipse, points: np.ndarray) -> np.ndarray:
    """Return which points the ellipse contains (1e-6 slack)."""
    return ellipse.level(points) <= 1.0 + 1e-6


def test_the_components_are_those_of_a_graph_library():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    rng = np.random.default_rng(0)
    for _ in range(100):
        n = int(rng.integers(2, 60))
        pairs = rng.integers(0, n, (int(rng.integers(0, 80)), 2))
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        expected = connected_components(graph, directed=False)[1]
        got = segmentation._components(n, pairs)
        assert len(np.unique(got)) == len(np.unique(expected))
        for component in np.unique(expected):
            assert len(np.unique(got[expected == component])) == 1


@pytest.mark.parametrize('seed', range(5))
def test_a_person_a_quarter_metre_before_a_wall_at_4_m_is_its_own_ellipse(seed):
    points, person = person_before_wall(seed)
    assert 3 <= person.sum() and (~person).sum() >= 300
    segments = segment_labels(points, SENSOR, lidar_config())
    assert len(np.unique(segments[person])) == 1
    assert not np.isin(segments[~person], segments[person]).any()

    perception = EllipsoidPerception(lidar_perception())
    ellipses = perception.ellipses_only(points, sensor_origin=SENSOR)
    holders = [e for e in ellipses if inside(e, points[person]).any()]
    assert len(holders) == 1                      # the person is one ellipse ...
    assert inside(holders[0], points[person]).all()
    assert not inside(holders[0], points[~person]).any()   # ... with no wall point in it
    covered = np.zeros(len(points), dtype=bool)
    for ellipse in ellipses:
        covered |= inside(ellipse, points)
    assert covered.all()


def test_without_segmentation_the_same_scan_puts_the_person_in_a_wall_ellipse():
    points, person = person_before_wall(0)
    ellipses = EllipsoidPerception(lidar_perception(False)).ellipses_only(
        points, sensor_origin=SENSOR)
    holders = [e for e in ellipses if inside(e, points[person]).any()]
    assert any(inside(e, points[~person]).sum() >= 10 for e in holders)


def test_without_the_sensor_position_the_frame_is_not_segmented():
    points, _ = person_before_wall(0)
    perception = EllipsoidPerception(lidar_perception())
    perception.ellipses_only(points)
    assert perception.last_stats.n_segments == 0
    perception.ellipses_only(points, sensor_origin=SENSOR)
    assert perception.last_stats.n_segments >= 2
    for unusable in ([np.nan, 0.0], [1.0, 2.0, 3.0]):
        perception.ellipses_only(points, sensor_origin=np.array(unusable))
        assert perception.last_stats.n_segments == 0


def gapped_wall(gap_beams: int, wall_x: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Return a wall scan with ``gap_beams`` beams missing in the middle, and the left mask."""
    bearings = np.arange(-40, 41) * BEAM_RAD
    ranges = wall_ranges(bearings, wall_x)
    middle = np.abs(np.arange(-40, 41)) < (gap_beams + 1) // 2 if gap_beams else np.zeros(81, bool)
    ranges[middle] = np.inf
    keep = np.isfinite(ranges)
    return scan_points(ranges, bearings, 1), (bearings < 0.0)[keep]


def test_a_wall_with_a_gap_wider_than_the_beam_spacing_splits():
    config = lidar_config()
    points, left = gapped_wall(7)          # 0.37 m hole at 3 m, beams 0.05 m apart there
    segments = segment_labels(points, SENSOR, config)
    assert len(np.unique(segments)) == 2
    assert len(np.unique(segments[left])) == 1 and len(np.unique(segments[~left])) == 1
    whole, _ = gapped_wall(0)
    assert len(np.unique(segment_labels(whole, SENSOR, config))) == 1


def test_a_surface_at_a_grazing_angle_stays_one_segment_only_with_the_grazing_rule():
    bearings = np.arange(6, 60) * BEAM_RAD             # a wall y = 0.5 m, x from 0.3 to 4.8 m
    y = 0.5
    ranges = y / np.sin(bearings)
    points = scan_points(ranges, bearings, 2)
    config = lidar_config()
    assert config.grazing_incidence_deg > 0.0
    assert len(np.unique(segment_labels(points, SENSOR, config))) == 1
    config.grazing_incidence_deg = 0.0
    assert len(np.unique(segment_labels(points, SENSOR, config))) > 1


def test_the_legs_of_a_person_are_one_segment_but_a_wall_does_not_join_them():
    bearings = np.arange(-60, 61) * BEAM_RAD
    legs = np.minimum(circle_ranges(bearings, (1.0, 0.15), 0.06),
                      circle_ranges(bearings, (1.0, -0.15), 0.06))   # 0.18 m between them
    wall = wall_ranges(bearings, 1.45)
    ranges = np.minimum(legs, wall)
    keep = np.isfinite(ranges)
    points, person = scan_points(ranges, bearings, 3), (legs <= wall)[keep]
    config = lidar_config()
    segments = segment_labels(points, SENSOR, config)
    assert len(np.unique(segments[person])) == 1
    assert not np.isin(segments[~person], segments[person]).any()
    config.part_gap_m = 0.0
    assert len(np.unique(segment_labels(points, SENSOR, config)[person])) == 2


def test_split_labels_never_lets_a_cluster_span_two_segments():
    segments = np.array([0, 0, 1, 1, 2])
    labels = np.array([5, 7, 5, 5, 7])
    split = split_labels(segments, labels)
    assert sorted(np.unique(split)) == [0, 1, 2, 3]
    for cluster in np.unique(split):
        assert len(np.unique(segments[split == cluster])) == 1
        assert len(np.unique(labels[split == cluster])) == 1


def test_config_rules_refuse_impossible_segmentation_values():
    for field, value in (('max_incidence_deg', 90.0), ('beam_spacing_deg', -1.0),
                         ('spacing_growth', 0.5), ('min_points_to_cluster', 0)):
        config = PerceptionConfig()
        setattr(config.segmentation, field, value)
        with pytest.raises(ValueError, match=field):
            config.validate()


def stride_apart_legs(gap_m: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
    """Return the returns of two legs ``gap_m`` apart at 1.5 m and a mask of the first leg."""
    bearings = np.arange(-40, 41) * BEAM_RAD
    first = circle_ranges(bearings, (1.5, gap_m / 2.0 + 0.06), 0.06)
    second = circle_ranges(bearings, (1.5, -gap_m / 2.0 - 0.06), 0.06)
    ranges = np.minimum(first, second)
    keep = np.isfinite(ranges)
    return scan_points(ranges, bearings, 4), (first <= second)[keep]


def person_track() -> Ellipse:
    """Return a person's tracked ellipse between the legs: thin, its long axis across them."""
    return Ellipse(1.45, 0.0, 0.05, 0.25, np.pi / 2.0)


def test_track_groups_join_the_pieces_of_one_tracked_object():
    points, _ = stride_apart_legs()
    config = lidar_config()
    segments = segment_labels(points, SENSOR, config)
    assert len(np.unique(segments)) == 2            # a stride wider than part_gap_m: apart
    config.track_margin_m = 0.25
    joined = track_groups(points, segments, [person_track()], config)
    assert len(np.unique(joined)) == 1
    assert len(np.unique(track_groups(points, segments, [], config))) == 2
    config.track_margin_m = 0.0                     # off: the segments as they were
    assert np.array_equal(track_groups(points, segments, [person_track()], config), segments)


def test_a_wall_track_joins_its_own_pieces_but_not_the_person_a_quarter_metre_before_it():
    bearings = (np.arange(-40, 41) + 0.3) * BEAM_RAD
    person = circle_ranges(bearings, (3.85, 0.0), 0.15)   # its back 0.25 m before the wall
    wall = wall_ranges(bearings, 4.25)
    points = scan_points(np.minimum(person, wall), bearings, 0)
    is_person = person <= wall
    tracks = [Ellipse(4.25, 0.0, 0.03, 3.6, np.pi / 2.0), Ellipse(3.75, 0.0, 0.05, 0.15, 1.5)]
    config = lidar_config()
    segments = segment_labels(points, SENSOR, config)
    assert len(np.unique(segments)) == 3            # the person cuts the wall in two
    for margin, swallowed in ((0.25, False), (0.6, True)):   # 0.6 m: wider than the gap
        config.track_margin_m = margin
        joined = track_groups(points, segments, tracks, config)
        assert len(np.unique(joined[~is_person])) == 1       # the wall's pieces: one segment
        assert np.isin(joined[~is_person], joined[is_person]).any() == swallowed


def test_a_segment_joins_one_track_only_so_two_tracks_never_chain():
    points = np.array([[0.0, 0.0], [0.1, 0.0], [0.5, 0.0], [0.6, 0.0], [1.0, 0.0], [1.1, 0.0]])
    segments = np.array([0, 0, 1, 1, 2, 2])
    config = SegmentationConfig(track_margin_m=0.05)
    left = Ellipse(0.3, 0.0, 0.1, 0.35, 0.0)        # holds segments 0 and 1
    right = Ellipse(0.8, 0.0, 0.1, 0.35, 0.0)       # holds segments 1 and 2
    joined = track_groups(points, segments, [left, right], config)
    assert len(np.unique(joined)) == 2
    assert joined[0] == joined[2] and joined[4] != joined[0]


def broken_bar(hidden: bool) -> np.ndarray:
    """Return the returns of a 3 m bar at x = 3 m; ``hidden``: its middle 0.4 m occluded."""
    bearings = np.arange(-30, 31) * BEAM_RAD
    ranges = np.where(np.abs(3.0 * np.tan(bearings)) <= 1.5, wall_ranges(bearings, 3.0), np.inf)
    points = scan_points(ranges, bearings, 5)
    return points[np.abs(points[:, 1]) > 0.2] if hidden else points


def test_the_pipeline_keeps_a_tracked_bar_seen_in_two_pieces_one_segment():
    counts = {}
    for margin in (0.0, 0.2):
        config = lidar_perception()
        config.segmentation.track_margin_m = margin
        perception = EllipsoidPerception(config)
        for stamp in (0.0, 0.1):
            perception.update(broken_bar(False), stamp, sensor_origin=SENSOR)
        perception.update(broken_bar(True), 0.2, sensor_origin=SENSOR)
        counts[margin] = perception.last_stats.n_segments
    assert counts == {0.0: 2, 0.2: 1}


def arm_and_tip() -> tuple[np.ndarray, np.ndarray, Ellipse]:
    """
    Return an L's visible arm, the 2-return tip of its other arm, and the arm's track.

    The arm runs from (3, -0.2) to (3, 1.8) m; the tip is 1.5 m from the track's centre, far
    outside its ellipse grown by 0.25 m, as a rotating L shows it for a frame.
    """
    arm = np.column_stack((np.full(20, 3.0), np.linspace(-0.2, 1.8, 20)))
    tip = np.array([[1.6, 0.3], [1.65, 0.32]])
    return np.vstack((arm, tip)), np.r_[np.zeros(20, bool), np.ones(2, bool)], \
        Ellipse(3.0, 0.8, 0.05, 1.0, np.pi / 2.0)


def test_a_lone_tip_within_reach_of_a_compact_track_joins_it():
    points, is_tip, track = arm_and_tip()
    segments = np.where(is_tip, 1, 0)
    config = lidar_config()
    config.tip_max_points = 0                       # off: the tip stays its own segment
    assert len(np.unique(track_groups(points, segments, [track], config))) == 2
    config.tip_max_points = 2
    assert len(np.unique(track_groups(points, segments, [track], config))) == 1
    config.tip_track_max_r2_m = 0.9                 # the track is no longer compact
    assert len(np.unique(track_groups(points, segments, [track], config))) == 2
    config.tip_track_max_r2_m, config.tip_reach_scale = 1.5, 1.0   # reach 1.25 m < 1.5 m
    assert len(np.unique(track_groups(points, segments, [track], config))) == 2
    config.tip_reach_scale, config.tip_max_points = 2.0, 1          # the tip has 2 returns
    assert len(np.unique(track_groups(points, segments, [track], config))) == 2


def test_with_tips_a_wall_track_still_never_takes_the_person_before_it():
    bearings = (np.arange(-40, 41) + 0.3) * BEAM_RAD
    person = circle_ranges(bearings, (3.85, 0.0), 0.15)
    wall = wall_ranges(bearings, 4.25)
    points = scan_points(np.minimum(person, wall), bearings, 0)
    is_person = person <= wall
    tracks = [Ellipse(4.25, 0.0, 0.03, 3.6, np.pi / 2.0)]
    config = lidar_config()
    config.tip_max_points = 2
    joined = track_groups(points, segment_labels(points, SENSOR, config), tracks, config)
    assert not np.isin(joined[~is_person], joined[is_person]).any()


def test_the_pipeline_covers_a_tip_with_the_tracks_ellipse_and_starts_no_track():
    points, is_tip, _ = arm_and_tip()
    ids, covered = {}, {}
    for tips in (0, 2):
        config = lidar_perception()
        config.segmentation.tip_max_points = tips
        perception = EllipsoidPerception(config)
        seen = set()
        for stamp in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5):
            frame = points[~is_tip] if stamp < 0.2 else points
            tracks = perception.update(frame, stamp, sensor_origin=SENSOR)
            seen |= {track.id for track in tracks}
        ellipses = [Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta) for t in tracks]
        ids[tips] = len(seen)
        covered[tips] = np.any([inside(e, points) for e in ellipses], axis=0).all()
    assert ids == {0: 2, 2: 1}
    assert covered == {0: True, 2: True}                # no point left uncovered


def test_a_stray_piece_of_few_points_joins_the_near_segment_without_any_track():
    points, is_tip, _ = arm_and_tip()               # the tip: 1.4 m from the arm
    points = np.vstack((points, [[1.2, 0.3]]))      # one return 1.8 m from the arm
    segments = np.r_[np.zeros(20, int), 1, 1, 2]
    none = np.zeros(23, bool)
    config = lidar_config()
    config.tip_max_points = 3
    for gap_m, count, tips in ((1.9, 1, np.r_[none[:20], True, True, True]),
                               (1.5, 2, np.r_[is_tip, False]),
                               (1.3, 3, none)):      # pieces never chain via another piece
        config.tip_gap_m = gap_m
        joined, mask = stray_tips(points, segments, none, config)
        assert len(np.unique(joined)) == count and np.array_equal(mask, tips)
    config.tip_gap_m = 0.0
    assert np.array_equal(stray_tips(points, segments, none, config)[0], segments)


def arc_and_stray_return(range_m: float) -> np.ndarray:
    """
    Return 20 returns at ``range_m`` on 1 degree beams and a lone one 0.8 m beyond the last.

    The lone return is on the next beam, as the far end of a surface seen edge-on shows it.
    """
    bearings = np.arange(20) * BEAM_RAD
    arc = range_m * np.column_stack((np.cos(bearings), np.sin(bearings)))
    end = arc[-1]
    lone = end + 0.8 * end / np.linalg.norm(end)
    return np.vstack((arc, lone))


def test_the_reach_of_a_stray_return_grows_with_its_range_to_the_grazing_gap():
    config = lidar_config()
    config.tip_max_points, config.tip_gap_m = 3, 0.4
    segments, none = np.r_[np.zeros(20, int), 1], np.zeros(21, bool)
    for range_m, grazing, joined in ((6.0, True, True), (6.0, False, False),
                                     (2.0, True, False)):     # at 2 m the gap is 0.6 m
        config.tip_gap_grazing = grazing
        points = arc_and_stray_return(range_m)
        merged, tips = stray_tips(points, segments, none, config, SENSOR)
        assert (len(np.unique(merged)) == 1) == joined
        assert tips[-1] == joined and not tips[:-1].any()
    config.tip_gap_grazing = True                  # without the sensor: tip_gap_m only
    merged, _ = stray_tips(arc_and_stray_return(6.0), segments, none, config, None)
    assert len(np.unique(merged)) == 2


def test_split_labels_are_those_of_the_unique_segment_label_rows():
    # split_labels keys each (segment, label) pair by one integer instead of np.unique(axis=0):
    # the labels must be the same ones, in the same order (segment first), -1 labels included.
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(1, 80))
        segments = rng.integers(0, 6, n)
        labels = rng.integers(-1, 9, n)
        want = np.unique(np.stack([segments, labels], axis=1), axis=0, return_inverse=True)[1]
        np.testing.assert_array_equal(split_labels(segments, labels), want.reshape(-1))


def test_the_grown_ellipses_hold_the_points_ellipse_contains_does():
    # track_groups_and_tips tests every grown ellipse at once; each row must be the
    # Ellipse.contains of that ellipse grown by the margin (points on the boundary included).
    rng = np.random.default_rng(4)
    predicted = [Ellipse(float(x), float(y), float(a), float(a + b), float(t)) for x, y, a, b, t
                 in rng.uniform([-2, -2, 0.1, 0.0, 0.0], [2, 2, 1.0, 1.5, np.pi], (12, 5))]
    points = rng.uniform(-4.0, 4.0, (300, 2))
    grown = segmentation._inside_grown(points, predicted, 0.25)
    assert grown.shape == (12, 300) and 0 < grown.sum() < grown.size
    for row, e in enumerate(predicted):
        want = Ellipse(e.cx, e.cy, e.r1 + 0.25, e.r2 + 0.25, e.theta).contains(points)
        np.testing.assert_array_equal(grown[row], want)


def test_joined_parts_give_the_components_of_the_points_with_the_part_links():
    # segment_labels joins the legs of a person on the segments' graph; the labels must be
    # the ones the points' graph with the same links gives (ordered by first point).
    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(2, 60))
        links = rng.integers(0, n, (int(rng.integers(0, 40)), 2))
        parts = rng.integers(0, n, (int(rng.integers(1, 10)), 2))
        segments = segmentation._components(n, links)
        want = segmentation._components(n, np.vstack((links, parts)))
        got = segmentation._components(int(segments.max()) + 1, segments[parts])[segments]
        np.testing.assert_array_equal(got, want)
