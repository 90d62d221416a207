"""
Clustering of a 2-D point cloud before Khachiyan (§IV.A): pick the method the config names.

The default is a variational Bayesian Gaussian mixture with a Dirichlet-process prior and at
most ``n_components_max`` = 30 components (Table I), with two interchangeable backends:

- ``'sklearn'``: scikit-learn's ``BayesianGaussianMixture``, fitted cold every frame, the
  paper-faithful reference (:mod:`ellipsoid_perception.vbgmm_sklearn`);
- ``'fast'``: the same update equations and priors written for 2-D data
  (:mod:`ellipsoid_perception.vbgmm`), warm-started each frame from the previous frame's
  variational parameters and restarted cold periodically
  (:mod:`ellipsoid_perception.vbgmm_restarts`).

The paper's baselines (spectral, DBSCAN, affinity propagation, k-means, mean shift,
hierarchical) are in :mod:`ellipsoid_perception.baselines`. Every clusterer returns contiguous
labels ``0..K-1`` (:mod:`ellipsoid_perception.clusterer_base`).

Rerun the speed figures with ``ellipsoid-nav bench clustering``.
"""
from __future__ import annotations

from ellipsoid_perception.baselines import BASELINES, SklearnClusterer
from ellipsoid_perception.clusterer_base import Clusterer
from ellipsoid_perception.config import ClusteringConfig
from ellipsoid_perception.vbgmm_restarts import VBGMMClusterer


def make_clusterer(config: ClusteringConfig) -> Clusterer:
    """Return the clusterer ``config.method`` names ('vbgmm' or a scikit-learn baseline)."""
    if config.method == 'vbgmm':
        if config.vbgmm_backend not in ('fast', 'sklearn'):
            raise ValueError(f'unknown vbgmm_backend {config.vbgmm_backend!r}')
        if config.vbgmm_init not in ('fast_kmeans', 'sklearn_kmeans'):
            raise ValueError(f'unknown vbgmm_init {config.vbgmm_init!r}')
        return VBGMMClusterer(config)
    if config.method in BASELINES:
        return SklearnClusterer(config)
    raise ValueError(f'unknown clustering method {config.method!r}')
