"""Clustering of a 2-D point cloud before Khachiyan (§IV.A): VB-GMM and the paper's baselines.

Every clusterer returns labels that are all >= 0 and contiguous ``0..K-1`` so the next stage can
fit one ellipse per label and every point stays covered: empty mixture components are dropped and
noise points (DBSCAN) become singleton clusters.

The default is a variational Bayesian Gaussian mixture with a Dirichlet-process prior and at most
``n_components_max`` = 30 components (Table I). Two interchangeable backends:

- ``'sklearn'``: :class:`sklearn.mixture.BayesianGaussianMixture`, fitted cold every frame. This
  is the paper-faithful reference.
- ``'fast'``: :class:`FastVBGMM`, the same update equations and priors as scikit-learn's
  ``BayesianGaussianMixture`` (``covariance_type='full'``, ``'dirichlet_process'``) written for
  2-D data with closed-form 2x2 determinants, inverses and Cholesky factors, so one iteration is a
  handful of array operations instead of loops over components. It warm-starts each frame from
  the previous frame's variational parameters and restarts cold periodically, because a
  component that died (took no points) never takes points again.

Rerun the speed figures with ``python -m ellipsoid_perception.clustering``.
"""
from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.special import betaln, digamma, gammaln

from ellipsoid_common.sampling import strided_subsample
from ellipsoid_perception.config import ClusteringConfig

_LOG = logging.getLogger(__name__)

_EPS = float(np.finfo(np.float64).eps)
_LOG_2PI = float(np.log(2.0 * np.pi))
_REG_COVAR = 1e-6          # sklearn's default reg_covar [m^2]
_DEGENERATE_PRIOR = 1e-6   # [m^2] added to a singular cloud covariance (collinear/duplicates)
_LOG_RESP_FLOOR = -500.0   # smallest log responsibility kept (see FastVBGMM.e_step)


class Clusterer(Protocol):
    """What the pipeline needs from a clustering method."""

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        """Return one label per point: ints >= 0, contiguous ``0..K-1``.

        :param points: ``(n, 2)`` finite points [m].
        """

    def reset(self) -> None:
        """Forget any state carried between frames (warm starts)."""


# --------------------------------------------------------------------------------------------
# Label hygiene shared by every method
# --------------------------------------------------------------------------------------------

def contiguous_labels(labels: np.ndarray) -> np.ndarray:
    """Map labels to ``0..K-1``; each negative (noise) label becomes its own singleton cluster.

    :param labels: ``(n,)`` integer labels, negative for noise.
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    noise = labels < 0
    if noise.any():
        start = labels.max(initial=-1) + 1
        labels[noise] = start + np.arange(int(noise.sum()))
    _, inverse = np.unique(labels, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64)


def single_threaded() -> Any:
    """Context limiting OpenMP/BLAS pools to one thread while scikit-learn runs.

    Same results; on a shared 2-core machine the OpenMP workers of sklearn's KMeans spin-wait
    and made the reference VB-GMM 10-40x slower (measured) and everything after it slower too.
    """
    from threadpoolctl import threadpool_limits
    return threadpool_limits(limits=1)


def _as_points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f'points must have shape (n, 2), got {points.shape}')
    return points


def _n_unique(points: np.ndarray) -> int:
    return int(np.unique(points, axis=0).shape[0])


# --------------------------------------------------------------------------------------------
# VB-GMM priors (identical for both backends)
# --------------------------------------------------------------------------------------------

def covariance_prior(points: np.ndarray, scale: float) -> np.ndarray:
    """Return the Wishart covariance prior ``(2, 2)`` [m^2].

    ``scale > 0`` gives ``scale * I`` (small values stop distant parts of the map sharing one
    component); ``scale == 0`` gives scikit-learn's default, the cloud covariance
    ``np.cov(points.T)``, plus a tiny isotropic term only when that is singular (collinear
    points, duplicates), where scikit-learn would fail its Cholesky factorisation.

    :param points: ``(n, 2)`` points [m].
    :param scale: isotropic prior [m^2], 0 for the cloud covariance.
    """
    if scale > 0.0:
        return scale * np.eye(2)
    if points.shape[0] < 2:
        return _DEGENERATE_PRIOR * np.eye(2)
    prior = np.atleast_2d(np.cov(points.T))
    trace = float(np.trace(prior))
    det = float(np.linalg.det(prior))
    if not det > 1e-12 * max(trace, _DEGENERATE_PRIOR) ** 2:
        prior = prior + max(_DEGENERATE_PRIOR, 1e-6 * trace) * np.eye(2)
    return prior


def weight_concentration(config: ClusteringConfig, n_components: int) -> float:
    """Return the Dirichlet-process concentration gamma (0 in the config -> 1/n_components)."""
    if config.weight_concentration_prior > 0.0:
        return float(config.weight_concentration_prior)
    return 1.0 / n_components


# --------------------------------------------------------------------------------------------
# Fast k-means initialisation (deterministic, seeded)
# --------------------------------------------------------------------------------------------

def kmeans_labels(points: np.ndarray, n_clusters: int, seed: int, max_iter: int = 10,
                  max_seed_points: int = 256) -> np.ndarray:
    """Return k-means labels: k-means++ seeding then at most ``max_iter`` Lloyd steps.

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
    centres[0] = seeds[rng.randint(n_seeds)]
    closest = np.sum((seeds - centres[0]) ** 2, axis=1)
    for k in range(1, n_clusters):
        total = closest.sum()
        if total <= 0.0:
            index = rng.randint(n_seeds)
        else:
            index = int(np.searchsorted(np.cumsum(closest), rng.uniform() * total))
            index = min(index, n_seeds - 1)
        centres[k] = seeds[index]
        closest = np.minimum(closest, np.sum((seeds - centres[k]) ** 2, axis=1))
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


def split_by_object(points: np.ndarray, labels: np.ndarray, n_components: int, seed: int,
                    max_iter: int = 10) -> np.ndarray:
    """Return labels ``0..n_components-1`` splitting each cluster of ``labels`` by k-means.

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


# --------------------------------------------------------------------------------------------
# The fast VB-GMM
# --------------------------------------------------------------------------------------------

@dataclass
class VariationalParameters:
    """The variational posterior of a DP mixture of 2-D Gaussians (sklearn's naming in brackets).

    Covariances are stored as their three distinct entries so every 2x2 operation is closed-form
    and vectorised over components.
    """

    alpha: np.ndarray          # (K,) first Beta parameter of the stick [weight_concentration_[0]]
    beta_stick: np.ndarray     # (K,) second Beta parameter [weight_concentration_[1]]
    mean_precision: np.ndarray  # (K,) [mean_precision_]
    means: np.ndarray          # (K, 2) [means_], in the frame of ``origin``
    dof: np.ndarray            # (K,) Wishart degrees of freedom [degrees_of_freedom_]
    cov_xx: np.ndarray         # (K,) [covariances_[:, 0, 0]]
    cov_xy: np.ndarray         # (K,) [covariances_[:, 0, 1]]
    cov_yy: np.ndarray         # (K,) [covariances_[:, 1, 1]]

    @property
    def n_components(self) -> int:
        return int(self.alpha.shape[0])

    def weights(self) -> np.ndarray:
        """Expected mixture weights (sklearn's ``weights_``)."""
        total = self.alpha + self.beta_stick
        tail = self.beta_stick / total
        weights = self.alpha / total * np.hstack((1.0, np.cumprod(tail[:-1])))
        return weights / weights.sum()


@dataclass
class FitResult:
    """What one VB-GMM fit returns."""

    log_resp: np.ndarray   # (n, K) log responsibilities of the final E-step (a view)
    weights: np.ndarray    # (K,) expected mixture weights
    lower_bound: float     # variational lower bound (sklearn's ``lower_bound_``)
    n_iter: int            # EM iterations run
    converged: bool


class FastVBGMM:
    """scikit-learn's Dirichlet-process ``BayesianGaussianMixture`` ('full') for 2-D points.

    Same priors (``mean_precision_prior`` as given, sklearn's default 1, ``mean_prior`` the
    cloud mean,
    ``degrees_of_freedom_prior`` 2, the given covariance prior and concentration), same
    ``reg_covar`` 1e-6, same stopping rule (absolute lower-bound change below ``tol``), same final
    E-step for labels. Points are expected centred (the model is translation equivariant).
    """

    def __init__(self, n_components: int, concentration: float, max_iter: int, tol: float,
                 mean_precision_prior: float = 1.0) -> None:
        self.n_components = n_components
        self.concentration = concentration
        self.max_iter = max_iter
        self.tol = tol
        self.mean_precision_prior = mean_precision_prior
        self.dof_prior = 2.0
        self.params: VariationalParameters | None = None
        self._mean_prior = np.zeros(2)
        self._cov_prior = np.eye(2)

    # ---- priors -----------------------------------------------------------------------------
    def set_priors(self, points: np.ndarray, cov_prior: np.ndarray) -> None:
        """Set the data-dependent priors for this frame (mean prior = cloud mean)."""
        self._mean_prior = points.mean(axis=0)
        self._cov_prior = np.asarray(cov_prior, dtype=np.float64)

    # ---- features ---------------------------------------------------------------------------
    @staticmethod
    def features(points: np.ndarray) -> np.ndarray:
        """Return ``[x^2, xy, y^2, x, y, 1]`` as rows ``(6, n)``.

        Every per-component sum of the M-step and every quadratic form of the E-step is one
        matrix product with this array (BLAS), instead of a loop over components. Arrays are laid
        out components x points so reductions over components run along long contiguous rows.
        """
        x = points[:, 0]
        y = points[:, 1]
        return np.stack((x * x, x * y, y * y, x, y, np.ones_like(x)))

    # ---- M-step -----------------------------------------------------------------------------
    def m_step(self, phi: np.ndarray, resp: np.ndarray) -> None:
        """Update the variational parameters from responsibilities ``(n, K)``.

        :param phi: ``features(points)`` ``(6, n)``.
        :param resp: responsibilities ``(K, n)``.
        """
        moments = resp @ phi.T                                  # (K, 6)
        nk = moments[:, 5] + 10.0 * _EPS
        xk = moments[:, 3:5] / nk[:, None]
        # Weighted covariance about xk (_estimate_gaussian_covariances_full) + reg_covar.
        sxx = moments[:, 0] / nk - xk[:, 0] * xk[:, 0] + _REG_COVAR
        sxy = moments[:, 1] / nk - xk[:, 0] * xk[:, 1]
        syy = moments[:, 2] / nk - xk[:, 1] * xk[:, 1] + _REG_COVAR
        # Dirichlet-process stick-breaking weights (_estimate_weights).
        alpha = 1.0 + nk
        beta_stick = self.concentration + np.hstack((np.cumsum(nk[::-1])[-2::-1], 0.0))
        # Gaussian means (_estimate_means).
        mean_precision = self.mean_precision_prior + nk
        means = (self.mean_precision_prior * self._mean_prior + nk[:, None] * xk) \
            / mean_precision[:, None]
        # Wishart (_estimate_wishart_full).
        dof = self.dof_prior + nk
        dm = xk - self._mean_prior
        shrink = nk * self.mean_precision_prior / mean_precision
        cov_xx = (self._cov_prior[0, 0] + nk * sxx + shrink * dm[:, 0] * dm[:, 0]) / dof
        cov_xy = (self._cov_prior[0, 1] + nk * sxy + shrink * dm[:, 0] * dm[:, 1]) / dof
        cov_yy = (self._cov_prior[1, 1] + nk * syy + shrink * dm[:, 1] * dm[:, 1]) / dof
        self.params = VariationalParameters(alpha, beta_stick, mean_precision, means, dof,
                                            cov_xx, cov_xy, cov_yy)

    # ---- E-step -----------------------------------------------------------------------------
    def log_weights(self) -> np.ndarray:
        """Expected log stick-breaking weights (_estimate_log_weights)."""
        p = self.params
        digamma_sum = digamma(p.alpha + p.beta_stick)
        digamma_a = digamma(p.alpha)
        digamma_b = digamma(p.beta_stick)
        return digamma_a - digamma_sum + np.hstack((0.0, np.cumsum(digamma_b - digamma_sum)[:-1]))

    def _log_det_cov(self) -> np.ndarray:
        p = self.params
        return np.log(p.cov_xx * p.cov_yy - p.cov_xy * p.cov_xy)

    def weighted_log_prob_coefficients(self) -> np.ndarray:
        """Return ``W (K, 6)`` with ``W @ features(points)`` = the weighted log probabilities.

        Per component: ``log N(x; m, cov) - log(dof) + 0.5 (log_lambda - 2/mean_precision) +
        log_weight`` (_estimate_log_prob + _estimate_log_weights), the Mahalanobis term expanded
        with the closed-form inverse ``P = cov^-1``.
        """
        p = self.params
        det = p.cov_xx * p.cov_yy - p.cov_xy * p.cov_xy
        p11 = p.cov_yy / det
        p12 = -p.cov_xy / det
        p22 = p.cov_xx / det
        mx = p.means[:, 0]
        my = p.means[:, 1]
        gx = p11 * mx + p12 * my
        gy = p12 * mx + p22 * my
        m_quad = mx * gx + my * gy
        log_lambda = 2.0 * np.log(2.0) + digamma(0.5 * p.dof) + digamma(0.5 * (p.dof - 1.0))
        constant = (-_LOG_2PI - 0.5 * m_quad - 0.5 * np.log(det) - np.log(p.dof)
                    + 0.5 * (log_lambda - 2.0 / p.mean_precision) + self.log_weights())
        return np.stack((-0.5 * p11, -p12, -0.5 * p22, gx, gy, constant), axis=1)

    def e_step(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(resp, log_resp)``, ``(K, n)`` each.

        :param phi: ``features(points)`` ``(6, n)``.
        """
        weighted = self.weighted_log_prob_coefficients() @ phi
        weighted -= weighted.max(axis=0)
        # exp() of arguments below ~-708 underflows to subnormals/zero on a slow scalar path
        # (10-50x slower); responsibilities below e^-500 change no sum by more than 1e-200.
        np.maximum(weighted, _LOG_RESP_FLOOR, out=weighted)
        resp = np.exp(weighted)
        norm = resp.sum(axis=0)
        resp /= norm
        weighted -= np.log(norm)
        return resp, weighted

    # ---- lower bound ------------------------------------------------------------------------
    def lower_bound(self, resp: np.ndarray, log_resp: np.ndarray) -> float:
        """The variational lower bound (_compute_lower_bound, DP, 'full')."""
        p = self.params
        log_det_precision_chol = -0.5 * self._log_det_cov() - np.log(p.dof)
        log_wishart = np.sum(-(p.dof * log_det_precision_chol + p.dof * np.log(2.0)
                               + gammaln(0.5 * p.dof) + gammaln(0.5 * (p.dof - 1.0))))
        log_norm_weight = -np.sum(betaln(p.alpha, p.beta_stick))
        entropy = -float(np.vdot(resp, log_resp))
        return float(entropy - log_wishart - log_norm_weight - np.sum(np.log(p.mean_precision)))

    # ---- fitting ----------------------------------------------------------------------------
    def fit(self, points: np.ndarray, init_resp: np.ndarray | None = None) -> FitResult:
        """Iterate E/M steps to convergence, as ``BayesianGaussianMixture.fit_predict``.

        :param points: ``(n, 2)`` centred points [m]; ``set_priors`` must have been called.
        :param init_resp: initial responsibilities ``(n, K)`` for a cold start; ``None``
            continues from the current parameters (warm start).
        """
        phi = self.features(points)
        if init_resp is not None:
            self.m_step(phi, np.ascontiguousarray(init_resp.T))
        elif self.params is None:
            raise ValueError('warm start without parameters')
        lower_bound = -np.inf
        converged = False
        n_iter = 0
        with np.errstate(under='ignore'):
            for n_iter in range(1, self.max_iter + 1):
                previous = lower_bound
                resp, log_resp = self.e_step(phi)
                self.m_step(phi, resp)
                lower_bound = self.lower_bound(resp, log_resp)
                if abs(lower_bound - previous) < self.tol:
                    converged = True
                    break
            _, log_resp = self.e_step(phi)
        return FitResult(log_resp.T, self.params.weights(), lower_bound, n_iter, converged)

    def log_resp(self, points: np.ndarray) -> np.ndarray:
        """Return the ``(n, K)`` log responsibilities of ``points`` under the fitted model."""
        with np.errstate(under='ignore'):
            return self.e_step(self.features(points))[1].T

    def shift_origin(self, delta: np.ndarray) -> None:
        """Move the stored means by ``delta`` [m] (a new frame centred at another origin)."""
        if self.params is not None:
            self.params.means = self.params.means + delta


# --------------------------------------------------------------------------------------------
# VB-GMM clusterer (both backends)
# --------------------------------------------------------------------------------------------

def labels_from_fit(log_resp: np.ndarray, weights: np.ndarray, min_weight: float
                    ) -> np.ndarray:
    """Hard labels from responsibilities, ignoring components lighter than ``min_weight``.

    A point whose best component is dropped goes to its best remaining component; labels are
    made contiguous (empty components vanish).
    """
    keep = weights >= min_weight
    if keep.any() and not keep.all():
        log_resp = np.where(keep[None, :], log_resp, -np.inf)
    return contiguous_labels(np.argmax(log_resp, axis=1))


def _given_init_bgm() -> type:
    from sklearn.mixture import BayesianGaussianMixture

    class GivenInitBGM(BayesianGaussianMixture):
        """sklearn's VB-GMM started from given responsibilities ``init_resp`` (sklearn's own
        ``init_params`` offers only k-means/random starts); every update is sklearn's."""

        init_resp: np.ndarray | None = None

        def _initialize_parameters(self, X: np.ndarray, random_state: Any, **kwargs: Any
                                   ) -> None:
            if self.init_resp is None:
                super()._initialize_parameters(X, random_state, **kwargs)
            else:
                self._initialize(X, np.asarray(self.init_resp, dtype=X.dtype))

    return GivenInitBGM


class _LazyGivenInitBGM:
    """Build :func:`_given_init_bgm`'s class on first use (sklearn imports lazily)."""

    _cls: type | None = None

    def __call__(self, **kwargs: Any) -> Any:
        if _LazyGivenInitBGM._cls is None:
            _LazyGivenInitBGM._cls = _given_init_bgm()
        return _LazyGivenInitBGM._cls(**kwargs)


_GivenInitBGM = _LazyGivenInitBGM()


@dataclass
class BackgroundRestart:
    """A cold start spread over frames: the coarse object fit, then the real fit.

    Each :meth:`step` runs at most a budget of VB iterations on the frame it is given and
    continues from there on the next frame, as a warm start does, so the restart follows moving
    obstacles; a stage is done when it converges or has run ``max_iter`` iterations.
    """

    model: FastVBGMM
    init_resp: np.ndarray | None    # (n, K) start of the stage, consumed by its first step
    origin: np.ndarray              # (2,) [m] the model's means are relative to this
    objects: bool = True            # in the coarse object-finding stage (else the real fit)
    iterations: int = 0             # run in the current stage
    done: bool = False              # the current stage has finished

    def step(self, points: np.ndarray, prior: np.ndarray, budget: int, max_iter: int,
             tolerance: Any) -> FitResult:
        """Advance the current stage on ``points`` (centred) by at most ``budget`` iterations.

        :param tolerance: ``n points -> lower-bound tolerance`` of the clusterer.
        """
        result = self._fit(points, prior, min(budget, max_iter - self.iterations), tolerance)
        self.iterations += result.n_iter
        self.done = result.converged or self.iterations >= max_iter
        return result

    def follow(self, points: np.ndarray, prior: np.ndarray, budget: int, tolerance: Any
               ) -> int:
        """Refit a finished stage to ``points`` (they moved); return the iterations run."""
        return self._fit(points, prior, budget, tolerance).n_iter

    def _fit(self, points: np.ndarray, prior: np.ndarray, iterations: int, tolerance: Any
             ) -> FitResult:
        model = self.model
        model.max_iter = max(1, iterations)
        model.tol = tolerance(points.shape[0])
        model.set_priors(points, prior)
        result = model.fit(points, self.init_resp)
        self.init_resp = None
        return result


class VBGMMClusterer:
    """VB-GMM with a Dirichlet-process prior; backend and warm starts from the config.

    Statistics of the last call are kept in ``last_n_iter``, ``last_cold`` and
    ``last_lower_bound`` for benchmarks and diagnostics.
    """

    def __init__(self, config: ClusteringConfig) -> None:
        self.config = config
        self._model: FastVBGMM | None = None
        self._origin = np.zeros(2)
        self._last_n_points = 0
        self._warm_frames = 0
        self._previous_lb_per_point = -np.inf
        self._restart: BackgroundRestart | None = None    # running
        self._finished: BackgroundRestart | None = None   # done: the next frame adopts it
        self._pending: tuple[np.ndarray, np.ndarray, np.ndarray, int] | None = None
        self.last_n_iter = 0
        self.last_cold = True
        self.last_restarted = False     # the frame's labels came from a background restart
        self.last_lower_bound = float('nan')

    def reset(self) -> None:
        """Forget the previous frame's solution; the next frame starts cold."""
        self._model = None
        self._restart = self._finished = self._pending = None
        self._warm_frames = 0
        self._last_n_points = 0
        self._previous_lb_per_point = -np.inf

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        """Cluster ``points`` ``(n, 2)`` [m]; see :class:`Clusterer`."""
        points = _as_points(points)
        n = points.shape[0]
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        if n == 1 or not np.ptp(points, axis=0).any():      # one point, or all identical
            return np.zeros(n, dtype=np.int64)
        origin = points.mean(axis=0)
        centred = points - origin
        prior = covariance_prior(centred, self.config.covariance_prior_scale)
        n_components = min(self.config.n_components_max, n)
        if self.config.vbgmm_backend == 'sklearn':
            return self._fit_sklearn(centred, prior, n_components)
        return self._fit_fast(centred, origin, prior, n_components)

    # ---- reference backend -----------------------------------------------------------------
    def _sklearn_model(self, prior: np.ndarray, n_components: int, mean_precision: float,
                       init_resp: np.ndarray | None = None) -> Any:
        """Return an unfitted sklearn ``BayesianGaussianMixture`` with this config's priors,
        initialised by sklearn's k-means or, if given, by ``init_resp`` ``(n, K)``."""
        from sklearn.mixture import BayesianGaussianMixture
        cls = BayesianGaussianMixture if init_resp is None else _GivenInitBGM
        model = cls(
            n_components=n_components, covariance_type='full',
            weight_concentration_prior_type='dirichlet_process',
            weight_concentration_prior=weight_concentration(self.config, n_components),
            mean_precision_prior=mean_precision,
            covariance_prior=prior, max_iter=self.config.max_iter, tol=self.config.tol,
            random_state=self.config.random_state)
        model.init_resp = init_resp
        return model

    def _fit_sklearn(self, centred: np.ndarray, prior: np.ndarray, n_components: int
                     ) -> np.ndarray:
        from sklearn.exceptions import ConvergenceWarning
        cfg = self.config
        with warnings.catch_warnings(), single_threaded():
            warnings.simplefilter('ignore', ConvergenceWarning)
            init_resp = None
            n_iter = 0
            if cfg.init_by_object:
                coarse = self._sklearn_model(prior, n_components,
                                             cfg.object_mean_precision_prior).fit(centred)
                n_iter += int(coarse.n_iter_)
                objects = contiguous_labels(coarse.predict(centred))
                init_resp = hard_responsibilities(
                    split_by_object(centred, objects, n_components, cfg.random_state,
                                    cfg.vbgmm_init_kmeans_iter), n_components)
            model = self._sklearn_model(prior, n_components, cfg.mean_precision_prior,
                                        init_resp).fit(centred)
        self.last_n_iter = n_iter + int(model.n_iter_)
        self.last_cold = True
        self.last_lower_bound = float(model.lower_bound_)
        with np.errstate(under='ignore'):
            log_resp = np.log(np.maximum(model.predict_proba(centred), 1e-300))
        return labels_from_fit(log_resp, model.weights_, cfg.min_component_weight)

    # ---- fast backend ----------------------------------------------------------------------
    def _new_model(self, n_components: int, mean_precision: float | None = None) -> FastVBGMM:
        cfg = self.config
        return FastVBGMM(n_components, weight_concentration(cfg, n_components), cfg.max_iter,
                         cfg.tol, cfg.mean_precision_prior if mean_precision is None
                         else mean_precision)

    def _tolerance(self, n: int) -> float:
        """The lower-bound change that counts as converged for ``n`` points."""
        per_point = self.config.tol_per_point
        return per_point * n if per_point > 0.0 else self.config.tol

    def _initial_resp(self, centred: np.ndarray, prior: np.ndarray, n_components: int
                      ) -> tuple[np.ndarray, int]:
        """Return the cold-start responsibilities and the VB iterations spent on them."""
        cfg = self.config
        if not cfg.init_by_object:
            return self._kmeans_resp(centred, n_components), 0
        sample = self._object_sample(centred, n_components)
        coarse = self._new_model(n_components, cfg.object_mean_precision_prior)
        coarse.tol = self._tolerance(sample.shape[0])
        coarse.set_priors(sample, prior)
        result = coarse.fit(sample, self._kmeans_resp(sample, n_components))
        return self._pieces_resp(coarse, centred, n_components), result.n_iter

    def _object_sample(self, centred: np.ndarray, n_components: int) -> np.ndarray:
        """The points the coarse object-finding fit runs on (``object_max_points``)."""
        limit = self.config.object_max_points
        # At least two points per component, so k-means always has enough seeds.
        return strided_subsample(centred, limit and max(limit, 2 * n_components))

    def _pieces_resp(self, coarse: FastVBGMM, centred: np.ndarray, n_components: int
                     ) -> np.ndarray:
        """Split the objects ``coarse`` finds among ``centred`` into the real fit's start."""
        cfg = self.config
        objects = labels_from_fit(coarse.log_resp(centred), coarse.params.weights(),
                                  cfg.min_component_weight)
        labels = split_by_object(centred, objects, n_components, cfg.random_state,
                                 cfg.vbgmm_init_kmeans_iter)
        return hard_responsibilities(labels, n_components)

    def _kmeans_resp(self, centred: np.ndarray, n_components: int) -> np.ndarray:
        if self.config.vbgmm_init == 'sklearn_kmeans':
            from sklearn.cluster import KMeans
            with warnings.catch_warnings(), single_threaded():
                warnings.simplefilter('ignore')
                labels = KMeans(n_clusters=n_components, n_init=1,
                                random_state=self.config.random_state).fit(centred).labels_
        else:
            labels = kmeans_labels(centred, n_components, self.config.random_state,
                                   self.config.vbgmm_init_kmeans_iter)
        return hard_responsibilities(labels, n_components)

    def _needs_cold_start(self, n: int, n_components: int) -> bool:
        cfg = self.config
        if not cfg.warm_start or self._model is None:
            return True
        if self._model.n_components != n_components:
            return True
        if self._restart_due() and cfg.restart_point_iterations == 0:
            return True
        change = abs(n - self._last_n_points) / max(self._last_n_points, 1)
        return change > cfg.warm_max_point_change

    def _fit_fast(self, centred: np.ndarray, origin: np.ndarray, prior: np.ndarray,
                  n_components: int) -> np.ndarray:
        cfg = self.config
        n = centred.shape[0]
        n_iter = self.run_background()     # last frame's, if the caller did not run it
        cold = self._needs_cold_start(n, n_components)
        restarted = False
        if cold:
            self._restart = self._finished = None
            init_resp, init_iter = self._initial_resp(centred, prior, n_components)
            n_iter += init_iter
            self._model = self._new_model(n_components)
        else:
            init_resp = None
            if self._finished is not None:     # a background restart replaces the warm model
                self._model, origin_then = self._finished.model, self._finished.origin
                self._finished, restarted = None, True
            else:
                origin_then = self._origin
            self._model.shift_origin(origin_then - origin)
        model = self._model
        model.tol = self._tolerance(n)
        model.set_priors(centred, prior)
        result = model.fit(centred, init_resp)
        n_iter += result.n_iter
        lb_per_point = result.lower_bound / n
        worse = lb_per_point < self._previous_lb_per_point
        if not cold and not restarted and ((not result.converged and worse)
                         or lb_per_point < self._previous_lb_per_point - cfg.warm_lower_bound_margin):
            # The warm solution is poor (e.g. an obstacle appeared where only dead components
            # are): redo this frame cold. A warm fit that is still improving on the previous
            # frame (cold fits of over-segmented maps stop at max_iter while pieces slowly
            # merge) is kept: refitting cold would stop at max_iter again, 5-10x slower.
            _LOG.debug('vbgmm: warm fit poor (converged=%s, %.3f vs previous %.3f nats/point), '
                       'refitting cold', result.converged, lb_per_point,
                       self._previous_lb_per_point)
            init_resp, init_iter = self._initial_resp(centred, prior, n_components)
            self._model = self._new_model(n_components)
            model = self._model
            model.tol = self._tolerance(n)
            model.set_priors(centred, prior)
            result = model.fit(centred, init_resp)
            n_iter += init_iter + result.n_iter
            lb_per_point = result.lower_bound / n
            cold = True
            self._restart = None
        self._warm_frames = 0 if cold or restarted else self._warm_frames + 1
        self._previous_lb_per_point = lb_per_point
        self._origin = origin
        self._last_n_points = n
        if cfg.restart_point_iterations > 0 and self._finished is None and (
                self._restart is not None or self._restart_due()):
            self._pending = (centred, origin, prior, n_components)
        self.last_n_iter = n_iter
        self.last_cold = cold
        self.last_restarted = restarted
        self.last_lower_bound = result.lower_bound
        return labels_from_fit(result.log_resp, result.weights, cfg.min_component_weight)

    # ---- background restart ----------------------------------------------------------------
    def run_background(self) -> int:
        """Advance the background restart on the last frame's points; return its iterations.

        The labels of a frame never depend on this step (it prepares a model for later
        frames), so a node runs it after publishing, while the planner solves; ``fit_predict``
        runs it first when the caller has not. Either way the same steps run on the same
        points: the labels do not depend on who calls it.
        """
        work, self._pending = self._pending, None
        return 0 if work is None else self._advance_restart(*work)

    def _restart_due(self) -> bool:
        every = self.config.cold_restart_every
        return every > 0 and self._warm_frames >= every

    def _restart_budget(self, points: np.ndarray, share: float = 1.0) -> int:
        """VB iterations the background restart may run on ``points`` with ``share`` of
        this frame's budget (at least one)."""
        budget = share * self.config.restart_point_iterations
        return max(1, int(budget // max(points.shape[0], 1)))

    def _advance_restart(self, centred: np.ndarray, origin: np.ndarray, prior: np.ndarray,
                         n_components: int) -> int:
        """Start or advance the background restart on one frame's points; return the
        iterations run. A finished restart waits in ``_finished`` for the next frame.

        :param centred: the frame's points minus ``origin`` [m].
        """
        cfg = self.config
        restart = self._restart
        if restart is None:
            if cfg.init_by_object:
                restart = BackgroundRestart(
                    self._new_model(n_components, cfg.object_mean_precision_prior),
                    self._kmeans_resp(self._object_sample(centred, n_components),
                                      n_components), origin)
            else:
                restart = BackgroundRestart(self._new_model(n_components),
                                            self._kmeans_resp(centred, n_components), origin,
                                            objects=False)
            self._restart = restart
        restart.model.shift_origin(restart.origin - origin)
        restart.origin = origin
        if restart.objects:
            sample = self._object_sample(centred, n_components)
            if not restart.done:
                return restart.step(sample, prior, self._restart_budget(sample),
                                    cfg.max_iter, self._tolerance).n_iter
            # The objects were found on earlier frames and have moved since: follow this
            # frame's points with half the budget, split them here, and start the real fit
            # with the other half (split on last frame's objects, fast movers start badly).
            n_iter = restart.follow(sample, prior, self._restart_budget(sample, 0.5),
                                    self._tolerance)
            restart.model, restart.init_resp = self._new_model(n_components), \
                self._pieces_resp(restart.model, centred, n_components)
            restart.objects, restart.done, restart.iterations = False, False, 0
            n_iter += restart.step(centred, prior, self._restart_budget(centred, 0.5),
                                   cfg.max_iter, self._tolerance).n_iter
        else:
            n_iter = restart.step(centred, prior, self._restart_budget(centred), cfg.max_iter,
                                  self._tolerance).n_iter
        if restart.done:
            restart.model.max_iter = cfg.max_iter     # the warm model from the next frame on
            self._restart, self._finished = None, restart
        return n_iter


# --------------------------------------------------------------------------------------------
# Baselines (scikit-learn), §VI Table II
# --------------------------------------------------------------------------------------------

class SklearnClusterer:
    """One of the paper's baseline methods through scikit-learn, with guards for tiny inputs."""

    def __init__(self, config: ClusteringConfig) -> None:
        self.config = config

    def reset(self) -> None:
        """Baselines keep no state between frames."""

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        """Cluster ``points`` ``(n, 2)`` [m]; see :class:`Clusterer`."""
        points = _as_points(points)
        n = points.shape[0]
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        n_unique = _n_unique(points)
        if n < 3 or n_unique == 1:
            # Too few points for any method to mean anything: one cluster per distinct point.
            _, inverse = np.unique(points, axis=0, return_inverse=True)
            return contiguous_labels(inverse.reshape(-1))
        with warnings.catch_warnings(), single_threaded():
            warnings.simplefilter('ignore')
            labels = self._labels(points, n_unique)
        return contiguous_labels(labels)

    def _labels(self, points: np.ndarray, n_unique: int) -> np.ndarray:
        from sklearn import cluster
        cfg = self.config
        n = points.shape[0]
        k = max(1, min(cfg.n_clusters, n_unique))
        method = cfg.method
        if method in ('kmeans', 'spectral', 'hierarchical') and k == n_unique:
            # As many clusters as distinct points: the answer is known (and spectral's
            # eigensolver refuses k >= n).
            return np.unique(points, axis=0, return_inverse=True)[1].reshape(-1)
        if method == 'kmeans':
            return cluster.KMeans(n_clusters=k, n_init=1,
                                  random_state=cfg.random_state).fit_predict(points)
        if method == 'spectral':
            if k == 1:
                return np.zeros(n, dtype=np.int64)
            n_neighbors = min(10, n - 1)
            return cluster.SpectralClustering(
                n_clusters=k, affinity='nearest_neighbors', n_neighbors=n_neighbors,
                assign_labels='cluster_qr', random_state=cfg.random_state).fit_predict(points)
        if method == 'dbscan':
            return cluster.DBSCAN(eps=cfg.dbscan_eps,
                                  min_samples=cfg.dbscan_min_samples).fit_predict(points)
        if method == 'affinity':
            return cluster.AffinityPropagation(
                damping=cfg.affinity_damping, max_iter=500,
                random_state=cfg.random_state).fit_predict(points)
        if method == 'meanshift':
            bandwidth = cfg.meanshift_bandwidth
            if bandwidth <= 0.0:
                bandwidth = float(cluster.estimate_bandwidth(points, quantile=0.3,
                                                             random_state=cfg.random_state))
            if not bandwidth > 0.0:
                bandwidth = 1e-3
            return cluster.MeanShift(bandwidth=bandwidth, bin_seeding=True).fit_predict(points)
        if method == 'hierarchical':
            if k == 1:
                return np.zeros(n, dtype=np.int64)
            return cluster.AgglomerativeClustering(
                n_clusters=k, linkage=cfg.hierarchical_linkage).fit_predict(points)
        raise ValueError(f'unknown clustering method {method!r}')


def make_clusterer(config: ClusteringConfig) -> Clusterer:
    """Return the clusterer ``config.method`` names ('vbgmm' or a scikit-learn baseline)."""
    if config.method == 'vbgmm':
        if config.vbgmm_backend not in ('fast', 'sklearn'):
            raise ValueError(f'unknown vbgmm_backend {config.vbgmm_backend!r}')
        if config.vbgmm_init not in ('fast_kmeans', 'sklearn_kmeans'):
            raise ValueError(f'unknown vbgmm_init {config.vbgmm_init!r}')
        return VBGMMClusterer(config)
    if config.method in ('spectral', 'dbscan', 'affinity', 'kmeans', 'meanshift',
                         'hierarchical'):
        return SklearnClusterer(config)
    raise ValueError(f'unknown clustering method {config.method!r}')


# --------------------------------------------------------------------------------------------
# Benchmark
# --------------------------------------------------------------------------------------------

def bar_cloud(n_points: int, bars: list[tuple[float, float, float, float, float]],
              seed: int = 0, noise: float = 0.01) -> np.ndarray:
    """Sample ``n_points`` uniformly inside rectangles (bars), shared out by area.

    :param bars: ``(cx, cy, length, width, angle)`` per bar [m, m, m, m, rad].
    :param noise: Gaussian jitter std [m].
    """
    rng = np.random.RandomState(seed)
    areas = np.array([length * width for _, _, length, width, _ in bars])
    counts = np.floor(n_points * areas / areas.sum()).astype(int)
    counts[: n_points - counts.sum()] += 1
    parts = []
    for (cx, cy, length, width, angle), count in zip(bars, counts):
        local = (rng.uniform(-0.5, 0.5, (count, 2)) * [length, width])
        c, s = np.cos(angle), np.sin(angle)
        parts.append(local @ np.array([[c, s], [-s, c]]) + [cx, cy])
    cloud = np.vstack(parts)
    return cloud + rng.normal(0.0, noise, cloud.shape)


def benchmark_clouds() -> dict[str, tuple[np.ndarray, list]]:
    """Two synthetic clouds the size of Map-1 (520 points, 6 obstacles) and Map-5 (2418 points,
    4 walls + 4 plus-shapes); returns ``{name: (points, bars)}``."""
    map1 = [(-6.0, 3.0, 3.0, 0.5, 0.0), (0.0, 4.0, 2.0, 2.0, 0.3), (6.0, 3.0, 4.0, 0.4, 1.2),
            (-5.0, -3.0, 2.5, 1.0, 2.0), (1.0, -4.0, 1.5, 1.5, 0.0), (6.0, -3.0, 3.0, 0.6, 0.7)]
    walls = [(0.0, 10.0, 20.0, 0.4, 0.0), (0.0, -10.0, 20.0, 0.4, 0.0),
             (10.0, 0.0, 20.0, 0.4, np.pi / 2), (-10.0, 0.0, 20.0, 0.4, np.pi / 2)]
    pluses = []
    for cx, cy, angle in ((-5.0, 5.0, 0.0), (5.0, 5.0, 0.4), (-5.0, -5.0, 0.8), (5.0, -5.0, 1.2)):
        pluses += [(cx, cy, 4.0, 0.4, angle), (cx, cy, 4.0, 0.4, angle + np.pi / 2)]
    return {'map1-like-520': (bar_cloud(520, map1, seed=1), map1),
            'map5-like-2418': (bar_cloud(2418, walls + pluses, seed=5), walls + pluses)}


def synthetic_frames(n_frames: int, speed: tuple[float, float] = (0.25, 0.1)
                     ) -> dict[str, list[np.ndarray]]:
    """Moving copies of :func:`benchmark_clouds`: frame ``f`` is shifted by ``f * speed`` [m]
    and re-jittered."""
    rng = np.random.RandomState(0)
    return {name: [cloud + np.multiply(f, speed) + rng.normal(0.0, 0.005, cloud.shape)
                   for f in range(n_frames)]
            for name, (cloud, _) in benchmark_clouds().items()}


def map_frames(n_frames: int, rate_hz: float = 20.0) -> dict[str, list[np.ndarray]]:
    """Obstacle point clouds of the paper's Map-1 (520 points) and Map-5 (2418 points, four
    rotating obstacles) from ``sim_world`` at the sensor rate."""
    from sim_world.scenario import load_scenario
    from sim_world.world import SimWorld
    out = {}
    for name in ('map-1', 'map-5'):
        world = SimWorld(load_scenario(name))
        out[name] = [world.obstacle_points(f / rate_hz) for f in range(n_frames)]
    return out


def benchmark_vbgmm(n_frames: int = 20, speed: tuple[float, float] = (0.25, 0.1),
                    config: ClusteringConfig | None = None, use_maps: bool = True
                    ) -> list[dict]:
    """Time sklearn (cold) against the fast backend (cold and warm) on frame sequences of the
    paper's maps (``use_maps``) or of the synthetic clouds (:func:`synthetic_frames`).
    The three variants run interleaved frame by frame so machine load hits them alike.

    Returns one row per (cloud, variant): median/p95 ms, median iterations, cluster counts,
    and the agreement (adjusted Rand index, median over frames) with the sklearn partition.
    """
    from sklearn.metrics import adjusted_rand_score
    from threadpoolctl import threadpool_limits
    base = config or ClusteringConfig()
    sequences = map_frames(n_frames) if use_maps else synthetic_frames(n_frames, speed)
    variants = {
        'sklearn cold': dict(vbgmm_backend='sklearn', warm_start=False),
        'fast cold': dict(vbgmm_backend='fast', warm_start=False),
        'fast warm': dict(vbgmm_backend='fast', warm_start=True),
    }
    rows = []
    for name, frames in sequences.items():
        clusterers = {variant: VBGMMClusterer(ClusteringConfig(**{**base.__dict__, **over}))
                      for variant, over in variants.items()}
        stats = {variant: {'ms': [], 'iter': [], 'k': [], 'ari': []} for variant in variants}
        for frame in frames:
            reference = None
            # One thread for every library: on a shared 2-core machine the OpenMP workers that
            # sklearn's KMeans leaves spinning would otherwise slow whatever runs next.
            limits = threadpool_limits(limits=1)
            for variant, clusterer in clusterers.items():
                start = time.perf_counter()
                labels = clusterer.fit_predict(frame)
                stats[variant]['ms'].append(1e3 * (time.perf_counter() - start))
                stats[variant]['iter'].append(clusterer.last_n_iter)
                stats[variant]['k'].append(int(labels.max()) + 1)
                reference = labels if reference is None else reference
                stats[variant]['ari'].append(adjusted_rand_score(reference, labels))
            limits.restore_original_limits()
        for variant, st in stats.items():
            rows.append({'cloud': name, 'variant': variant, 'n': frames[0].shape[0],
                         'median_ms': float(np.median(st['ms'])),
                         'p95_ms': float(np.percentile(st['ms'], 95)),
                         'median_iter': float(np.median(st['iter'])),
                         'clusters': f'{min(st["k"])}-{max(st["k"])}',
                         'ari_vs_sklearn': float(np.median(st['ari']))})
    return rows


def main() -> None:
    """Print the VB-GMM benchmark table."""
    import argparse
    parser = argparse.ArgumentParser(description='VB-GMM: sklearn vs fast, cold vs warm')
    parser.add_argument('--frames', type=int, default=20)
    parser.add_argument('--covariance-prior-scale', type=float, default=0.0)
    parser.add_argument('--synthetic', action='store_true',
                        help='synthetic bar clouds instead of sim_world map-1/map-5')
    args = parser.parse_args()
    config = ClusteringConfig(covariance_prior_scale=args.covariance_prior_scale)
    print(f'{"cloud":16s} {"variant":13s} {"n":>5s} {"med ms":>8s} {"p95 ms":>8s} '
          f'{"iter":>5s} {"clusters":>8s} {"ARI":>5s} {"speed-up":>8s}')
    reference_ms = {}
    for row in benchmark_vbgmm(args.frames, config=config, use_maps=not args.synthetic):
        reference_ms.setdefault(row['cloud'], row['median_ms'])
        speed_up = reference_ms[row['cloud']] / row['median_ms']
        print(f'{row["cloud"]:16s} {row["variant"]:13s} {row["n"]:5d} {row["median_ms"]:8.2f} '
              f'{row["p95_ms"]:8.2f} {row["median_iter"]:5.0f} {row["clusters"]:>8s} '
              f'{row["ari_vs_sklearn"]:5.2f} {speed_up:7.1f}x')


if __name__ == '__main__':
    main()
