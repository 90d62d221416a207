"""
NearestPoints answers as cKDTree does, on its brute-force path and on its tree path.

The registration and the point-overlap matching swapped cKDTree for it to save its fixed
per-call cost on small point sets; their results must not change.
"""
from ellipsoid_perception.nearest import NearestPoints
import numpy as np
import pytest
from scipy.spatial import cKDTree


def _clouds(seed: int, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Return n indexed points on a noisy arc and m query points around them [m]."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0.0, 1.5, n)
    points = np.column_stack((3.0 * np.cos(angle), 3.0 * np.sin(angle)))
    points += rng.normal(0.0, 0.01, points.shape)
    queries = points[rng.integers(0, n, m)] + rng.normal(0.0, 0.15, (m, 2))
    return points, queries


@pytest.mark.parametrize('pairs', [0, 10 ** 9])          # tree path, brute-force path
@pytest.mark.parametrize('n, m', [(1, 5), (7, 3), (40, 25), (170, 90)])
def test_nearest_matches_ckdtree_with_and_without_gate(pairs: int, n: int, m: int) -> None:
    points, queries = _clouds(n + m, n, m)
    tree, ours = cKDTree(points), NearestPoints(points, brute_force_pairs=pairs)
    for bound in (np.inf, 0.1):
        want_d, want_i = tree.query(queries, distance_upper_bound=bound)
        got_d, got_i = ours.query(queries, distance_upper_bound=bound)
        assert got_d.shape == want_d.shape and got_i.dtype.kind == 'i'
        np.testing.assert_array_equal(np.isinf(got_d), np.isinf(want_d))
        np.testing.assert_allclose(got_d[np.isfinite(want_d)], want_d[np.isfinite(want_d)],
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(got_i, want_i)
        if bound < np.inf:          # some inside, some beyond: both branches seen
            assert np.isinf(got_d).any() and np.isfinite(got_d).any()
            assert np.all(got_i[np.isinf(got_d)] == n)


@pytest.mark.parametrize('pairs', [0, 10 ** 9])
def test_k_nearest_in_increasing_distance(pairs: int) -> None:
    points, queries = _clouds(3, 60, 60)
    want_d, want_i = cKDTree(points).query(points, k=5)
    got_d, got_i = NearestPoints(points, brute_force_pairs=pairs).query(points, k=5)
    assert got_d.shape == (60, 5)
    np.testing.assert_allclose(got_d, want_d, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(got_i, want_i)
    assert np.all(np.diff(got_d, axis=1) >= 0.0)


def test_a_neighbour_exactly_at_the_bound_is_beyond_it() -> None:
    ours = NearestPoints(np.array([[0.0, 0.0]]))
    distance, index = ours.query(np.array([[0.25, 0.0], [0.0, 0.1]]), distance_upper_bound=0.25)
    assert np.isinf(distance[0]) and index[0] == 1     # as cKDTree: strictly closer only
    assert distance[1] == pytest.approx(0.1) and index[1] == 0


@pytest.mark.parametrize('n', [12, 90])      # one full sort; k rounds of argmin
def test_k_nearest_with_ties_in_the_stable_sort_order(n: int) -> None:
    # Points on a 0.1 m grid: many exactly equidistant neighbours. Both ways of finding the
    # k nearest must give the stable sort's indices (the first of equal ones first).
    rng = np.random.default_rng(n)
    points = rng.integers(0, 6, (n, 2)) * 0.1
    queries = rng.integers(0, 6, (n, 2)) * 0.1
    got_d, got_i = NearestPoints(points, brute_force_pairs=10 ** 9).query(queries, k=5)
    squared = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
    want_i = np.argsort(squared, axis=1, kind='stable')[:, :5]
    np.testing.assert_array_equal(got_i, want_i)
    np.testing.assert_allclose(got_d, np.sqrt(np.take_along_axis(squared, want_i, axis=1)),
                               rtol=1e-12, atol=1e-15)
    assert (np.diff(got_d, axis=1) == 0.0).any()          # ties were there to order


@pytest.mark.parametrize('pairs', [0, 10 ** 9])          # tree path, brute-force path
@pytest.mark.parametrize('n, m', [(7, 3), (40, 25), (170, 90)])
def test_pairing_and_indices_give_what_query_gives(pairs: int, n: int, m: int) -> None:
    # The registration's shortcuts: which rows pair within the gate (and with which point),
    # and the k nearest indices of the surface normals, without the distances.
    points, queries = _clouds(n * m, n, m)
    ours = NearestPoints(points, brute_force_pairs=pairs)
    distance, index = ours.query(queries, distance_upper_bound=0.1)
    got_index, paired = ours.nearest_within(queries, 0.1)
    np.testing.assert_array_equal(paired, np.isfinite(distance))
    assert paired.any() and not paired.all()
    np.testing.assert_array_equal(got_index[paired], index[paired])
    k = min(5, n)
    np.testing.assert_array_equal(ours.nearest_indices(points, k), ours.query(points, k=k)[1])
