"""Clustering: the fast VB-GMM against scikit-learn's, warm starts, and every baseline's labels."""
from __future__ import annotations

import warnings

from ellipsoid_common.sampling import strided_subsample
from ellipsoid_perception.clusterer_base import contiguous_labels, single_threaded
from ellipsoid_perception.clustering import make_clusterer
from ellipsoid_perception.config import CLUSTERING_METHODS, ClusteringConfig
from ellipsoid_perception.vbgmm import covariance_prior, FastVBGMM
from ellipsoid_perception.vbgmm_init import hard_responsibilities, kmeans_labels
from ellipsoid_perception.vbgmm_restarts import VBGMMClusterer
from ellipsoid_tools.clustering_bench import bar_cloud
import numpy as np
import pytest
from sklearn.cluster import KMeans
from sklearn.metrics import adjusted_rand_score
from sklearn.mixture import BayesianGaussianMixture


THREE_BARS = [(-4.0, 0.0, 3.0, 0.4, 0.2), (1.0, 3.0, 2.0, 0.5, 1.4), (3.0, -2.0, 2.5, 1.0, 2.5)]
# scikit-learn's default priors and init (the project defaults differ: see ClusteringConfig);
# the warm-start tests below check the machinery under them.
SKLEARN_PRIORS = {'covariance_prior_scale': 0.0, 'mean_precision_prior': 1.0,
                  'init_by_object': False}
SIX_BARS = [(-6.0, 3.0, 3.0, 0.5, 0.0), (0.0, 4.0, 2.0, 2.0, 0.3), (6.0, 3.0, 4.0, 0.4, 1.2),
            (-5.0, -3.0, 2.5, 1.0, 2.0), (1.0, -4.0, 1.5, 1.5, 0.0), (6.0, -3.0, 3.0, 0.6, 0.7)]


@pytest.fixture(autouse=True, scope='module')
def _one_thread():
    """Run on one thread: sklearn's OpenMP workers spin-wait on 2 shared cores (10-40x)."""
    with single_threaded():
        yield


def _clouds():
    return [('three-bars', bar_cloud(240, THREE_BARS, seed=3)),
            ('six-bars', bar_cloud(520, SIX_BARS, seed=1)),
            ('gaussian-blobs', np.vstack([np.random.RandomState(7).normal(c, 0.3, (80, 2))
                                          for c in ((0, 0), (4, 1), (1, 5), (-3, 3))]))]


def _assert_valid_labels(labels: np.ndarray, n: int) -> None:
    assert labels.shape == (n,)
    assert np.issubdtype(labels.dtype, np.integer)
    if n:
        assert labels.min() == 0
        assert set(np.unique(labels)) == set(range(int(labels.max()) + 1))


# ---- fast VB-GMM == scikit-learn ---------------------------------------------------------

@pytest.mark.parametrize('seed', [0, 3])
@pytest.mark.parametrize('name,cloud', _clouds())
def test_fast_vbgmm_matches_sklearn_given_the_same_init(name, cloud, seed):
    points = cloud - cloud.mean(axis=0)
    prior = covariance_prior(points, 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        reference = BayesianGaussianMixture(
            n_components=30, covariance_type='full',
            weight_concentration_prior_type='dirichlet_process', random_state=seed,
            max_iter=100, tol=1e-3).fit(points)
        # sklearn's own init: KMeans(n_init=1) with a RandomState of the same seed.
        init = KMeans(n_clusters=30, n_init=1, random_state=seed).fit(points).labels_
    fast = FastVBGMM(30, 1.0 / 30, 100, 1e-3)
    fast.set_priors(points, prior)
    result = fast.fit(points, hard_responsibilities(init, 30))

    ref_labels = reference.predict(points)
    fast_labels = np.argmax(result.log_resp, axis=1)
    assert adjusted_rand_score(ref_labels, fast_labels) > 0.999
    assert len(np.unique(fast_labels)) == len(np.unique(ref_labels))
    assert len(np.unique(fast_labels)) < 30           # empty components were there to drop
    assert result.n_iter == reference.n_iter_
    assert result.lower_bound == pytest.approx(reference.lower_bound_, rel=1e-9)
    np.testing.assert_allclose(result.weights, reference.weights_, atol=1e-9)
    np.testing.assert_allclose(fast.params.means, reference.means_, atol=1e-8)


@pytest.mark.parametrize('scale', [0.0, 0.1])
def test_clusterer_backends_give_the_same_partition(scale):
    cloud = bar_cloud(520, SIX_BARS, seed=1)
    common = {'warm_start': False, 'covariance_prior_scale': scale,
              'vbgmm_init': 'sklearn_kmeans'}
    fast = make_clusterer(ClusteringConfig(vbgmm_backend='fast', **common))
    reference = make_clusterer(ClusteringConfig(vbgmm_backend='sklearn', **common))
    fast_labels = fast.fit_predict(cloud)
    ref_labels = reference.fit_predict(cloud)
    _assert_valid_labels(fast_labels, len(cloud))
    _assert_valid_labels(ref_labels, len(cloud))
    assert fast_labels.max() == ref_labels.max()
    assert adjusted_rand_score(ref_labels, fast_labels) > 0.999


def test_default_fast_vbgmm_finds_the_six_obstacles():
    labels = make_clusterer(ClusteringConfig(**SKLEARN_PRIORS)).fit_predict(
        bar_cloud(520, SIX_BARS, seed=1))
    _assert_valid_labels(labels, 520)
    assert labels.max() + 1 == 6


def test_warm_start_matches_cold_on_a_slowly_moving_cloud():
    cloud = bar_cloud(240, THREE_BARS, seed=3)
    rng = np.random.RandomState(0)
    warm = VBGMMClusterer(ClusteringConfig(warm_start=True, cold_restart_every=0,
                                           **SKLEARN_PRIORS))
    cold = VBGMMClusterer(ClusteringConfig(warm_start=False, **SKLEARN_PRIORS))
    warm_iterations, cold_iterations = [], []
    for frame in range(8):
        points = cloud + frame * np.array([0.05, 0.02]) + rng.normal(0, 0.003, cloud.shape)
        warm_labels = warm.fit_predict(points)
        cold_labels = cold.fit_predict(points)
        assert warm_labels.max() == cold_labels.max()
        assert adjusted_rand_score(cold_labels, warm_labels) > 0.99
        assert warm.last_cold == (frame == 0)
        if frame:
            warm_iterations.append(warm.last_n_iter)
            cold_iterations.append(cold.last_n_iter)
    assert np.mean(warm_iterations) < np.mean(cold_iterations)


def test_warm_start_restarts_cold_periodically_and_on_point_count_change():
    cloud = bar_cloud(240, THREE_BARS, seed=3)
    clusterer = VBGMMClusterer(ClusteringConfig(warm_start=True, cold_restart_every=2,
                                                restart_point_iterations=0))
    colds = []
    for _ in range(5):
        clusterer.fit_predict(cloud)
        colds.append(clusterer.last_cold)
    assert colds == [True, False, False, True, False]
    clusterer.fit_predict(cloud[:120])                 # half the points: start again
    assert clusterer.last_cold
    clusterer.reset()
    clusterer.fit_predict(cloud[:120])
    assert clusterer.last_cold


@pytest.mark.parametrize('priors', [{}, SKLEARN_PRIORS], ids=['project', 'sklearn'])
def test_background_restart_gives_the_cold_restart_partition_without_a_cold_frame(priors):
    """
    Check that a background restart ends in the cold restart's partition.

    On a static cloud the restart spread over frames runs the very E/M steps of the cold
    restart it replaces (chunked), so it ends in the same partition; no frame is cold.
    """
    cloud = bar_cloud(520, SIX_BARS, seed=1)
    every, budget = 3, 7                                # iterations a frame
    spread = VBGMMClusterer(ClusteringConfig(cold_restart_every=every,
                                             restart_point_iterations=budget * len(cloud),
                                             **priors))
    labels, restarted = [], []
    for _ in range(every + 1 + 2 * (100 // budget + 2)):
        labels.append(spread.fit_predict(cloud))
        restarted.append(spread.last_restarted)
        assert spread.last_cold == (len(labels) == 1)
        if spread.last_restarted:
            break
    assert restarted[-1], 'the background restart never finished'
    assert not any(restarted[:every + 1])     # it starts when due and takes frames
    at_once = VBGMMClusterer(ClusteringConfig(warm_start=False, **priors))
    reference = at_once.fit_predict(cloud)
    assert labels[-1].max() == reference.max()
    assert adjusted_rand_score(reference, labels[-1]) > 0.99


def test_labels_do_not_depend_on_who_runs_the_background_work():
    """A node runs the restart step after publishing; fit_predict runs it otherwise."""
    cloud = bar_cloud(520, SIX_BARS, seed=1)
    config = ClusteringConfig(cold_restart_every=2, restart_point_iterations=40 * len(cloud))
    eager, lazy = VBGMMClusterer(config), VBGMMClusterer(config)
    restarts = 0
    for frame in range(30):
        points = cloud + frame * np.array([0.08, -0.03])
        np.testing.assert_array_equal(eager.fit_predict(points), lazy.fit_predict(points))
        eager.run_background()
        restarts += eager.last_restarted
    assert restarts >= 2


def test_background_restart_stops_when_a_cold_start_is_needed_anyway():
    cloud = bar_cloud(240, THREE_BARS, seed=3)
    clusterer = VBGMMClusterer(ClusteringConfig(cold_restart_every=1,
                                                restart_point_iterations=2 * len(cloud)))
    clusterer.fit_predict(cloud)
    clusterer.fit_predict(cloud)
    clusterer.fit_predict(cloud)                      # restart running
    assert clusterer._restart is not None
    clusterer.fit_predict(cloud[:100])                # point count change: cold at once
    assert clusterer.last_cold and clusterer._restart is None


def test_strided_subsample_keeps_every_part_of_the_cloud():
    cloud = bar_cloud(520, SIX_BARS, seed=1)
    assert strided_subsample(cloud, 0) is cloud
    assert strided_subsample(cloud, 600) is cloud
    sample = strided_subsample(cloud, 200)
    assert 100 < sample.shape[0] <= 200
    np.testing.assert_array_equal(sample, cloud[::3])      # every 3rd point, deterministic
    # every bar keeps points (bar_cloud lists the points bar by bar)
    bars = kmeans_labels(cloud, 6, 0)
    assert set(bars[::3]) == set(bars) and len(set(bars)) == 6


def test_warm_start_recovers_when_a_new_obstacle_appears():
    """
    Check that a warm fit made poor by a new obstacle is redone cold.

    A new far obstacle (point count within the warm limit) drops the lower bound per point
    far below the previous frame's: the frame is refitted cold and matches a cold fit.
    """
    base = bar_cloud(240, THREE_BARS, seed=3)
    extra = bar_cloud(40, [(12.0, 12.0, 2.0, 0.4, 0.5)], seed=4)
    config = ClusteringConfig(warm_start=True, cold_restart_every=0, warm_max_point_change=1.0,
                              **SKLEARN_PRIORS)
    warm = VBGMMClusterer(config)
    warm.fit_predict(base)
    labels = warm.fit_predict(np.vstack([base, extra]))
    assert warm.last_cold
    cold = VBGMMClusterer(ClusteringConfig(warm_start=False, **SKLEARN_PRIORS))
    reference = cold.fit_predict(np.vstack([base, extra]))
    assert adjusted_rand_score(reference, labels) > 0.99
    # the new obstacle has a cluster of its own
    assert set(labels[-40:]).isdisjoint(labels[:240])


def test_covariance_prior_is_isotropic_or_the_regularised_cloud_covariance():
    cloud = bar_cloud(100, THREE_BARS, seed=3)
    np.testing.assert_allclose(covariance_prior(cloud, 0.2), 0.2 * np.eye(2))
    np.testing.assert_allclose(covariance_prior(cloud, 0.0), np.cov(cloud.T))
    collinear = np.column_stack([np.linspace(0, 1, 10), np.zeros(10)])
    assert np.linalg.det(covariance_prior(collinear, 0.0)) > 0.0


def test_kmeans_init_is_deterministic_and_covers_all_centres():
    cloud = bar_cloud(520, SIX_BARS, seed=1)
    first = kmeans_labels(cloud, 30, seed=0)
    np.testing.assert_array_equal(first, kmeans_labels(cloud, 30, seed=0))
    assert first.min() >= 0 and first.max() < 30


# ---- label hygiene and every baseline ------------------------------------------------------

def test_contiguous_labels_turn_noise_into_singletons():
    labels = contiguous_labels(np.array([5, -1, 5, 9, -1]))
    np.testing.assert_array_equal(labels, [0, 2, 0, 1, 3])


TINY_INPUTS = {
    'empty': np.zeros((0, 2)),
    'one': np.array([[1.0, 2.0]]),
    'two': np.array([[0.0, 0.0], [3.0, 1.0]]),
    'three': np.array([[0.0, 0.0], [3.0, 1.0], [0.5, 4.0]]),
    'duplicates': np.tile([[2.0, -1.0]], (6, 1)),
    'two-distinct-duplicated': np.array([[0.0, 0.0]] * 4 + [[1.0, 1.0]] * 4),
    'collinear': np.column_stack([np.linspace(0, 5, 12), np.linspace(0, 5, 12)]),
    'huge-coordinates': 1e6 + np.random.RandomState(2).normal(0.0, 1.0, (20, 2)),
}


def _configs():
    configs = [ClusteringConfig(method=m) for m in CLUSTERING_METHODS if m != 'vbgmm']
    configs += [ClusteringConfig(method='vbgmm', vbgmm_backend='fast'),
                ClusteringConfig(method='vbgmm', vbgmm_backend='sklearn'),
                ClusteringConfig(method='vbgmm', covariance_prior_scale=0.1)]
    return configs


def _config_id(config: ClusteringConfig) -> str:
    return config.method + ('-' + config.vbgmm_backend if config.method == 'vbgmm' else '')


@pytest.mark.parametrize('config', _configs(), ids=_config_id)
def test_every_method_returns_valid_labels_on_random_clouds(config):
    rng = np.random.RandomState(11)
    clusterer = make_clusterer(config)
    for n in (12, 60):
        points = rng.uniform(-5.0, 5.0, (n, 2))
        _assert_valid_labels(clusterer.fit_predict(points), n)
    clusterer.reset()


@pytest.mark.parametrize('config', _configs(), ids=_config_id)
@pytest.mark.parametrize('name', list(TINY_INPUTS))
def test_every_method_handles_tiny_and_degenerate_inputs(config, name):
    points = TINY_INPUTS[name]
    labels = make_clusterer(config).fit_predict(points)
    _assert_valid_labels(labels, len(points))


def test_dbscan_noise_points_become_singletons():
    points = np.vstack([np.random.RandomState(0).normal(0.0, 0.05, (20, 2)),
                        [[10.0, 10.0], [-10.0, 10.0]]])
    labels = make_clusterer(ClusteringConfig(method='dbscan')).fit_predict(points)
    _assert_valid_labels(labels, len(points))
    assert labels.max() == 2
    assert labels[-1] != labels[-2]


def test_count_based_methods_take_n_clusters():
    cloud = bar_cloud(240, THREE_BARS, seed=3)
    for method in ('kmeans', 'spectral', 'hierarchical'):
        labels = make_clusterer(ClusteringConfig(method=method, n_clusters=3)).fit_predict(cloud)
        assert labels.max() + 1 == 3


def test_unknown_method_is_rejected():
    with pytest.raises(ValueError):
        make_clusterer(ClusteringConfig(method='nope'))
    with pytest.raises(ValueError):
        make_clusterer(ClusteringConfig(vbgmm_backend='nope'))
    with pytest.raises(ValueError):
        make_clusterer(ClusteringConfig(vbgmm_init='nope'))
