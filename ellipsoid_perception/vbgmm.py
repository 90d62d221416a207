"""
The variational Bayesian Gaussian mixture of §IV.A for 2-D points, one function per update.

The paper models the obstacle points as a Gaussian mixture, eq. (4)
``p(v | pi, mu, Sigma) = sum_j pi_j N(v; mu_j, Sigma_j)``, and fits it by variational inference:
maximise the evidence lower bound ``L(q)`` of eq. (5) over a factorised posterior ``q``, with at
most ``n_components_max`` = 30 components (Table I) of which the fit empties the unneeded ones.

The updates are those of scikit-learn's ``BayesianGaussianMixture`` (``covariance_type='full'``,
``weight_concentration_prior_type='dirichlet_process'``), which are Bishop, *Pattern Recognition
and Machine Learning* (2006) §10.2 with the Dirichlet-process stick-breaking weights of Blei &
Jordan (2006) in place of the Dirichlet ones. They are written here for 2-D data: closed-form
2x2 determinants and inverses, and every per-component sum one matrix product with the point
features, so one iteration is a handful of array operations instead of loops over components.

- E-step: :func:`expected_log_weights`, :func:`log_prob_coefficients` (Bishop 10.46),
  :func:`responsibilities` (10.49);
- M-step: :func:`component_statistics` (10.51-10.53), :func:`stick_breaking_update`,
  :func:`gaussian_mean_update` (10.60-10.61), :func:`wishart_update` (10.62-10.63);
- :func:`lower_bound` (10.70, the terms sklearn keeps);
- :class:`FastVBGMM` iterates them, from given responsibilities (cold) or from its last
  parameters (warm).
"""
from __future__ import annotations

from dataclasses import dataclass

from ellipsoid_perception.config import ClusteringConfig
import numpy as np
from scipy.special import betaln, digamma, gammaln

_EPS = float(np.finfo(np.float64).eps)
_LOG_2PI = float(np.log(2.0 * np.pi))
_LOG_2 = np.log(2.0)
_REG_COVAR = 1e-6          # sklearn's default reg_covar [m^2]
_DEGENERATE_PRIOR = 1e-6   # [m^2] added to a singular cloud covariance (collinear/duplicates)
_LOG_RESP_FLOOR = -500.0   # smallest log responsibility kept (see responsibilities)


# --------------------------------------------------------------------------------------------
# Priors
# --------------------------------------------------------------------------------------------

def covariance_prior(points: np.ndarray, scale: float) -> np.ndarray:
    """
    Return the Wishart covariance prior ``(2, 2)`` [m^2].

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


@dataclass
class Priors:
    """The prior of the DP mixture (Bishop's symbols, sklearn's names in brackets)."""

    concentration: float       # gamma of the stick-breaking Beta(1, gamma) [weight_conc._prior]
    mean_precision: float      # beta_0 [mean_precision_prior]
    mean: np.ndarray           # m_0 (2,) [m], the cloud mean [mean_prior]
    covariance: np.ndarray     # W_0^-1 (2, 2) [m^2] [covariance_prior]
    dof: float = 2.0           # nu_0 [degrees_of_freedom_prior]


# --------------------------------------------------------------------------------------------
# Variational parameters
# --------------------------------------------------------------------------------------------

@dataclass
class VariationalParameters:
    """
    The variational posterior of a DP mixture of 2-D Gaussians (sklearn's naming in brackets).

    Covariances are stored as their three distinct entries so every 2x2 operation is closed-form
    and vectorised over components. ``det``, ``log_det`` and ``log_dof`` are derived at
    construction (only ``means`` is ever changed afterwards, by ``FastVBGMM.shift_origin``).
    """

    alpha: np.ndarray          # (K,) first Beta parameter of the stick [weight_concentration_[0]]
    beta_stick: np.ndarray     # (K,) second Beta parameter [weight_concentration_[1]]
    mean_precision: np.ndarray  # (K,) [mean_precision_]
    means: np.ndarray          # (K, 2) [means_], in the frame of ``origin``
    dof: np.ndarray            # (K,) Wishart degrees of freedom [degrees_of_freedom_]
    cov_xx: np.ndarray         # (K,) [covariances_[:, 0, 0]]
    cov_xy: np.ndarray         # (K,) [covariances_[:, 0, 1]]
    cov_yy: np.ndarray         # (K,) [covariances_[:, 1, 1]]

    def __post_init__(self) -> None:
        # Used by the lower bound and by the next E-step alike (the same parameters): once.
        self.det = self.cov_xx * self.cov_yy - self.cov_xy * self.cov_xy   # (K,) [m^4]
        self.log_det = np.log(self.det)
        self.log_dof = np.log(self.dof)

    @property
    def n_components(self) -> int:
        """Return the number of components ``K``."""
        return int(self.alpha.shape[0])

    def weights(self) -> np.ndarray:
        """Return the expected mixture weights, sklearn's ``weights_``."""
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


def features(points: np.ndarray) -> np.ndarray:
    """
    Return ``[x^2, xy, y^2, x, y, 1]`` as rows ``(6, n)``.

    Every per-component sum of the M-step and every quadratic form of the E-step is one
    matrix product with this array (BLAS), instead of a loop over components. Arrays are laid
    out components x points so reductions over components run along long contiguous rows.
    """
    x = points[:, 0]
    y = points[:, 1]
    return np.stack((x * x, x * y, y * y, x, y, np.ones_like(x)))


# --------------------------------------------------------------------------------------------
# M-step: the variational parameter updates
# --------------------------------------------------------------------------------------------

def component_statistics(phi: np.ndarray, resp: np.ndarray) -> tuple[np.ndarray, ...]:
    """
    Return ``(N_k, xbar_k, S_k)`` of each component, Bishop eqs. (10.51)-(10.53).

    ``N_k = sum_n r_nk``, ``xbar_k = sum_n r_nk x_n / N_k`` and the weighted covariance
    ``S_k = sum_n r_nk (x_n - xbar_k)(x_n - xbar_k)^T / N_k`` plus sklearn's ``reg_covar``
    (``_estimate_gaussian_parameters``), ``S_k`` as its entries ``(sxx, sxy, syy)``.

    :param phi: ``features(points)`` ``(6, n)``.
    :param resp: responsibilities ``(K, n)``.
    :return: ``nk (K,), xk (K, 2), sxx, sxy, syy (K,)``.
    """
    moments = resp @ phi.T                                  # (K, 6)
    nk = moments[:, 5] + 10.0 * _EPS
    xk = moments[:, 3:5] / nk[:, None]
    sxx = moments[:, 0] / nk - xk[:, 0] * xk[:, 0] + _REG_COVAR
    sxy = moments[:, 1] / nk - xk[:, 0] * xk[:, 1]
    syy = moments[:, 2] / nk - xk[:, 1] * xk[:, 1] + _REG_COVAR
    return nk, xk, sxx, sxy, syy


def stick_breaking_update(nk: np.ndarray, concentration: float
                          ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the Beta parameters of each stick, Blei & Jordan (2006), the ``q(v_k)`` update.

    ``alpha_k = 1 + N_k`` and ``beta_k = gamma + sum_{j > k} N_j`` (sklearn's
    ``_estimate_weights`` for the Dirichlet process).
    """
    alpha = 1.0 + nk
    after = np.zeros(nk.shape)              # sum_{j > k} N_j (np.hstack: ~2x the time)
    after[:-1] = nk[::-1].cumsum()[-2::-1]  # (np.zeros_like / np.cumsum: Python wrappers)
    return alpha, concentration + after


def gaussian_mean_update(nk: np.ndarray, xk: np.ndarray, priors: Priors
                         ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(beta_k, m_k)``, Bishop eqs. (10.60) and (10.61) (sklearn's ``_estimate_means``).

    ``beta_k = beta_0 + N_k`` and ``m_k = (beta_0 m_0 + N_k xbar_k) / beta_k``.
    """
    mean_precision = priors.mean_precision + nk
    means = (priors.mean_precision * priors.mean + nk[:, None] * xk) / mean_precision[:, None]
    return mean_precision, means


def wishart_update(nk: np.ndarray, xk: np.ndarray, scatter: tuple[np.ndarray, ...],
                   mean_precision: np.ndarray, priors: Priors) -> tuple[np.ndarray, ...]:
    """
    Return ``(nu_k, cov_xx, cov_xy, cov_yy)``, Bishop eqs. (10.62) and (10.63).

    ``nu_k = nu_0 + N_k`` and ``W_k^-1 = W_0^-1 + N_k S_k + beta_0 N_k / (beta_0 + N_k)
    (xbar_k - m_0)(xbar_k - m_0)^T``, stored as sklearn's ``covariances_ = W_k^-1 / nu_k``
    (``_estimate_wishart_full``).

    :param scatter: ``(sxx, sxy, syy)`` of :func:`component_statistics`.
    :param mean_precision: ``beta_k`` of :func:`gaussian_mean_update`.
    """
    sxx, sxy, syy = scatter
    cov_prior = priors.covariance
    dof = priors.dof + nk
    dm = xk - priors.mean
    shrink = nk * priors.mean_precision / mean_precision
    cov_xx = (cov_prior[0, 0] + nk * sxx + shrink * dm[:, 0] * dm[:, 0]) / dof
    cov_xy = (cov_prior[0, 1] + nk * sxy + shrink * dm[:, 0] * dm[:, 1]) / dof
    cov_yy = (cov_prior[1, 1] + nk * syy + shrink * dm[:, 1] * dm[:, 1]) / dof
    return dof, cov_xx, cov_xy, cov_yy


def m_step(phi: np.ndarray, resp: np.ndarray, priors: Priors) -> VariationalParameters:
    """
    Return the variational parameters that maximise ``L(q)`` given the responsibilities.

    :param phi: ``features(points)`` ``(6, n)``.
    :param resp: responsibilities ``(K, n)``.
    """
    nk, xk, sxx, sxy, syy = component_statistics(phi, resp)
    alpha, beta_stick = stick_breaking_update(nk, priors.concentration)
    mean_precision, means = gaussian_mean_update(nk, xk, priors)
    dof, cov_xx, cov_xy, cov_yy = wishart_update(nk, xk, (sxx, sxy, syy), mean_precision,
                                                 priors)
    return VariationalParameters(alpha, beta_stick, mean_precision, means, dof,
                                 cov_xx, cov_xy, cov_yy)


# --------------------------------------------------------------------------------------------
# E-step: the responsibilities
# --------------------------------------------------------------------------------------------

def expected_log_weights(params: VariationalParameters) -> np.ndarray:
    """
    Return ``E[ln pi_k]`` under the stick-breaking posterior.

    ``E[ln v_k] + sum_{j < k} E[ln(1 - v_j)]`` with ``v_k ~ Beta(alpha_k, beta_k)``
    (sklearn's ``_estimate_log_weights``).
    """
    digamma_sum = digamma(params.alpha + params.beta_stick)
    digamma_a = digamma(params.alpha)
    digamma_b = digamma(params.beta_stick)
    before = np.zeros(digamma_a.shape)      # sum_{j < k} E[ln(1 - v_j)]
    before[1:] = (digamma_b - digamma_sum).cumsum()[:-1]
    return digamma_a - digamma_sum + before


def expected_log_det_precision(dof: np.ndarray) -> np.ndarray:
    """
    Return Bishop's eq. (10.65) ``E[ln |Lambda_k|]`` without its ``ln |W_k|`` term, for D = 2.

    ``D ln 2 + sum_{i=1..D} psi((nu_k + 1 - i) / 2)``; the ``ln |W_k|`` part enters
    :func:`log_prob_coefficients` through the covariance determinant.
    """
    return 2.0 * _LOG_2 + digamma(0.5 * dof) + digamma(0.5 * (dof - 1.0))


def log_prob_coefficients(params: VariationalParameters) -> np.ndarray:
    """
    Return ``W (K, 6)`` with ``W @ features(points)`` = ``ln rho_nk``, Bishop eq. (10.46).

    ``ln rho_nk = E[ln pi_k] + E[ln |Lambda_k|] / 2 - ln(2 pi) - E[(x_n - mu_k)^T Lambda_k
    (x_n - mu_k)] / 2`` with the expectation of eq. (10.64), ``2 / beta_k + nu_k (x_n - m_k)^T
    W_k (x_n - m_k)``; in sklearn's terms ``log N(x; m, cov) - log(dof) + 0.5 (log_lambda -
    2/mean_precision) + log_weight`` (``_estimate_log_prob`` + ``_estimate_log_weights``). The
    Mahalanobis term is expanded with the closed-form inverse ``P = cov^-1``.
    """
    p = params
    det = p.det
    p11 = p.cov_yy / det
    p12 = -p.cov_xy / det
    p22 = p.cov_xx / det
    mx = p.means[:, 0]
    my = p.means[:, 1]
    gx = p11 * mx + p12 * my
    gy = p12 * mx + p22 * my
    m_quad = mx * gx + my * gy
    log_lambda = expected_log_det_precision(p.dof)
    coefficients = np.empty((p.n_components, 6))     # (np.stack: ~2x the time)
    coefficients[:, 0] = -0.5 * p11
    coefficients[:, 1] = -p12
    coefficients[:, 2] = -0.5 * p22
    coefficients[:, 3] = gx
    coefficients[:, 4] = gy
    coefficients[:, 5] = (-_LOG_2PI - 0.5 * m_quad - 0.5 * p.log_det - p.log_dof
                          + 0.5 * (log_lambda - 2.0 / p.mean_precision)
                          + expected_log_weights(p))
    return coefficients


def responsibilities(log_rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(r, ln r)`` ``(K, n)``, Bishop eq. (10.49): ``r_nk = rho_nk / sum_j rho_nj``.

    :param log_rho: ``ln rho`` ``(K, n)``; overwritten (it becomes ``ln r``).
    """
    log_rho -= np.maximum.reduce(log_rho, axis=0)      # .max(axis=0) without its wrapper
    # exp() of arguments below ~-708 underflows to subnormals/zero on a slow scalar path
    # (10-50x slower); responsibilities below e^-500 change no sum by more than 1e-200.
    np.maximum(log_rho, _LOG_RESP_FLOOR, out=log_rho)
    resp = np.exp(log_rho)
    norm = np.add.reduce(resp, axis=0)
    resp /= norm
    log_rho -= np.log(norm)
    return resp, log_rho


def e_step(params: VariationalParameters, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the responsibilities ``(resp, log_resp)``, ``(K, n)`` each.

    :param phi: ``features(points)`` ``(6, n)``.
    """
    return responsibilities(log_prob_coefficients(params) @ phi)


# --------------------------------------------------------------------------------------------
# The evidence lower bound
# --------------------------------------------------------------------------------------------

def lower_bound(params: VariationalParameters, resp: np.ndarray, log_resp: np.ndarray
                ) -> float:
    """
    Return ``L(q)`` of eq. (5) up to constants (sklearn's ``_compute_lower_bound``, DP, 'full').

    Bishop's eq. (10.70) after the M-step: the entropy of the responsibilities, minus the
    Wishart normalisers, the Beta normalisers of the sticks and ``sum ln beta_k``; the terms
    that are the same for every parameter value are left out, as sklearn does.
    """
    p = params
    log_det_precision_chol = -0.5 * p.log_det - p.log_dof
    log_wishart = np.add.reduce(-(p.dof * log_det_precision_chol + p.dof * _LOG_2
                                  + gammaln(0.5 * p.dof) + gammaln(0.5 * (p.dof - 1.0))))
    log_norm_weight = -np.add.reduce(betaln(p.alpha, p.beta_stick))
    entropy = -float(np.vdot(resp, log_resp))
    return float(entropy - log_wishart - log_norm_weight - np.add.reduce(np.log(p.mean_precision)))


# --------------------------------------------------------------------------------------------
# The fit
# --------------------------------------------------------------------------------------------

class FastVBGMM:
    """
    Fit scikit-learn's Dirichlet-process ``BayesianGaussianMixture`` ('full') to 2-D points.

    Same priors (``mean_precision_prior`` as given, sklearn's default 1, ``mean_prior`` the
    cloud mean, ``degrees_of_freedom_prior`` 2, the given covariance prior and concentration),
    same ``reg_covar`` 1e-6, same stopping rule (absolute lower-bound change below ``tol``),
    same final E-step for labels. Points are expected centred (the model is translation
    equivariant).
    """

    def __init__(self, n_components: int, concentration: float, max_iter: int, tol: float,
                 mean_precision_prior: float = 1.0) -> None:
        self.n_components = n_components
        self.max_iter = max_iter
        self.tol = tol
        self.priors = Priors(concentration, mean_precision_prior, np.zeros(2), np.eye(2))
        self.params: VariationalParameters | None = None

    def set_priors(self, points: np.ndarray, cov_prior: np.ndarray) -> None:
        """Set the data-dependent priors for this frame (mean prior = cloud mean)."""
        self.priors.mean = points.mean(axis=0)
        self.priors.covariance = np.asarray(cov_prior, dtype=np.float64)

    def fit(self, points: np.ndarray, init_resp: np.ndarray | None = None) -> FitResult:
        """
        Iterate E/M steps to convergence, as ``BayesianGaussianMixture.fit_predict``.

        :param points: ``(n, 2)`` centred points [m]; ``set_priors`` must have been called.
        :param init_resp: initial responsibilities ``(n, K)`` for a cold start; ``None``
            continues from the current parameters (warm start).
        """
        phi = features(points)
        if init_resp is not None:
            self.params = m_step(phi, np.ascontiguousarray(init_resp.T), self.priors)
        elif self.params is None:
            raise ValueError('warm start without parameters')
        bound = -np.inf
        converged = False
        n_iter = 0
        with np.errstate(under='ignore'):
            for n_iter in range(1, self.max_iter + 1):
                previous = bound
                resp, log_resp = e_step(self.params, phi)
                self.params = m_step(phi, resp, self.priors)
                bound = lower_bound(self.params, resp, log_resp)
                if abs(bound - previous) < self.tol:
                    converged = True
                    break
            _, log_resp = e_step(self.params, phi)
        return FitResult(log_resp.T, self.params.weights(), bound, n_iter, converged)

    def log_resp(self, points: np.ndarray) -> np.ndarray:
        """Return the ``(n, K)`` log responsibilities of ``points`` under the fitted model."""
        with np.errstate(under='ignore'):
            return e_step(self.params, features(points))[1].T

    def shift_origin(self, delta: np.ndarray) -> None:
        """Move the stored means by ``delta`` [m] (a new frame centred at another origin)."""
        if self.params is not None:
            self.params.means = self.params.means + delta
