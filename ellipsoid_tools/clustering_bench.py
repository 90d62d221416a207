"""
The VB-GMM benchmark: scikit-learn (cold) against the fast backend (cold and warm).

``ellipsoid-nav bench clustering [--frames N] [--synthetic]`` (or ``python -m
ellipsoid_tools.clustering_bench``) prints median/p95 times, iterations, cluster counts and the
agreement with the scikit-learn partition, on frames of the paper's Map-1 and Map-5 from
``sim_world`` or on synthetic bar clouds of the same size (:func:`bar_cloud`).
"""
from __future__ import annotations

import argparse
import sys
import time

from ellipsoid_perception.config import ClusteringConfig
from ellipsoid_perception.vbgmm_restarts import VBGMMClusterer
import numpy as np
from sim_world.scenario import load_scenario
from sim_world.world import SimWorld
from sklearn.metrics import adjusted_rand_score
from threadpoolctl import threadpool_limits


def bar_cloud(n_points: int, bars: list[tuple[float, float, float, float, float]],
              seed: int = 0, noise: float = 0.01) -> np.ndarray:
    """
    Sample ``n_points`` uniformly inside rectangles (bars), shared out by area.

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
    """
    Return two synthetic clouds, ``{name: (points, bars)}``.

    The size of Map-1 (520 points, 6 obstacles) and Map-5 (2418 points, 4 walls + 4
    plus-shapes).
    """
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
    """
    Return moving copies of :func:`benchmark_clouds`.

    Frame ``f`` is shifted by ``f * speed`` [m] and re-jittered.
    """
    rng = np.random.RandomState(0)
    return {name: [cloud + np.multiply(f, speed) + rng.normal(0.0, 0.005, cloud.shape)
                   for f in range(n_frames)]
            for name, (cloud, _) in benchmark_clouds().items()}


def map_frames(n_frames: int, rate_hz: float = 20.0) -> dict[str, list[np.ndarray]]:
    """
    Return obstacle point clouds of the paper's Map-1 and Map-5 from ``sim_world``.

    Map-1 has 520 points, Map-5 2418 points and four rotating obstacles; frames at the sensor
    rate ``rate_hz``.
    """
    out = {}
    for name in ('map-1', 'map-5'):
        world = SimWorld(load_scenario(name))
        out[name] = [world.obstacle_points(f / rate_hz) for f in range(n_frames)]
    return out


def benchmark_vbgmm(n_frames: int = 20, speed: tuple[float, float] = (0.25, 0.1),
                    config: ClusteringConfig | None = None, use_maps: bool = True
                    ) -> list[dict]:
    """
    Time sklearn (cold) against the fast backend (cold and warm) on frame sequences.

    The frames are of the paper's maps (``use_maps``) or of the synthetic clouds
    (:func:`synthetic_frames`). The three variants run interleaved frame by frame so machine
    load hits them alike.

    Returns one row per (cloud, variant): median/p95 ms, median iterations, cluster counts,
    and the agreement (adjusted Rand index, median over frames) with the sklearn partition.
    """
    base = config or ClusteringConfig()
    sequences = map_frames(n_frames) if use_maps else synthetic_frames(n_frames, speed)
    variants = {
        'sklearn cold': {'vbgmm_backend': 'sklearn', 'warm_start': False},
        'fast cold': {'vbgmm_backend': 'fast', 'warm_start': False},
        'fast warm': {'vbgmm_backend': 'fast', 'warm_start': True},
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


def main(argv: list[str] | None = None) -> int:
    """Print the VB-GMM benchmark table; return the exit code."""
    parser = argparse.ArgumentParser(prog='ellipsoid-nav bench clustering',
                                     description='VB-GMM: sklearn vs fast, cold vs warm')
    parser.add_argument('--frames', type=int, default=20)
    parser.add_argument('--covariance-prior-scale', type=float, default=0.0)
    parser.add_argument('--synthetic', action='store_true',
                        help='synthetic bar clouds instead of sim_world map-1/map-5')
    args = parser.parse_args(argv)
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
    return 0


if __name__ == '__main__':
    sys.exit(main())
