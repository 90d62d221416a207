"""
The segmentation's wrapper-free helpers give numpy's answers (issue 16 speed, bitwise).

``_median`` is ``np.median`` and ``_components`` numbers the components as ``np.unique``'s
inverse of the root labels did (ordered by each component's smallest point index).
"""
from ellipsoid_perception import segmentation
import numpy as np


def test_median_is_numpys_for_odd_and_even_counts():
    rng = np.random.default_rng(3)
    for size in (1, 2, 3, 10, 11, 359, 360):
        values = rng.uniform(0.0, 0.1, size)
        assert segmentation._median(values) == float(np.median(values))
    ties = np.array([0.5, 0.1, 0.5, 0.1])
    assert segmentation._median(ties) == 0.3


def test_components_are_numbered_by_their_smallest_point():
    # 0-3 linked in a chain given backwards, 4 alone, 5-6 linked, 7-9 a star around 9.
    pairs = np.array([[3, 2], [2, 1], [1, 0], [6, 5], [9, 7], [8, 9]])
    labels = segmentation._components(10, pairs)
    np.testing.assert_array_equal(labels, [0, 0, 0, 0, 1, 2, 2, 3, 3, 3])
    assert labels.dtype == np.int64
    np.testing.assert_array_equal(segmentation._components(4, np.zeros((0, 2), dtype=int)),
                                  [0, 1, 2, 3])


def test_components_match_the_unique_numbering_on_random_graphs():
    rng = np.random.default_rng(11)
    for _ in range(20):
        n = int(rng.integers(2, 200))
        pairs = rng.integers(0, n, (int(rng.integers(0, 2 * n)), 2))
        labels = segmentation._components(n, pairs)
        # Reference: union-find roots (smallest index), then np.unique's inverse.
        root = np.arange(n)
        for a, b in pairs:
            ra, rb = a, b
            while root[ra] != ra:
                ra = root[ra]
            while root[rb] != rb:
                rb = root[rb]
            root[max(ra, rb)] = min(ra, rb)
        for i in range(n):
            while root[root[i]] != root[i]:
                root[i] = root[root[i]]
        expected = np.unique(root, return_inverse=True)[1].reshape(-1)
        np.testing.assert_array_equal(labels, expected)
