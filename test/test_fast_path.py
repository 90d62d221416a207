"""
The fast non-clustering stages give the reference's answers (no rclpy, no speed checks).

Each fast switch of the default configuration (``mvee.vectorised``, ``refinement.pair_prefilter``,
``refinement.batch_solves``, ``tracker.kalman = 'batch'``) is compared with its reference setting
(the value ``PerceptionConfig.reference()`` uses) on fixed seeds: the same ellipses up to
rounding or solver tolerance, the same merges, the same tracks.
"""
from __future__ import annotations

import math

from ellipsoid_perception.config import (MveeConfig, PerceptionConfig, RefinementConfig,
                                         TrackerConfig)
from ellipsoid_perception.geometry import (covered_mask, Ellipse, max_level_on, max_levels_on,
                                           volume_ratio_matrix, volume_ratio_upper_bounds)
from ellipsoid_perception.khachiyan import khachiyan_batch, khachiyan_rank_one
from ellipsoid_perception.khachiyan_sets import khachiyan_sets, PER_SET_MAX_POINTS
from ellipsoid_perception.mvee import mvee_many
from ellipsoid_perception.pipeline import EllipsoidPerception
from ellipsoid_perception.refinement import refine_groups, union_ellipse, union_ellipses
from ellipsoid_perception.tracking import Tracker
from ellipsoid_tools.perception_bench import make_frames
import numpy as np
import pytest


def random_cluster(rng: np.random.Generator) -> np.ndarray:
    """Return a seeded cluster: Gaussian or uniform bar, random pose and size, 3-300 points."""
    n = int(rng.integers(3, 300))
    size = [rng.uniform(0.1, 3.0), rng.uniform(0.01, 0.5)]
    local = (rng.normal(size=(n, 2)) if rng.random() < 0.5
             else rng.uniform(-1.0, 1.0, (n, 2))) * size
    angle = rng.uniform(0.0, np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return local @ rot.T + rng.uniform(-20.0, 20.0, 2)


def degenerate_clusters() -> list[np.ndarray]:
    """One point, duplicates, two points, collinear points, a NaN row, a tiny square."""
    return [np.array([[3.0, 4.0]]), np.full((5, 2), 7.0), np.array([[0.0, 0.0], [1.0, 2.0]]),
            np.c_[np.arange(6.0), 0.5 * np.arange(6.0) - 1.0],
            np.array([[1.0, 1.0], [np.nan, 2.0], [2.0, 1.5], [1.5, 3.0]]),
            np.array([[0.0, 0.0], [1e-3, 0.0], [0.0, 1e-3], [1e-3, 1e-3]]) + 1e6]


def assert_same_ellipse(fast: Ellipse, slow: Ellipse, rel: float) -> None:
    scale = slow.r2
    rounding = 1e-15 * max(abs(slow.cx), abs(slow.cy))   # world coordinates like 1e6 m
    assert fast.cx == pytest.approx(slow.cx, abs=rel * scale + rounding)
    assert fast.cy == pytest.approx(slow.cy, abs=rel * scale + rounding)
    assert fast.r1 == pytest.approx(slow.r1, rel=rel)
    assert fast.r2 == pytest.approx(slow.r2, rel=rel)
    if (slow.r2 - slow.r1) > 1e-6 * slow.r2:   # the angle of a circle means nothing
        turn = abs(fast.theta - slow.theta)
        assert min(turn, math.pi - turn) <= rel * 10.0


# ---------------------------------------------------------------------- MVEE
@pytest.mark.parametrize('options', [{}, {'variant': 'plain'}, {'hull_directions': 0},
                                     {'on_hull': False, 'variant': 'plain'}, {'per_set': True},
                                     {'per_set': True, 'variant': 'plain'}],
                         ids=['default', 'plain', 'qhull', 'all-points', 'per-set',
                              'per-set-plain'])
def test_vectorised_mvee_matches_per_cluster(options):
    rng = np.random.default_rng(21)
    for _ in range(12):
        sets = [random_cluster(rng) for _ in range(int(rng.integers(1, 25)))]
        sets += degenerate_clusters()
        order = rng.permutation(len(sets))
        sets = [sets[k] for k in order]
        fast = mvee_many(sets, MveeConfig(**options))
        slow = mvee_many(sets, MveeConfig(vectorised=False, **options))
        assert len(fast) == len(slow) == len(sets)
        for points, a, b in zip(sets, fast, slow):
            assert_same_ellipse(a, b, 1e-9)
            finite = points[np.all(np.isfinite(points), axis=1)]
            assert a.contains(finite, tol=0.0).all()


def _padded(sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the sets as the batched Khachiyans take them: padded with a set's first point."""
    width = max(len(s) for s in sets)
    px = np.array([np.r_[s[:, 0], np.full(width - len(s), s[0, 0])] for s in sets])
    py = np.array([np.r_[s[:, 1], np.full(width - len(s), s[0, 1])] for s in sets])
    return px, py, np.array([len(s) for s in sets])


@pytest.mark.parametrize('variant', ['away-steps', 'plain'])
def test_rank_one_khachiyan_matches_the_recomputing_one(variant):
    rng = np.random.default_rng(8)
    sets = [rng.normal(size=(int(rng.integers(3, 40)), 2)) * rng.uniform(0.2, 3.0, 2)
            for _ in range(9)]
    px, py, counts = _padded(sets)
    for tol in (0.05, 1e-4):   # 1e-4 runs past the periodic exact refresh
        centres, shapes = khachiyan_rank_one(px, py, counts, tol, 5000, variant)
        for k, (centre, shape) in enumerate(khachiyan_batch(sets, tol, 5000, variant)):
            np.testing.assert_allclose(centres[k], centre, atol=1e-9)
            np.testing.assert_allclose(shapes[k], [shape[0, 0], shape[0, 1], shape[1, 1]],
                                       rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize('variant', ['away-steps', 'plain'])
def test_per_set_khachiyan_matches_the_lock_step(variant):
    # Sets of very different sizes and shapes, so they stop at very different iterations
    # (the lock-step carries the stopped ones along; the per-set loop drops them).
    rng = np.random.default_rng(17)
    sets = [rng.normal(size=(int(rng.integers(3, 40)), 2)) * rng.uniform(0.05, 5.0, 2)
            for _ in range(11)]
    assert min(map(len, sets)) <= PER_SET_MAX_POINTS < max(map(len, sets))   # both paths
    px, py, counts = _padded(sets)
    for tol in (0.05, 1e-4):   # 1e-4 runs past the periodic exact refresh
        lock_centres, lock_shapes = khachiyan_rank_one(px, py, counts, tol, 5000, variant)
        centres, shapes = khachiyan_sets(px, py, counts, tol, 5000, variant)
        np.testing.assert_allclose(centres, lock_centres, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(shapes, lock_shapes, rtol=1e-9, atol=1e-9)


def test_per_set_khachiyan_raises_on_collinear_points_as_the_lock_step():
    line = np.arange(5.0)
    px, py, counts = line[None, :], 2.0 * line[None, :], np.array([5])
    with pytest.raises(np.linalg.LinAlgError):
        khachiyan_rank_one(px, py, counts, 0.05, 100, 'away-steps')
    with pytest.raises(np.linalg.LinAlgError):
        khachiyan_sets(px, py, counts, 0.05, 100, 'away-steps')


# ---------------------------------------------------------------------- refinement
def random_ellipses(rng: np.random.Generator, count: int, spread: float,
                    largest: float = 2.0) -> list[Ellipse]:
    """Return seeded ellipses: centres within ``spread`` [m], semi-axes up to ``largest`` [m]."""
    return [Ellipse.from_axes(*rng.uniform(-spread, spread, 2), rng.uniform(0.05, largest),
                              rng.uniform(0.05, largest), rng.uniform(0.0, np.pi))
            for _ in range(count)]


def test_ratio_upper_bound_is_never_below_the_ratio():
    rng = np.random.default_rng(5)
    for spread in (0.5, 3.0, 10.0):
        ellipses = random_ellipses(rng, 14, spread) + [Ellipse(0.0, 0.0, 0.5, 1.0, 0.3),
                                                       Ellipse(0.0, 0.0, 0.2, 2.0, 1.3)]
        first, second = np.triu_indices(len(ellipses), k=1)
        ratios = volume_ratio_matrix(ellipses)[first, second]
        assert np.all(ratios <= volume_ratio_upper_bounds(ellipses, first, second))


def test_prefiltered_batched_refinement_matches_the_reference_settings():
    rng = np.random.default_rng(13)
    slow_config = RefinementConfig(pair_prefilter=False, batch_solves=False)
    merges = []
    for _ in range(4):   # 2, 11, 1 and 10 merges: partial merging and cascades
        ellipses = random_ellipses(rng, 12, 4.0, 0.6)
        fast, slow = refine_groups(ellipses, RefinementConfig()), refine_groups(ellipses,
                                                                                slow_config)
        assert fast.groups == slow.groups
        assert fast.n_merges == slow.n_merges
        merges.append(fast.n_merges)
        for a, b in zip(fast.ellipses, slow.ellipses):
            assert a.area == pytest.approx(b.area, rel=1e-3)      # solver tolerance
        for merged, group in zip(fast.ellipses, fast.groups):
            for k in group:
                assert max_level_on(ellipses[k], merged, 720) <= 1.0 + 1e-9
    assert 1 <= min(merges) < max(merges)


def test_batched_unions_contain_both_inputs_and_match_single_solves():
    rng = np.random.default_rng(2)
    pairs = []
    for _ in range(6):
        a, b = random_ellipses(rng, 2, 1.0)
        pairs.append((a, b))
    for (a, b), merged in zip(pairs, union_ellipses(pairs)):
        assert max(max_level_on(a, merged, 720), max_level_on(b, merged, 720)) <= 1.0 + 1e-9
        assert merged.area == pytest.approx(union_ellipse(a, b).area, rel=1e-3)


def test_max_levels_on_matches_max_level_on():
    rng = np.random.default_rng(9)
    inners, outers = random_ellipses(rng, 20, 2.0), random_ellipses(rng, 20, 2.0)
    batched = max_levels_on(inners, outers, 64)
    single = [max_level_on(inner, outer, 64) for inner, outer in zip(inners, outers)]
    np.testing.assert_allclose(batched, single, rtol=1e-12)


# ---------------------------------------------------------------------- tracking
def test_batch_kalman_gives_the_filterpy_tracks():
    core = EllipsoidPerception(PerceptionConfig())
    frames = [core.ellipses_only(cloud) for cloud in make_frames(2418, 12, seed=3)]
    frames.insert(6, frames[5][:-2])           # a frame with missing obstacles
    batch, reference = Tracker(TrackerConfig()), Tracker(TrackerConfig(kalman='filterpy'))
    for index, ellipses in enumerate(frames):
        fast, slow = batch.update(ellipses, 0.05 * index), reference.update(ellipses,
                                                                            0.05 * index)
        assert [t.id for t in fast] == [t.id for t in slow]
        for a, b in zip(fast, slow):
            for name in ('cx', 'cy', 'vx', 'vy', 'omega', 'var_vx', 'var_vy', 'var_omega'):
                assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9,
                                                         abs=1e-9)
            assert a.age == b.age


def test_unknown_kalman_backend_is_rejected():
    with pytest.raises(ValueError):
        Tracker(TrackerConfig(kalman='ukf'))


# ---------------------------------------------------------------------- whole pipeline
def reference_stages() -> PerceptionConfig:
    """Return the default clustering with every non-clustering stage as in the reference."""
    config = PerceptionConfig()
    reference = PerceptionConfig.reference()
    config.mvee.vectorised = reference.mvee.vectorised
    config.refinement.pair_prefilter = reference.refinement.pair_prefilter
    config.refinement.batch_solves = reference.refinement.batch_solves
    config.tracker.kalman = reference.tracker.kalman
    return config


@pytest.mark.parametrize('n_points,seed', [(520, 0), (2418, 1)])
def test_fast_stages_give_the_reference_answers_on_fixed_seeds(n_points, seed):
    frames = make_frames(n_points, 6, seed=seed)
    fast, slow = EllipsoidPerception(PerceptionConfig()), EllipsoidPerception(reference_stages())
    for index, cloud in enumerate(frames):
        stamp = 0.05 * index
        fast_tracks, slow_tracks = fast.update(cloud, stamp), slow.update(cloud, stamp)
        assert fast.last_stats.n_clusters == slow.last_stats.n_clusters
        assert fast.last_stats.n_merges == slow.last_stats.n_merges
        assert len(fast_tracks) == len(slow_tracks)
        fast_ellipses = [Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta) for t in fast_tracks]
        slow_ellipses = [Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta) for t in slow_tracks]
        assert covered_mask(fast_ellipses, cloud, tol=0.0).all()
        fast_area = sum(e.area for e in fast_ellipses)
        assert fast_area == pytest.approx(sum(e.area for e in slow_ellipses), rel=0.05)
        assert [t.id for t in fast_tracks] == [t.id for t in slow_tracks]


def test_thread_cap_changes_nothing():
    cloud = make_frames(520, 1, seed=4)[0]
    capped = EllipsoidPerception(PerceptionConfig()).ellipses_only(cloud)
    config = PerceptionConfig()
    config.max_threads = 0
    free = EllipsoidPerception(config).ellipses_only(cloud)
    assert len(capped) == len(free)
    for a, b in zip(capped, free):
        assert_same_ellipse(a, b, 1e-9)
