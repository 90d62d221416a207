"""
The methods of Table II and the parameter search of the baselines (``bench paper``).

Ours is the default perception; a baseline is another clustering + Khachiyan without refinement.
The baselines marked * get the scenario's optimal cluster count; the others' parameter (eps,
bandwidth, damping, linkage) is chosen per scenario by :func:`tune_baseline`, the way the paper
says it did ("the most suitable ones"), on a criterion written into the report.
"""
from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Any, Iterable

from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.pipeline import EllipsoidPerception
import numpy as np
from scipy.spatial import cKDTree
from sim_world.obstacles import RigidObstacle

# (key, label in the tables, needs the cluster count)
METHODS: tuple[tuple[str, str, bool], ...] = (
    ('vbgmm', 'Ours', False),
    ('spectral', 'Spectral*', True),
    ('dbscan', 'DBSCAN', False),
    ('affinity', 'Affinity', False),
    ('kmeans', 'K-means*', True),
    ('meanshift', 'Mean-Shift', False),
    ('hierarchical', 'Hierarchical*', True),
)
LABELS = {key: label for key, label, _ in METHODS}

# Baseline parameter searches. DBSCAN's eps is a multiple of the cloud's median
# nearest-neighbour spacing (maps differ in density); the others are absolute.
EPS_FACTORS: tuple[float, ...] = (1.5, 2.0, 3.0, 5.0, 8.0)
BANDWIDTHS: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 3.0)       # [m]; 0 = estimated
DAMPINGS: tuple[float, ...] = (0.5, 0.7, 0.9)
LINKAGES: tuple[str, ...] = ('ward', 'complete', 'average', 'single')
MIN_COVERAGE = 0.999


def method_config(method: str, scenario: Any,
                  params: dict[str, Any] | None = None) -> PerceptionConfig:
    """
    Return the ``PerceptionConfig`` of a Table II method on a scenario.

    Ours is the default configuration (VB-GMM + Khachiyan + refinement). A baseline is its
    clustering + Khachiyan (no refinement, as in the paper's comparison), with the scenario's
    optimal cluster count and its tuned parameters.
    """
    config = PerceptionConfig()
    if method == 'vbgmm':
        return config
    config.clustering.method = method
    config.clustering.n_clusters = int(scenario.optimal_clusters or scenario.expected_ellipses
                                       or config.clustering.n_clusters)
    config.refinement.enabled = False
    for name, value in (params or {}).items():
        setattr(config.clustering, name, value)
    config.validate()
    return config


def candidate_params(method: str, cloud: np.ndarray) -> list[dict[str, Any]]:
    """Return the parameter candidates searched for a baseline (one empty dict: no search)."""
    if method == 'dbscan':
        spacing = median_spacing(cloud)
        return [{'dbscan_eps': round(float(f * spacing), 4)} for f in EPS_FACTORS]
    if method == 'meanshift':
        return [{'meanshift_bandwidth': b} for b in BANDWIDTHS]
    if method == 'affinity':
        return [{'affinity_damping': d} for d in DAMPINGS]
    if method == 'hierarchical':
        return [{'hierarchical_linkage': k} for k in LINKAGES]
    return [{}]


def median_spacing(cloud: np.ndarray) -> float:
    """Return the median nearest-neighbour distance [m] of a cloud."""
    cloud = np.asarray(cloud, dtype=float).reshape(-1, 2)
    if len(cloud) < 2:
        return 0.1
    distances, _ = cKDTree(cloud).query(cloud, k=2)
    return float(np.median(distances[:, 1]))


def truth_clouds(scenario: Any, times: Iterable[float]) -> list[tuple[np.ndarray, float]]:
    """Return ``(cloud, true area)`` of the scenario's map-mode points at each time [s]."""
    obstacles = [RigidObstacle.from_spec(spec) for spec in scenario.obstacles]
    area = float(sum(o.area for o in obstacles))
    return [(np.concatenate([o.points(t) for o in obstacles]), area) for t in times]


def tuning_times(scenario: Any, n: int = 3) -> list[float]:
    """
    Return the instants [s] whose clouds score the candidates.

    The start and ``n`` instants spread over the first half of the time limit: moving obstacles
    change the clustering problem.
    """
    return [float(t) for t in np.linspace(0.0, 0.5 * scenario.time_limit_s, n)]


@dataclass
class TuningRow:
    """Score of one parameter candidate on the tuning frames."""

    params: dict[str, Any]
    coverage: float          # min over frames
    area_ratio: float        # mean over frames: ellipse area / true area
    ellipses: float          # mean count
    ms: float                # mean ms per frame
    chosen: bool = False


def score_candidate(method: str, scenario: Any, params: dict[str, Any],
                    frames: list[tuple[np.ndarray, float]]) -> TuningRow:
    """Return the coverage, area ratio, ellipse count and time of one candidate on the frames."""
    perception = EllipsoidPerception(method_config(method, scenario, params))
    coverages, ratios, counts, times = [], [], [], []
    for cloud, true_area in frames:
        start = time.perf_counter()
        ellipses = perception.ellipses_only(cloud)
        times.append((time.perf_counter() - start) * 1e3)
        covered = np.zeros(len(cloud), dtype=bool)
        for ellipse in ellipses:
            covered |= ellipse.contains(cloud, 1e-6)
        coverages.append(float(np.mean(covered)) if len(cloud) else 1.0)
        ratios.append(float(sum(e.area for e in ellipses)) / max(true_area, 1e-12))
        counts.append(len(ellipses))
    return TuningRow(params, min(coverages), float(np.mean(ratios)),
                     float(np.mean(counts)), float(np.mean(times)))


def tune_baseline(method: str, scenario: Any, n_frames: int = 3
                  ) -> tuple[dict[str, Any], list[TuningRow]]:
    """
    Pick a baseline's parameter the way the paper did ("the most suitable ones").

    Criterion, on ``n_frames`` map-mode clouds of the scenario: among candidates whose
    ellipses cover every point (coverage >= 0.999; a point outside every ellipse is an
    obstacle the planner cannot see), the ellipse count nearest the scenario's expected count
    (what one judges by eye: one ellipse per convex part; fragmenting into tiny ellipses
    would otherwise always look tightest), then the smallest total ellipse area over the true
    area (the least free space blocked); if none covers, the best coverage.
    """
    frames = truth_clouds(scenario, tuning_times(scenario, n_frames))
    rows = [score_candidate(method, scenario, params, frames)
            for params in candidate_params(method, frames[0][0])]
    expected = max(1, int(scenario.expected_ellipses or scenario.optimal_clusters or 1))
    covering = [r for r in rows if r.coverage >= MIN_COVERAGE]
    best = (min(covering, key=lambda r: (round(abs(r.ellipses - expected)), r.area_ratio))
            if covering else max(rows, key=lambda r: (r.coverage, -r.area_ratio)))
    best.chosen = True
    return dict(best.params), rows
