"""Alg. 1 and the union SDP (both solvers) against containment and the Khachiyan fallback."""
import logging

from ellipsoid_perception import refinement
from ellipsoid_perception.config import MveeConfig, RefinementConfig
from ellipsoid_perception.geometry import Ellipse, max_level_on, volume_ratio
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.refinement import (fallback_union, refine, refine_groups,
                                             union_ellipse)
import numpy as np
import pytest


def random_pairs(count: int, seed: int) -> list[tuple[Ellipse, Ellipse]]:
    """Random pairs: overlapping, touching and apart, thin and round, any pose."""
    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(count):
        first = Ellipse.from_axes(*rng.uniform(-3, 3, 2), rng.uniform(0.1, 2.0),
                                  rng.uniform(0.03, 1.0), rng.uniform(0, np.pi))
        second = Ellipse.from_axes(*rng.uniform(-3, 3, 2), rng.uniform(0.1, 2.0),
                                   rng.uniform(0.03, 1.0), rng.uniform(0, np.pi))
        pairs.append((first, second))
    return pairs


PAIRS = random_pairs(6, seed=1) + [
    (Ellipse(0.0, 0.0, 0.1, 1.0, 0.0), Ellipse(2.0, 0.0, 0.1, 1.0, 0.0)),        # touching bars
    (Ellipse(1e6, -1e6, 0.2, 1.0, 0.4), Ellipse(1e6 + 1.5, -1e6 + 0.5, 0.3, 0.8, 1.0)),
]


def optimum_lower_bound(e1: Ellipse, e2: Ellipse) -> float:
    """
    Return a lower bound on the optimal union area from Khachiyan on boundary samples.

    The samples lie in the union, so their MVEE is no larger than the union's; Khachiyan with
    away steps at tolerance 1e-3 is within ``(1 + 1e-3)^(3/2)`` of the samples' MVEE.
    """
    points = np.vstack((e1.boundary(360), e2.boundary(360)))
    config = MveeConfig(tolerance=1e-3, max_iter=100000, hull_directions=0)
    return mvee(points, config).area / (1.0 + 1e-3) ** 1.5


@pytest.fixture(scope='module')
def unions():
    return {solver: [union_ellipse(a, b, solver) for a, b in PAIRS]
            for solver in refinement.SOLVERS}


@pytest.mark.parametrize('solver', refinement.SOLVERS)
def test_union_contains_both_inputs(unions, solver):
    for (a, b), merged in zip(PAIRS, unions[solver]):
        assert merged.is_finite()
        assert max_level_on(a, merged, 720) <= 1.0 + 1e-9
        assert max_level_on(b, merged, 720) <= 1.0 + 1e-9
        assert merged.contains(np.vstack((a.boundary(500), b.boundary(500))), tol=0.0).all()


@pytest.mark.parametrize('solver', refinement.SOLVERS)
def test_union_is_no_larger_than_the_fallback_and_near_optimal(unions, solver):
    for (a, b), merged in zip(PAIRS, unions[solver]):
        assert merged.area <= fallback_union(a, b).area * (1.0 + 1e-4)
        assert merged.area >= optimum_lower_bound(a, b) * (1.0 - 1e-6)


def test_clarabel_direct_matches_cvxpy(unions):
    for direct, reference in zip(unions['clarabel'], unions['cvxpy']):
        assert direct.area == pytest.approx(reference.area, rel=0.01)
        assert direct.area == pytest.approx(reference.area, rel=1e-5)   # in fact much closer
        np.testing.assert_allclose(direct.center, reference.center,
                                   atol=1e-4 * (1 + reference.r2))


def test_union_of_nested_or_equal_ellipses_is_the_outer_one():
    outer = Ellipse(1.0, 2.0, 0.5, 2.0, 0.3)
    inner = Ellipse(1.2, 2.1, 0.2, 0.5, 1.0)
    for solver in refinement.SOLVERS:
        for merged in (union_ellipse(outer, inner, solver), union_ellipse(outer, outer, solver)):
            assert merged.area == pytest.approx(outer.area, rel=1e-5)
            assert (merged.cx, merged.cy) == (pytest.approx(1.0, abs=1e-5),
                                              pytest.approx(2.0, abs=1e-5))


def test_solver_failure_falls_back_and_logs(monkeypatch, caplog):
    def broken(*_):
        raise refinement.UnionSolverError('simulated failure')

    monkeypatch.setattr(refinement, '_solve_clarabel', broken)
    a, b = PAIRS[-2]
    with caplog.at_level(logging.WARNING, logger='ellipsoid_perception.refinement'):
        merged = union_ellipse(a, b, 'clarabel')
    assert 'simulated failure' in caplog.text
    assert max(max_level_on(a, merged), max_level_on(b, merged)) <= 1.0 + 1e-9
    assert merged.area == pytest.approx(fallback_union(a, b).area)


def test_unknown_solver_is_rejected():
    with pytest.raises(ValueError):
        union_ellipse(*PAIRS[0], solver='mosek')


def test_touching_collinear_bars_merge_into_one():
    left, right = Ellipse(0.0, 0.0, 0.1, 1.0, 0.0), Ellipse(2.0, 0.0, 0.1, 1.0, 0.0)
    assert volume_ratio(left, right) >= RefinementConfig().merge_threshold
    result = refine_groups([left, right], RefinementConfig())
    assert len(result.ellipses) == 1 and result.n_merges == 1
    assert sorted(result.groups[0]) == [0, 1]
    merged = result.ellipses[0]
    # Along the bars, centred between them; longer than 2 (a 2-long one would have to be
    # fatter to hold the bars' width at their centres, and is not the smallest).
    assert 2.0 < merged.r2 < 2.3 and 0.1 < merged.r1 < 0.13
    assert min(merged.theta, np.pi - merged.theta) == pytest.approx(0.0, abs=1e-4)
    assert (merged.cx, merged.cy) == (pytest.approx(1.0, abs=1e-5), pytest.approx(0, abs=1e-5))


def test_separated_or_crossing_ellipses_stay_apart():
    far = [Ellipse(0.0, 0.0, 0.2, 1.5, 0.3), Ellipse(8.0, 3.0, 0.2, 1.5, 1.2)]
    plus = [Ellipse(0.0, 0.0, 0.1, 1.0, 0.0), Ellipse(0.0, 0.0, 0.1, 1.0, np.pi / 2)]
    for items in (far, plus):
        assert refine(items, RefinementConfig()) == items


def test_passes_repeat_until_the_count_stops_changing():
    bars = [Ellipse(2.0 * k, 0.0, 0.1, 1.0, 0.0) for k in range(4)]   # a row of four
    result = refine_groups(bars, RefinementConfig())
    assert len(result.ellipses) == 1
    assert result.n_passes >= 2 and result.n_merges == 3
    assert sorted(result.groups[0]) == [0, 1, 2, 3]
    for bar in bars:
        assert max_level_on(bar, result.ellipses[0]) <= 1.0 + 1e-9
    one_pass = refine_groups(bars, RefinementConfig(max_passes=1))
    assert len(one_pass.ellipses) == 2


def test_disabled_or_trivial_refinement_is_identity():
    items = [Ellipse(0.0, 0.0, 0.1, 1.0, 0.0), Ellipse(2.0, 0.0, 0.1, 1.0, 0.0)]
    assert refine(items, RefinementConfig(enabled=False)) == items
    assert refine(items[:1], RefinementConfig()) == items[:1]
    assert refine([], RefinementConfig()) == []


# ---------------------------------------------------------------------- union reuse
def _rigidly_moved(ellipse: Ellipse, angle: float, shift: tuple[float, float]) -> Ellipse:
    c, s = np.cos(angle), np.sin(angle)
    return Ellipse.from_axes(c * ellipse.cx - s * ellipse.cy + shift[0],
                             s * ellipse.cx + c * ellipse.cy + shift[1],
                             ellipse.r2, ellipse.r1, ellipse.theta + angle)


def _same_ellipse(a: Ellipse, b: Ellipse, tol: float) -> bool:
    scale = max(a.r2, b.r2)
    return (np.hypot(a.cx - b.cx, a.cy - b.cy) <= tol * scale
            and abs(a.area - b.area) <= tol * b.area
            and max_level_on(a, b) <= 1.0 + tol and max_level_on(b, a) <= 1.0 + tol)


def test_a_congruent_pair_reuses_last_frames_union_moved_rigidly():
    from ellipsoid_perception.refinement import UnionCache, union_ellipses
    cache = UnionCache(tolerance=1e-6)
    pair = (Ellipse(0.0, 0.0, 0.1, 0.6, 0.3), Ellipse(0.5, 0.4, 0.15, 0.5, 1.2))
    first = union_ellipses([pair], cache=cache)[0]
    assert (cache.hits, cache.misses) == (0, 1)
    cache.next_frame()
    moved = tuple(_rigidly_moved(e, 0.4, (3.0, -1.0)) for e in pair)
    reused = union_ellipses([moved[::-1]], cache=cache)[0]     # order does not matter
    assert cache.hits == 1
    fresh = union_ellipse(*moved)
    # a fresh solve of the moved pair agrees to the solver's accuracy (~1e-5 in the optimum's
    # flat directions at Clarabel's default 1e-8 gap)
    assert _same_ellipse(reused, fresh, 1e-4)
    for inner in moved:                                        # still checked for containment
        assert max_level_on(inner, reused) <= 1.0
    assert first.area == pytest.approx(fresh.area, rel=1e-5)


def test_a_changed_pair_or_an_old_frame_is_solved_again():
    from ellipsoid_perception.refinement import UnionCache, union_ellipses
    cache = UnionCache(tolerance=1e-6)
    pair = (Ellipse(0.0, 0.0, 0.1, 0.6, 0.3), Ellipse(0.5, 0.4, 0.15, 0.5, 1.2))
    union_ellipses([pair], cache=cache)
    cache.next_frame()
    grown = (pair[0], Ellipse(0.5, 0.4, 0.15, 0.5 * 1.001, 1.2))   # one point more, say
    merged = union_ellipses([grown], cache=cache)[0]
    assert cache.hits == 0 and cache.misses == 2
    assert _same_ellipse(merged, union_ellipse(*grown), 1e-4)
    cache.next_frame()
    cache.next_frame()                                 # entries live one frame only
    union_ellipses([pair], cache=cache)
    assert cache.hits == 0


def test_pipeline_reuse_gives_the_same_ellipses_as_solving_every_merge():
    from ellipsoid_tools.clustering_bench import map_frames
    from ellipsoid_perception.config import PerceptionConfig
    from ellipsoid_perception.pipeline import EllipsoidPerception
    reuse, solve = PerceptionConfig(), PerceptionConfig()
    solve.refinement.reuse_unions = False
    fast, slow = EllipsoidPerception(reuse), EllipsoidPerception(solve)
    reused = merges = 0
    for cloud in map_frames(6)['map-1']:
        with_reuse, without = fast.ellipses_only(cloud), slow.ellipses_only(cloud)
        reused += fast.last_stats.n_unions_reused
        merges += fast.last_stats.n_merges
        assert len(with_reuse) == len(without)
        assert sorted(e.area for e in with_reuse) == pytest.approx(
            sorted(e.area for e in without), rel=1e-4)
    assert merges > 0 and reused > merges // 2     # most merges of a rigid map are reused


def test_a_merge_whose_union_its_parts_barely_fill_is_undone():
    """
    Check that a merge whose union its parts barely fill is undone.

    Two thin ellipses crossing at an angle fill their bounding box well enough for the OBB
    ratio, but their union ellipse has to be far larger than both (a random search over pairs
    found this one: ratio 0.61, fill 0.53).
    """
    first = Ellipse(0.0, 0.0, 0.41, 1.44, 0.0)
    second = Ellipse(0.02, -0.49, 0.29, 1.54, 2.27)
    assert volume_ratio(first, second) >= 0.6                     # Alg. 1 alone merges them
    paper = refine_groups([first, second], RefinementConfig(union_fill_threshold=0.0))
    assert len(paper.ellipses) == 1
    fill = (first.area + second.area) / paper.ellipses[0].area
    assert fill < 0.58
    ours = refine_groups([first, second], RefinementConfig())
    assert len(ours.ellipses) == 2 and ours.n_rejected == 1 and ours.n_merges == 0
    # two halves of one bar fill their union well: still merged
    halves = [Ellipse(-0.5, 0.0, 0.2, 0.55, 0.0), Ellipse(0.5, 0.0, 0.2, 0.55, 0.0)]
    assert len(refine_groups(halves, RefinementConfig()).ellipses) == 1
