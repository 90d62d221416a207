"""
The VB-GMM clusterer over a stream of frames: warm starts, cold restarts, background restarts.

Per frame the fast backend (:class:`~ellipsoid_perception.vbgmm.FastVBGMM`) either continues from
the previous frame's variational parameters (a warm start, ~10x cheaper than a cold fit) or fits
cold from a fresh initial partition (:mod:`ellipsoid_perception.vbgmm_init`). It fits cold on the
first frame, when the point count changes by more than ``warm_max_point_change``, and when a warm
fit is poor (its lower bound per point falls below the previous frame's). A component that died
(took no points) never takes points again, so besides those it restarts cold every
``cold_restart_every`` warm frames; with ``restart_point_iterations`` > 0 that periodic restart
runs in the background (:class:`BackgroundRestart`) over the next frames, a budget of VB
iterations each, while the warm fit keeps giving the labels, and the finished restart replaces
the warm model.

The reference backend (``vbgmm_backend='sklearn'``, :mod:`ellipsoid_perception.vbgmm_sklearn`)
fits cold every frame.
"""
from __future__ import annotations

from dataclasses import dataclass
import logging
from typing import Any

from ellipsoid_common.sampling import strided_subsample
from ellipsoid_perception.clusterer_base import as_points, labels_from_fit
from ellipsoid_perception.config import ClusteringConfig
from ellipsoid_perception.vbgmm import (covariance_prior, FastVBGMM, FitResult,
                                        weight_concentration)
from ellipsoid_perception.vbgmm_init import (hard_responsibilities, kmeans_labels,
                                             split_by_object)
from ellipsoid_perception.vbgmm_sklearn import fit_sklearn, sklearn_kmeans_labels
import numpy as np

_LOG = logging.getLogger(__name__)


@dataclass
class BackgroundRestart:
    """
    A cold start spread over frames: the coarse object fit, then the real fit.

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
        """
        Advance the current stage on ``points`` (centred) by at most ``budget`` iterations.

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
    """
    Cluster with a VB-GMM with a Dirichlet-process prior; backend and warm starts from config.

    Statistics of the last call are kept in ``last_n_iter``, ``last_cold``, ``last_restarted``
    and ``last_lower_bound`` for benchmarks and diagnostics.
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
        points = as_points(points)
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
    def _fit_sklearn(self, centred: np.ndarray, prior: np.ndarray, n_components: int
                     ) -> np.ndarray:
        fit = fit_sklearn(centred, prior, n_components, self.config)
        self.last_n_iter = fit.n_iter
        self.last_cold = True
        self.last_lower_bound = fit.lower_bound
        return labels_from_fit(fit.log_resp, fit.weights, self.config.min_component_weight)

    # ---- fast backend: the cold start ------------------------------------------------------
    def _new_model(self, n_components: int, mean_precision: float | None = None) -> FastVBGMM:
        cfg = self.config
        return FastVBGMM(n_components, weight_concentration(cfg, n_components), cfg.max_iter,
                         cfg.tol, cfg.mean_precision_prior if mean_precision is None
                         else mean_precision)

    def _tolerance(self, n: int) -> float:
        """Return the lower-bound change that counts as converged for ``n`` points."""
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
        """Return the points the coarse object-finding fit runs on (``object_max_points``)."""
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
            labels = sklearn_kmeans_labels(centred, n_components, self.config.random_state)
        else:
            labels = kmeans_labels(centred, n_components, self.config.random_state,
                                   self.config.vbgmm_init_kmeans_iter)
        return hard_responsibilities(labels, n_components)

    # ---- fast backend: warm or cold, frame by frame ----------------------------------------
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

    def _fit_model(self, centred: np.ndarray, prior: np.ndarray,
                   init_resp: np.ndarray | None) -> FitResult:
        """Fit the current model to this frame: cold from ``init_resp``, else warm."""
        model = self._model
        model.tol = self._tolerance(centred.shape[0])
        model.set_priors(centred, prior)
        return model.fit(centred, init_resp)

    def _warm_fit_is_poor(self, result: FitResult, lb_per_point: float) -> bool:
        """
        Return True when a warm fit must be redone cold.

        A warm solution is poor when, e.g., an obstacle appeared where only dead components
        are. A warm fit that is still improving on the previous frame (cold fits of
        over-segmented maps stop at max_iter while pieces slowly merge) is kept: refitting
        cold would stop at max_iter again, 5-10x slower.
        """
        previous = self._previous_lb_per_point
        worse = lb_per_point < previous
        return ((not result.converged and worse)
                or lb_per_point < previous - self.config.warm_lower_bound_margin)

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
        result = self._fit_model(centred, prior, init_resp)
        n_iter += result.n_iter
        lb_per_point = result.lower_bound / n
        if not cold and not restarted and self._warm_fit_is_poor(result, lb_per_point):
            _LOG.debug('vbgmm: warm fit poor (converged=%s, %.3f vs previous %.3f nats/point), '
                       'refitting cold', result.converged, lb_per_point,
                       self._previous_lb_per_point)
            init_resp, init_iter = self._initial_resp(centred, prior, n_components)
            self._model = self._new_model(n_components)
            result = self._fit_model(centred, prior, init_resp)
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

    # ---- fast backend: the background restart ----------------------------------------------
    def run_background(self) -> int:
        """
        Advance the background restart on the last frame's points; return its iterations.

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
        """Return the VB iterations a restart may run on ``points`` with ``share`` of budget."""
        budget = share * self.config.restart_point_iterations
        return max(1, int(budget // max(points.shape[0], 1)))

    def _new_restart(self, centred: np.ndarray, origin: np.ndarray, n_components: int
                     ) -> BackgroundRestart:
        """Return a restart at its first stage: the object fit, or the real fit directly."""
        cfg = self.config
        if cfg.init_by_object:
            return BackgroundRestart(
                self._new_model(n_components, cfg.object_mean_precision_prior),
                self._kmeans_resp(self._object_sample(centred, n_components), n_components),
                origin)
        return BackgroundRestart(self._new_model(n_components),
                                 self._kmeans_resp(centred, n_components), origin,
                                 objects=False)

    def _advance_restart(self, centred: np.ndarray, origin: np.ndarray, prior: np.ndarray,
                         n_components: int) -> int:
        """
        Start or advance the background restart on one frame's points; return its iterations.

        A finished restart waits in ``_finished`` for the next frame.

        :param centred: the frame's points minus ``origin`` [m].
        """
        cfg = self.config
        restart = self._restart
        if restart is None:
            restart = self._restart = self._new_restart(centred, origin, n_components)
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
