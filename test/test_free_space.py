"""
The beams' free space against ellipses (ellipsoid_perception/free_space.py, issue 16).

Depth, not chord length: a wall seen at a grazing angle runs inside its own thin ellipse for
metres but never deeper than its minor semi-axis, while an ellipse over the sensor, or over the
gap between two obstacles the beams crossed, is deep in free space. Clusters like that are
bisected, merges like that undone; with the check off (map sensing) nothing changes.
"""
import dataclasses

from ellipsoid_common.ellipse import Ellipse
from ellipsoid_perception.config import MveeConfig, PerceptionConfig, RefinementConfig
from ellipsoid_perception.free_space import (beam_min_levels, Beams, bisect, free_depth,
                                             split_bridging)
from ellipsoid_perception.mvee import mvee_many
from ellipsoid_perception.pipeline import EllipsoidPerception
from ellipsoid_perception.refinement import refine_groups
import numpy as np

ORIGIN = np.zeros(2)


def _segment(start, end, n: int) -> np.ndarray:
    return np.linspace(start, end, n)


def _beams(points: np.ndarray) -> Beams:
    return Beams.from_returns(ORIGIN, points, 0.05)


def test_beam_levels_match_dense_samples_along_each_beam():
    ellipse = Ellipse(2.0, 0.5, 0.4, 1.5, 0.3)
    rng = np.random.default_rng(0)
    points = rng.uniform(-4.0, 4.0, (40, 2))
    beams = _beams(points)
    t = np.linspace(0.0, 1.0, 4001)
    for k in range(len(beams.free_m)):
        samples = beams.directions[k] * (t[:, None] * beams.free_m[k])
        dense = float(ellipse.level(samples).min())
        assert abs(beam_min_levels(ellipse, beams)[k] - dense) <= 1e-4 * max(dense, 1.0)


def test_an_ellipse_over_the_sensor_is_deep_in_free_space():
    wall = _segment([-3.0, 2.0], [3.0, 2.0], 61)
    over = Ellipse(0.0, 1.0, 1.5, 3.5, 0.0)      # the wall and the sensor below it
    assert free_depth(over, _beams(wall)) > 1.0


def test_a_wall_at_grazing_incidence_is_not_deep_in_its_own_thin_ellipse():
    wall = _segment([0.5, 0.3], [9.5, 0.3], 200)   # 0.3 m beside the sensor, seen along
    ellipse = mvee_many([wall], MveeConfig())[0]
    depth = free_depth(ellipse, _beams(wall))
    assert depth <= ellipse.r1 + 1e-9
    assert depth < 0.1


def test_no_beams_or_no_returns_mean_no_depth():
    ellipse = Ellipse(0.0, 0.0, 1.0, 2.0, 0.0)
    assert free_depth(ellipse, None) == 0.0
    assert free_depth(ellipse, _beams(np.zeros((0, 2)))) == 0.0


def test_bisect_cuts_between_two_groups_along_the_long_axis():
    rng = np.random.default_rng(1)
    left = rng.normal([-2.0, 0.0], 0.1, (30, 2))
    right = rng.normal([2.0, 0.5], 0.1, (20, 2))
    side = bisect(np.vstack([left, right]))
    assert side[:30].all() != side[30:].all()
    assert len(set(side[:30])) == 1 and len(set(side[30:])) == 1


def _two_boxes_seen_from_the_origin() -> np.ndarray:
    """Return a 1 m face 3 m ahead, one 2 m to the right, a far wall behind the gap."""
    return np.vstack([_segment([-2.0, 3.0], [-1.0, 3.0], 20),
                      _segment([2.0, 0.5], [2.0, 1.5], 20),
                      _segment([-1.0, 6.0], [3.0, 6.0], 20)])


def test_a_cluster_over_two_faces_and_the_gap_is_split_and_nothing_without_beams():
    points = _two_boxes_seen_from_the_origin()
    members = [np.arange(40), np.arange(40, 60)]
    ellipses = mvee_many([points[m] for m in members], MveeConfig())
    beams = _beams(points)
    out, fitted, parents = split_bridging(points, members, ellipses, beams, 0.3, MveeConfig(),
                                          3, 3)
    assert len(out) >= 3
    assert sorted(np.concatenate(out).tolist()) == list(range(60))
    assert max(free_depth(e, beams) for e in fitted) <= 0.3
    assert parents.tolist()[:2] == [0, 1] and set(parents.tolist()) == {0, 1}
    same, kept, _ = split_bridging(points, members, ellipses, None, 0.3, MveeConfig(), 3, 3)
    assert len(same) == 2 and kept == ellipses
    same, _, _ = split_bridging(points, members, ellipses, beams, 0.0, MveeConfig(), 3, 3)
    assert len(same) == 2


def test_the_merge_across_the_gap_is_undone_and_a_wall_merges():
    faces = _two_boxes_seen_from_the_origin()[:40]
    parts = mvee_many([faces[:20], faces[20:]], MveeConfig())
    config = RefinementConfig(merge_threshold=0.0, union_fill_threshold=0.0)
    assert len(refine_groups(parts, config).ellipses) == 1      # Alg. 1 alone merges them
    checked = dataclasses.replace(config, free_space_depth_m=0.3)
    result = refine_groups(parts, checked, beams=_beams(faces))
    assert len(result.ellipses) == 2
    assert result.n_free_space_rejected >= 1
    wall = _segment([-3.0, 2.0], [3.0, 2.0], 61)
    pieces = mvee_many([wall[:30], wall[30:]], MveeConfig())
    merged = refine_groups(pieces, dataclasses.replace(RefinementConfig(),
                                                       free_space_depth_m=0.3),
                           beams=_beams(wall))
    assert len(merged.ellipses) == 1 and merged.n_free_space_rejected == 0


def test_map_sensing_default_has_the_checks_off():
    refinement = PerceptionConfig().refinement
    assert refinement.free_space_depth_m == 0.0
    assert refinement.free_space_split_depth_m == 0.0


class _OneCluster:
    """A clusterer that puts every point in one cluster (the VB-GMM on seed 1007, at worst)."""

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        return np.zeros(len(points), dtype=np.int64)

    def reset(self) -> None:
        pass


def _perception(split_depth_m: float) -> EllipsoidPerception:
    base = PerceptionConfig()
    config = dataclasses.replace(base, refinement=dataclasses.replace(
        base.refinement, free_space_depth_m=0.3, free_space_split_depth_m=split_depth_m))
    return EllipsoidPerception(config, clusterer=_OneCluster())


def test_the_pipeline_splits_one_cluster_over_the_scene_only_with_the_origin_and_the_check():
    points = _two_boxes_seen_from_the_origin()
    on = _perception(1.0)
    assert on.wants_sensor_origin
    tracks = on.update(points, 0.0, sensor_origin=ORIGIN)
    assert on.last_stats.n_free_space_splits >= 1
    assert len(tracks) >= 2
    beams = _beams(points)
    assert max(free_depth(Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta), beams) for t in tracks) <= 1.0
    assert len(_perception(1.0).update(points, 0.0)) == 1            # no origin: no beams
    off = _perception(0.0)
    assert len(off.update(points, 0.0, sensor_origin=ORIGIN)) == 1
    assert off.last_stats.n_free_space_splits == 0
