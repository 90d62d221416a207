"""
The default perception pipeline finds the paper's ellipse counts on the five maps (DESIGN §7).

Each map is run for a short frame sequence at the sensor rate (20 Hz) through the default
pipeline (fast VB-GMM, warm-started); every frame must cover every point, and most frames must
give the expected count (Map-1 6, Map-2 2, Map-3 4, Map-4 4, Map-5 12). Pure core: no rclpy.
"""
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.geometry import covered_mask
from ellipsoid_perception.pipeline import EllipsoidPerception
import numpy as np
import pytest
from sim_world import load_scenario, SimWorld
from sim_world.scenario import PAPER_MAPS

N_FRAMES = 12               # 0.6 s: a plus turns 54 deg, Map-2's plus travels 3.2 m
MIN_CORRECT_FRACTION = 0.8


def _counts_and_coverage(name: str, config: PerceptionConfig | None = None,
                         n_frames: int = N_FRAMES, starts: list[str] | None = None
                         ) -> tuple[list[int], list[float], int]:
    """Return counts and coverage per frame; ``starts`` gets 'cold' / 'restarted' / 'warm' each."""
    scenario = load_scenario(name)
    world = SimWorld(scenario)
    perception = EllipsoidPerception(config or PerceptionConfig())
    counts, coverage = [], []
    for frame in range(n_frames):
        observation = world.step(np.zeros(2)) if frame else world.observe()
        ellipses = perception.ellipses_only(observation.points)
        counts.append(len(ellipses))
        coverage.append(float(covered_mask(ellipses, observation.points).mean()))
        if starts is not None:
            stats = perception.last_stats
            starts.append('cold' if stats.clustering_cold else
                          'restarted' if stats.clustering_restarted else 'warm')
    return counts, coverage, scenario.expected_ellipses


@pytest.mark.parametrize('name', PAPER_MAPS)
def test_default_pipeline_finds_the_expected_ellipse_count(name):
    counts, coverage, expected = _counts_and_coverage(name)
    assert min(coverage) == 1.0
    correct = sum(count == expected for count in counts)
    assert correct >= MIN_CORRECT_FRACTION * N_FRAMES, f'{name}: {counts}, expected {expected}'
    assert counts[0] == expected        # the cold start (two-stage init) alone gets it right


@pytest.mark.parametrize('name', ['map-1', 'map-5'])
def test_an_object_fit_on_a_subsample_finds_the_expected_count(name):
    config = PerceptionConfig()
    config.clustering.object_max_points = 200      # Map-1 520 points, Map-5 2418
    counts, coverage, expected = _counts_and_coverage(name, config, n_frames=1)
    assert counts == [expected] and coverage == [1.0]


def test_background_restarts_keep_the_expected_count():
    """
    Keep Map-5's count with a restart every 10 frames.

    The restarts run beside the warm fit (none is cold after frame 0) and the count stays
    right as on the default path.
    """
    config = PerceptionConfig()
    config.clustering.cold_restart_every = 10
    starts: list[str] = []
    counts, coverage, expected = _counts_and_coverage('map-5', config, 70, starts)
    assert starts[0] == 'cold' and 'cold' not in starts[1:]
    assert starts.count('restarted') >= 2, starts
    assert min(coverage) == 1.0
    assert sum(count == expected for count in counts) >= 0.9 * len(counts), counts


def test_the_reference_shares_the_clustering_priors():
    default, reference = PerceptionConfig().clustering, PerceptionConfig.reference().clustering
    for name in ('n_components_max', 'weight_concentration_prior', 'covariance_prior_scale',
                 'mean_precision_prior', 'init_by_object', 'object_mean_precision_prior'):
        assert getattr(reference, name) == getattr(default, name)
    assert reference.vbgmm_backend == 'sklearn'
