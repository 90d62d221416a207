"""Alg. 1 and the union SDP (both solvers) against containment and the Khachiyan fallback."""
import logging

import numpy as np
import pytest

from ellipsoid_perception import refinement
from ellipsoid_perception.config import MveeConfig, RefinementConfig
from ellipsoid_perception.geometry import Ellipse, max_level_on, volume_ratio
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.refinement import (fallback_union, refine, refine_groups,
                                             union_ellipse)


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
    """A lower bound on the optimal union area from Khachiyan on boundary samples.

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
