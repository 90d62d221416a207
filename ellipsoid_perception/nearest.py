"""
Nearest-point queries on the small point sets of one obstacle: brute force, or a k-d tree.

The registration and the point-overlap matching (:mod:`ellipsoid_perception.registration`,
:mod:`ellipsoid_perception.tracking`) ask, many times per frame, for the nearest of a few tens
of a track's points. ``scipy.spatial.cKDTree`` costs ~50 us to build and ~50-70 us per query
whatever the size (argument handling, output allocation), which made those queries the largest
part of a laser frame (measured: ~40 % of ``perception_lidar.yaml``'s frame time in
registration, most of it in queries of 3-170 points). Comparing every pair is exact and, up to
:data:`BRUTE_FORCE_PAIRS` pairs, several times cheaper; above it :class:`NearestPoints` builds
the tree once and uses it.

The answers are ``cKDTree.query``'s: the same distances (the same squared differences summed,
then the root), the same ``inf`` distance and index ``len(points)`` for a point with no
neighbour closer than ``distance_upper_bound`` (strictly closer, as there), the ``k`` nearest
in increasing distance. Only the order of exactly equidistant neighbours may differ.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# Query points x indexed points up to which every pair is compared (above: the k-d tree).
# Brute force was cheaper up to ~10^4 pairs (a k-d tree built once and queried 4 times, as in a
# registration, against 4 brute-force queries); on recorded laser registrations (issue 16,
# 1385 best_motion calls, 13 % of whose pairings went to the tree at 8192) 20000 took ~4 % off
# the registration time with the same motions, bitwise; above it the tree's log n wins.
BRUTE_FORCE_PAIRS = 20000
# k nearest by k argmin rounds where k times this is below the points (else one full sort;
# measured: 5 of 40 points about even, 5 of 90 ~6x cheaper by rounds).
_ROUNDS_PER_SORT = 8
_MINIMUM = np.minimum.reduce


class NearestPoints:
    """
    The points to search, answering ``query`` as ``cKDTree(points).query`` does.

    :param points: (n, 2) points [m].
    :param brute_force_pairs: largest ``queries x n`` answered by comparing every pair.
    """

    def __init__(self, points: np.ndarray, brute_force_pairs: int = BRUTE_FORCE_PAIRS) -> None:
        self.data = np.asarray(points, dtype=float).reshape(-1, 2)
        self.n = self.data.shape[0]
        self._x, self._y = self.data[None, :, 0], self.data[None, :, 1]    # (1, n) each
        self._brute_force_pairs = int(brute_force_pairs)
        self._tree: cKDTree | None = None

    def query(self, x: np.ndarray, k: int = 1, distance_upper_bound: float = np.inf
              ) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the distances [m] and indices of the ``k`` nearest points of each row of ``x``.

        Shapes as ``cKDTree.query``: (m,) each for ``k == 1``, else (m, k); ``k`` must not
        exceed the number of points. A neighbour not strictly closer than
        ``distance_upper_bound`` is reported as distance ``inf`` and index ``n``.
        """
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        if self._use_tree(x):
            return self._tree_query(x, k, distance_upper_bound)
        squared = self._squared(x)
        if k == 1:
            index = squared.argmin(axis=1)
            distance = np.sqrt(squared.min(axis=1))       # the entry argmin found
        else:
            index = _smallest_first(squared, k)
            distance = np.sqrt(np.take_along_axis(squared, index, axis=1))
        if distance_upper_bound != np.inf:
            within = distance < distance_upper_bound
            if not within.all():
                distance = np.where(within, distance, np.inf)
                index = np.where(within, index, self.n)
        return distance, index

    def nearest_within(self, x: np.ndarray, bound: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the nearest point's index per row of ``x`` and whether it is closer than ``bound``.

        :meth:`query` with ``k = 1`` for a caller that needs only which rows pair (the
        registration, several times per track and frame): the same comparisons on the same
        squared distances, without building the ``inf`` distances and ``n`` indices of the
        unpaired rows (their index is the nearest point's, not ``n``). ``x`` must be an
        (m, 2) float array.
        """
        if self._use_tree(x):
            distance, index = self._tree_query(x, 1, bound)
            return index, np.isfinite(distance)
        squared = self._squared(x)      # .min(axis=1) is this reduction behind a wrapper
        return squared.argmin(axis=1), np.sqrt(_MINIMUM(squared, axis=1)) < bound

    def nearest_indices(self, x: np.ndarray, k: int) -> np.ndarray:
        """Return :meth:`query`'s (m, k) indices alone (``x`` an (m, 2) float array, k > 1)."""
        if self._use_tree(x):
            return self._tree_query(x, k, np.inf)[1]
        return _smallest_first(self._squared(x), k)

    def _use_tree(self, x: np.ndarray) -> bool:
        """Tell whether ``x``'s queries go to the k-d tree (too many pairs, or no points)."""
        return x.shape[0] * self.n > self._brute_force_pairs or self.n == 0

    def _squared(self, x: np.ndarray) -> np.ndarray:
        """Return the (m, n) squared distances ``dx^2 + dy^2`` of ``x``'s rows to the points."""
        squared = x[:, :1] - self._x                                    # (m, n): dx
        squared *= squared
        dy = x[:, 1:] - self._y
        dy *= dy
        squared += dy
        return squared

    def _tree_query(self, x: np.ndarray, k: int, distance_upper_bound: float
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Answer with the k-d tree (built on first use)."""
        if self._tree is None:
            self._tree = cKDTree(self.data)
        return self._tree.query(x, k=k, distance_upper_bound=distance_upper_bound)


def _smallest_first(squared: np.ndarray, k: int) -> np.ndarray:
    """
    Return ``np.argsort(squared, axis=1, kind='stable')[:, :k]`` for finite ``squared``.

    For a few of many columns (the surface normals' 5 nearest of up to ~90 points) ``k``
    rounds of ``argmin`` (the first of equal entries, then that entry is set to ``inf``) give
    the same indices in the same order, ties included, ~6x cheaper than the full sort at 90.
    """
    if k * _ROUNDS_PER_SORT >= squared.shape[1]:
        return np.argsort(squared, axis=1, kind='stable')[:, :k]
    work = squared.copy()
    rows = np.arange(squared.shape[0])
    index = np.empty((squared.shape[0], k), dtype=np.intp)
    for column in range(k):
        index[:, column] = nearest = work.argmin(axis=1)
        work[rows, nearest] = np.inf
    return index
