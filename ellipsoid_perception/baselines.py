"""
The paper's baseline clusterers (§VI, Table II) through scikit-learn, with guards for tiny inputs.

Spectral, DBSCAN, affinity propagation, k-means, mean shift and hierarchical clustering, each
in one function ``(points, k, config) -> labels``; the methods that need a cluster count get
``k = min(n_clusters, distinct points)``. scikit-learn is imported on first use.
"""
from __future__ import annotations

from typing import Callable
import warnings

from ellipsoid_perception.clusterer_base import (as_points, contiguous_labels, n_unique,
                                                 single_threaded)
from ellipsoid_perception.config import ClusteringConfig
import numpy as np


def kmeans(points: np.ndarray, k: int, cfg: ClusteringConfig) -> np.ndarray:
    """Return k-means labels (one initialisation)."""
    from sklearn import cluster
    return cluster.KMeans(n_clusters=k, n_init=1,
                          random_state=cfg.random_state).fit_predict(points)


def spectral(points: np.ndarray, k: int, cfg: ClusteringConfig) -> np.ndarray:
    """Return spectral clustering labels on a 10-nearest-neighbour graph."""
    from sklearn import cluster
    n = points.shape[0]
    if k == 1:
        return np.zeros(n, dtype=np.int64)
    n_neighbors = min(10, n - 1)
    return cluster.SpectralClustering(
        n_clusters=k, affinity='nearest_neighbors', n_neighbors=n_neighbors,
        assign_labels='cluster_qr', random_state=cfg.random_state).fit_predict(points)


def dbscan(points: np.ndarray, k: int, cfg: ClusteringConfig) -> np.ndarray:
    """Return DBSCAN labels (-1 for noise); ``k`` is not used."""
    from sklearn import cluster
    return cluster.DBSCAN(eps=cfg.dbscan_eps,
                          min_samples=cfg.dbscan_min_samples).fit_predict(points)


def affinity(points: np.ndarray, k: int, cfg: ClusteringConfig) -> np.ndarray:
    """Return affinity propagation labels; ``k`` is not used."""
    from sklearn import cluster
    return cluster.AffinityPropagation(
        damping=cfg.affinity_damping, max_iter=500,
        random_state=cfg.random_state).fit_predict(points)


def meanshift(points: np.ndarray, k: int, cfg: ClusteringConfig) -> np.ndarray:
    """Return mean-shift labels; bandwidth estimated when the config gives 0; ``k`` unused."""
    from sklearn import cluster
    bandwidth = cfg.meanshift_bandwidth
    if bandwidth <= 0.0:
        bandwidth = float(cluster.estimate_bandwidth(points, quantile=0.3,
                                                     random_state=cfg.random_state))
    if not bandwidth > 0.0:
        bandwidth = 1e-3
    return cluster.MeanShift(bandwidth=bandwidth, bin_seeding=True).fit_predict(points)


def hierarchical(points: np.ndarray, k: int, cfg: ClusteringConfig) -> np.ndarray:
    """Return agglomerative clustering labels with the configured linkage."""
    from sklearn import cluster
    if k == 1:
        return np.zeros(points.shape[0], dtype=np.int64)
    return cluster.AgglomerativeClustering(
        n_clusters=k, linkage=cfg.hierarchical_linkage).fit_predict(points)


BASELINES: dict[str, Callable[[np.ndarray, int, ClusteringConfig], np.ndarray]] = {
    'spectral': spectral, 'dbscan': dbscan, 'affinity': affinity, 'kmeans': kmeans,
    'meanshift': meanshift, 'hierarchical': hierarchical,
}
# As many clusters as distinct points: the answer is known (and spectral's eigensolver
# refuses k >= n).
_KNOWN_AT_K_EQUALS_N = ('kmeans', 'spectral', 'hierarchical')


class SklearnClusterer:
    """One of the paper's baseline methods (``config.method``); no state between frames."""

    def __init__(self, config: ClusteringConfig) -> None:
        self.config = config

    def reset(self) -> None:
        """Keep nothing: baselines have no state between frames."""

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        """Cluster ``points`` ``(n, 2)`` [m]; see :class:`Clusterer`."""
        points = as_points(points)
        n = points.shape[0]
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        distinct = n_unique(points)
        if n < 3 or distinct == 1:
            # Too few points for any method to mean anything: one cluster per distinct point.
            _, inverse = np.unique(points, axis=0, return_inverse=True)
            return contiguous_labels(inverse.reshape(-1))
        with warnings.catch_warnings(), single_threaded():
            warnings.simplefilter('ignore')
            labels = self._labels(points, distinct)
        return contiguous_labels(labels)

    def _labels(self, points: np.ndarray, distinct: int) -> np.ndarray:
        cfg = self.config
        k = max(1, min(cfg.n_clusters, distinct))
        if cfg.method in _KNOWN_AT_K_EQUALS_N and k == distinct:
            return np.unique(points, axis=0, return_inverse=True)[1].reshape(-1)
        if cfg.method not in BASELINES:
            raise ValueError(f'unknown clustering method {cfg.method!r}')
        return BASELINES[cfg.method](points, k, cfg)
