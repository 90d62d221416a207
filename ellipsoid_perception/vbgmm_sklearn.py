"""
The reference VB-GMM backend: scikit-learn's ``BayesianGaussianMixture``, fitted cold.

``vbgmm_backend='sklearn'`` is the paper-faithful reference the fast backend
(:mod:`ellipsoid_perception.vbgmm`) is checked against. With ``init_by_object`` it needs a start
scikit-learn does not offer (its ``init_params`` are k-means or random): the objects of a coarse
fit, each split into pieces. :func:`given_init_class` therefore subclasses
``BayesianGaussianMixture`` to start from given responsibilities; every update stays sklearn's.
That subclass overrides a private hook (``_initialize_parameters``), so it is kept here, alone,
where a scikit-learn upgrade that breaks it shows up as the reference tests failing.

scikit-learn is imported on first use only: the default (fast) backend never pays for it.
"""
from __future__ import annotations

from dataclasses import dataclass
import functools
from typing import Any
import warnings

from ellipsoid_perception.clusterer_base import contiguous_labels, single_threaded
from ellipsoid_perception.config import ClusteringConfig
from ellipsoid_perception.vbgmm import weight_concentration
from ellipsoid_perception.vbgmm_init import hard_responsibilities, split_by_object
import numpy as np


@functools.lru_cache(maxsize=None)
def given_init_class() -> type:
    """Return ``BayesianGaussianMixture`` that starts from ``init_resp`` when it is set."""
    from sklearn.mixture import BayesianGaussianMixture

    class GivenInitBGM(BayesianGaussianMixture):
        """sklearn's VB-GMM started from given responsibilities ``init_resp`` ``(n, K)``."""

        init_resp: np.ndarray | None = None

        def _initialize_parameters(self, X: np.ndarray, random_state: Any, **kwargs: Any
                                   ) -> None:
            if self.init_resp is None:
                super()._initialize_parameters(X, random_state, **kwargs)
            else:
                self._initialize(X, np.asarray(self.init_resp, dtype=X.dtype))

    return GivenInitBGM


def sklearn_model(config: ClusteringConfig, prior: np.ndarray, n_components: int,
                  mean_precision: float, init_resp: np.ndarray | None = None) -> Any:
    """
    Return an unfitted ``BayesianGaussianMixture`` with the config's priors.

    It is initialised by sklearn's k-means or, if given, by ``init_resp`` ``(n, K)``.

    :param prior: the Wishart covariance prior ``(2, 2)`` [m^2].
    :param mean_precision: the mean precision prior ``beta_0``.
    """
    from sklearn.mixture import BayesianGaussianMixture
    cls = BayesianGaussianMixture if init_resp is None else given_init_class()
    model = cls(
        n_components=n_components, covariance_type='full',
        weight_concentration_prior_type='dirichlet_process',
        weight_concentration_prior=weight_concentration(config, n_components),
        mean_precision_prior=mean_precision,
        covariance_prior=prior, max_iter=config.max_iter, tol=config.tol,
        random_state=config.random_state)
    model.init_resp = init_resp
    return model


def sklearn_kmeans_labels(points: np.ndarray, n_clusters: int, random_state: int
                          ) -> np.ndarray:
    """Return sklearn's ``KMeans(n_init=1)`` labels (the ``'sklearn_kmeans'`` start)."""
    from sklearn.cluster import KMeans
    with warnings.catch_warnings(), single_threaded():
        warnings.simplefilter('ignore')
        return KMeans(n_clusters=n_clusters, n_init=1,
                      random_state=random_state).fit(points).labels_


@dataclass
class SklearnFit:
    """What one reference fit returns."""

    log_resp: np.ndarray   # (n, K) log responsibilities
    weights: np.ndarray    # (K,) mixture weights
    n_iter: int            # VB iterations, the coarse object fit included
    lower_bound: float     # sklearn's ``lower_bound_`` of the final fit


def fit_sklearn(centred: np.ndarray, prior: np.ndarray, n_components: int,
                config: ClusteringConfig) -> SklearnFit:
    """
    Fit the reference VB-GMM cold to ``centred`` points [m].

    With ``init_by_object`` a coarse fit (``object_mean_precision_prior``) finds the objects
    first and the real fit starts from each split into pieces (``split_by_object``).
    """
    from sklearn.exceptions import ConvergenceWarning
    with warnings.catch_warnings(), single_threaded():
        warnings.simplefilter('ignore', ConvergenceWarning)
        init_resp = None
        n_iter = 0
        if config.init_by_object:
            coarse = sklearn_model(config, prior, n_components,
                                   config.object_mean_precision_prior).fit(centred)
            n_iter += int(coarse.n_iter_)
            objects = contiguous_labels(coarse.predict(centred))
            init_resp = hard_responsibilities(
                split_by_object(centred, objects, n_components, config.random_state,
                                config.vbgmm_init_kmeans_iter), n_components)
        model = sklearn_model(config, prior, n_components, config.mean_precision_prior,
                              init_resp).fit(centred)
    with np.errstate(under='ignore'):
        log_resp = np.log(np.maximum(model.predict_proba(centred), 1e-300))
    return SklearnFit(log_resp, model.weights_, n_iter + int(model.n_iter_),
                      float(model.lower_bound_))
