"""
The cold start of the VB-GMM: its initial partition of the points.

A cold fit starts from hard responsibilities: k-means labels of the whole cloud (sklearn's own
start, here a fast seeded numpy k-means), or with ``init_by_object`` every object of a coarse
fit split into about ``n_components / K`` pieces (:func:`split_by_object`). The coarse fit runs
on a strided subsample (:func:`ellipsoid_common.sampling.strided_subsample`).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

_SEED_TABLE_MAX = 96     # seeds up to which k-means++ tabulates all squared distances


def kmeans_labels(points: np.ndarray, n_clusters: int, seed: int, max_iter: int = 10,
                  max_seed_points: int = 256) -> np.ndarray:
    """
    Return k-means labels: k-means++ seeding then at most ``max_iter`` Lloyd steps.

    Vectorised numpy, a few hundred microseconds at 2k points; the VB-GMM iterations refine the
    partition anyway, so the initial one need not be converged.

    :param points: ``(n, 2)`` points [m], ``n >= n_clusters``.
    :param n_clusters: number of centres.
    :param seed: seed of the k-means++ draws.
    :param max_iter: Lloyd iterations cap.
    :param max_seed_points: k-means++ draws its seeds from a subsample of this size when
        ``n > 4 * max_seed_points``.
    """
    rng = np.random.RandomState(seed)
    n = points.shape[0]
    # Seeding on a subsample keeps its cost (a Python loop over centres) independent of n.
    seeds = points if n <= 4 * max_seed_points else \
        points[np.sort(rng.choice(n, max_seed_points, replace=False))]
    n_seeds = seeds.shape[0]
    centres = np.empty((n_clusters, 2))
    first = rng.randint(n_seeds)
    centres[0] = seeds[first]
    squared = _seed_distances(seeds)
    closest = squared(first)
    for k in range(1, n_clusters):
        total = closest.sum()
        if total <= 0.0:
            index = rng.randint(n_seeds)
        else:
            index = int(np.searchsorted(np.cumsum(closest), rng.uniform() * total))
            index = min(index, n_seeds - 1)
        centres[k] = seeds[index]
        closest = np.minimum(closest, squared(index))
    labels = np.full(n, -1)
    points_t = np.ascontiguousarray(points.T)
    for _ in range(max_iter):
        # argmin_k |x - c_k|^2 = argmin_k (|c_k|^2 - 2 x.c_k): one matrix product.
        score = (centres * centres).sum(axis=1)[:, None] - 2.0 * (centres @ points_t)
        new_labels = np.argmin(score, axis=0)
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
        counts = np.bincount(labels, minlength=n_clusters).astype(np.float64)
        sums = np.stack([np.bincount(labels, points[:, 0], n_clusters),
                         np.bincount(labels, points[:, 1], n_clusters)], axis=1)
        used = counts > 0
        centres[used] = sums[used] / counts[used, None]
    return labels


def _seed_distances(seeds: np.ndarray, max_table: int = _SEED_TABLE_MAX
                    ) -> Callable[[int], np.ndarray]:
    """
    Return ``index -> (n,)`` squared distances [m^2] of every seed to seed ``index``.

    Up to ``max_table`` seeds the whole table is made in one pass and a row is a lookup (the
    same numbers as the per-centre ``np.sum((seeds - seeds[index]) ** 2, axis=1)``: the same
    two squares added), which saves a few numpy calls per centre of the k-means++ loop (~20 %
    of a cold start's k-means at the 30 returns of a Neato frame); above it the table costs
    more than it saves (measured: break-even near 100 seeds).
    """
    if seeds.shape[0] > max_table:
        return lambda index: np.sum((seeds - seeds[index]) ** 2, axis=1)
    table = np.sum((seeds[:, None, :] - seeds[None, :, :]) ** 2, axis=2)
    return table.__getitem__


def split_by_object(points: np.ndarray, labels: np.ndarray, n_components: int, seed: int,
                    max_iter: int = 10) -> np.ndarray:
    """
    Return labels ``0..n_components-1`` splitting each cluster of ``labels`` by k-means.

    The ``n_components`` pieces are shared out evenly over the ``K`` clusters (the larger
    clusters get the remainder), never more pieces than a cluster has points. This is the
    initial partition of :class:`VBGMMClusterer`'s ``init_by_object`` cold start: every
    object found by a coarse fit starts over-segmented into ~n_components/K pieces, whereas
    k-means on the whole map spends nearly all centres on the long walls (measured on Map-5:
    25-27 of 30 on the walls, one on each plus-shape, for every bar length up to 5 m).

    :param points: ``(n, 2)`` points [m].
    :param labels: ``(n,)`` contiguous labels ``0..K-1`` of the coarse partition.
    :param n_components: total number of pieces (>= K).
    :param seed: seed of the k-means draws.
    :param max_iter: Lloyd iterations cap per cluster.
    """
    ids, sizes = np.unique(labels, return_counts=True)
    pieces = np.full(ids.shape[0], n_components // ids.shape[0])
    pieces[np.argsort(-sizes, kind='stable')[:n_components - int(pieces.sum())]] += 1
    pieces = np.minimum(pieces, sizes)
    out = np.empty(labels.shape[0], dtype=np.int64)
    start = 0
    for cluster, k in zip(ids, pieces):
        members = labels == cluster
        out[members] = start + (kmeans_labels(points[members], int(k), seed, max_iter)
                                if k > 1 else 0)
        start += int(k)
    return out


def hard_responsibilities(labels: np.ndarray, n_components: int) -> np.ndarray:
    """Return the one-hot ``(n, n_components)`` responsibilities of ``labels``."""
    resp = np.zeros((labels.shape[0], n_components))
    resp[np.arange(labels.shape[0]), labels] = 1.0
    return resp
