"""The perception entry point: coverage, merging, input validation, stats (no rclpy)."""
from ellipsoid_common.track import Track
from ellipsoid_perception.config import CLUSTERING_METHODS, PerceptionConfig
from ellipsoid_perception.geometry import covered_mask, Ellipse
from ellipsoid_perception.pipeline import clean_points, EllipsoidPerception, FrameStats
from ellipsoid_tools.perception_bench import make_frames
import numpy as np
import pytest


class SplitAtX:
    """Stand-in clusterer: label by which side of x = split a point lies."""

    def __init__(self, split: float = 0.0) -> None:
        self.split = split
        self.resets = 0

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        return (points[:, 0] > self.split).astype(int)

    def reset(self) -> None:
        self.resets += 1


class RecordingTracker:
    """Stand-in tracker: one track per ellipse, and a log of the calls."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, float]] = []
        self.resets = 0

    def update(self, ellipses: list[Ellipse], stamp: float) -> list[Track]:
        self.calls.append((len(ellipses), stamp))
        return [Track(i, stamp, e.cx, e.cy, e.r1, e.r2, e.theta) for i, e in enumerate(ellipses)]

    def reset(self) -> None:
        self.resets += 1


def bar_points(cx: float, cy: float, length: float, width: float, angle: float, n: int,
               rng: np.random.Generator) -> np.ndarray:
    local = rng.uniform(-0.5, 0.5, (n, 2)) * [length, width]
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return local @ rot.T + [cx, cy]


def random_cloud(rng: np.random.Generator, n_bars: int = 4, n: int = 160) -> np.ndarray:
    parts = [bar_points(*rng.uniform(-8, 8, 2), rng.uniform(0.5, 4), rng.uniform(0.1, 1),
                        rng.uniform(0, np.pi), n // n_bars, rng) for _ in range(n_bars)]
    return np.vstack(parts)


def assert_covers(ellipses: list[Ellipse], points: np.ndarray) -> None:
    assert all(e.is_finite() for e in ellipses)
    mask = covered_mask(ellipses, points, tol=0.0)
    assert mask.all(), f'{np.count_nonzero(~mask)} of {len(points)} points uncovered'


def test_default_covers_random_clouds_and_tracks():
    rng = np.random.default_rng(0)
    core = EllipsoidPerception()
    for frame in range(6):
        cloud = random_cloud(rng, n_bars=int(rng.integers(1, 7)), n=int(rng.integers(50, 400)))
        assert_covers(core.ellipses_only(cloud), cloud)
        tracks = core.update(cloud, 0.05 * frame)
        ellipses = [Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta) for t in tracks]
        assert_covers(ellipses, cloud)
        assert core.last_stats.n_ellipses == len(tracks) >= 1
        assert all(np.isfinite([t.vx, t.vy, t.omega]).all() for t in tracks)


@pytest.mark.parametrize('method', CLUSTERING_METHODS)
def test_every_clustering_method_covers(method):
    config = PerceptionConfig()
    config.clustering.method = method
    config.clustering.n_clusters = 4
    config.clustering.dbscan_eps = 0.6
    cloud = random_cloud(np.random.default_rng(7), n_bars=4, n=160)
    core = EllipsoidPerception(config)
    assert_covers(core.ellipses_only(cloud), cloud)
    tracks = core.update(cloud, 0.0)
    assert_covers([Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta) for t in tracks], cloud)


def test_reference_config_covers_and_matches_default_count():
    frames = make_frames(520, n_frames=2, seed=3)
    fast, reference = EllipsoidPerception(), EllipsoidPerception(PerceptionConfig.reference())
    for cloud in frames:
        fast_ellipses, ref_ellipses = fast.ellipses_only(cloud), reference.ellipses_only(cloud)
        assert_covers(fast_ellipses, cloud)
        assert_covers(ref_ellipses, cloud)
    assert len(fast_ellipses) == len(ref_ellipses) == 6


def test_two_separated_elongated_blobs_give_two_ellipses():
    rng = np.random.default_rng(1)
    cloud = np.vstack((bar_points(-5.0, 0.0, 4.0, 0.3, 0.2, 150, rng),
                       bar_points(5.0, 2.0, 4.0, 0.3, 1.3, 150, rng)))
    ellipses = EllipsoidPerception().ellipses_only(cloud)
    assert len(ellipses) == 2
    assert_covers(ellipses, cloud)
    assert sorted(round(e.cx) for e in ellipses) == [-5, 5]
    assert all(e.r2 / e.r1 > 5 for e in ellipses)


def test_touching_collinear_bars_are_merged_by_the_pipeline():
    rng = np.random.default_rng(2)
    cloud = np.vstack((bar_points(-1.0, 0.0, 2.0, 0.2, 0.0, 100, rng),
                       bar_points(1.0, 0.0, 2.0, 0.2, 0.0, 100, rng)))
    core = EllipsoidPerception(clusterer=SplitAtX(0.0), tracker=RecordingTracker())
    ellipses = core.ellipses_only(cloud)
    assert core.last_stats.n_clusters == 2
    assert len(ellipses) == 1 and core.last_stats.n_merges == 1
    assert_covers(ellipses, cloud)
    config = PerceptionConfig()
    config.refinement.enabled = False
    unmerged = EllipsoidPerception(config, clusterer=SplitAtX(0.0), tracker=RecordingTracker())
    assert len(unmerged.ellipses_only(cloud)) == 2


@pytest.mark.parametrize('cloud', [
    np.empty((0, 2)), np.empty((0,)), np.empty((0, 3)),
    np.array([[1.0, 2.0]]),
    np.array([[1.0, 2.0], [3.0, 4.0]]),
    np.c_[np.linspace(0, 5, 30), 2 * np.linspace(0, 5, 30)],
    np.tile([[1.0, 1.0]], (40, 1)),
    np.array([[np.nan, 0.0], [np.inf, 1.0], [0.0, -np.inf], [1.0, 1.0], [1.2, 1.1],
              [0.9, 1.3], [np.nan, np.nan]]),
    np.full((5, 2), np.nan),
    np.random.default_rng(3).normal(size=(80, 2)) * 0.5 + 1e6,
    np.c_[np.random.default_rng(4).normal(size=(60, 2)), np.full(60, 7.0)],
], ids=['empty', 'empty-1d', 'empty-3col', 'one', 'two', 'collinear', 'duplicates', 'nonfinite',
        'all-nan', 'huge', 'xyz'])
@pytest.mark.parametrize('method', ['vbgmm', 'kmeans'])
def test_bad_input_gives_no_exception_and_no_nan(cloud, method):
    config = PerceptionConfig()
    config.clustering.method = method
    core = EllipsoidPerception(config)
    tracks = core.update(cloud, 1.0)
    tracks = core.update(cloud, 1.1)   # a second frame exercises warm starts and matching
    for track in tracks:
        assert np.isfinite([track.cx, track.cy, track.r1, track.r2, track.theta, track.vx,
                            track.vy, track.omega]).all()
        assert 0.0 < track.r1 <= track.r2
    kept = clean_points(cloud, config.max_points)[0]
    assert_covers([Ellipse(t.cx, t.cy, t.r1, t.r2, t.theta) for t in tracks], kept)
    stats = core.last_stats
    assert stats.n_points_in == cloud.shape[0]
    assert stats.n_dropped_nonfinite == cloud.shape[0] - kept.shape[0]
    assert (len(tracks) == 0) == (kept.shape[0] == 0)


def test_wrong_shape_is_rejected():
    core = EllipsoidPerception(clusterer=SplitAtX(), tracker=RecordingTracker())
    for bad in (np.zeros((5, 1)), np.zeros((2, 3, 2)), np.zeros(4)):
        with pytest.raises(ValueError):
            core.update(bad, 0.0)


def test_cap_downsamples_deterministically_and_counts():
    cloud = make_frames(2418, n_frames=1)[0]
    config = PerceptionConfig(max_points=1000)
    first = EllipsoidPerception(config).ellipses_only(cloud)
    core = EllipsoidPerception(config)
    second = core.ellipses_only(cloud)
    assert first == second
    assert core.last_stats.n_dropped_cap == 2418 - 806
    kept, _, capped = clean_points(cloud, 1000)
    assert capped == 2418 - 806 and kept.shape == (806, 2)   # every ceil(2418/1000) = 3rd
    assert np.array_equal(kept, cloud[::3])           # evenly strided from the start
    assert_covers(second, kept)


def test_empty_frames_still_tick_the_tracker_so_tracks_age_out():
    tracker = RecordingTracker()
    core = EllipsoidPerception(clusterer=SplitAtX(), tracker=tracker)
    cloud = np.random.default_rng(5).normal(size=(50, 2))
    core.update(cloud, 0.0)
    assert core.update(np.empty((0, 2)), 0.05) == []
    assert core.update(np.full((3, 2), np.nan), 0.10) == []
    assert tracker.calls[1:] == [(0, 0.05), (0, 0.10)]
    # With the real tracker, tracks disappear after max_missed_frames empty frames.
    real = EllipsoidPerception()
    assert len(real.update(cloud, 0.0)) >= 1
    tracks = []
    for k in range(1, real.config.tracker.max_missed_frames + 3):
        tracks = real.update(np.empty((0, 2)), 0.05 * k)
    assert tracks == []


def test_stats_are_a_mapping_and_reset_reaches_both_parts():
    tracker, clusterer = RecordingTracker(), SplitAtX()
    core = EllipsoidPerception(clusterer=clusterer, tracker=tracker)
    core.update(np.random.default_rng(6).normal(size=(30, 2)), 0.0)
    stats = core.last_stats
    assert isinstance(stats, FrameStats)
    as_dict = dict(stats)
    assert set(as_dict) >= {'clustering_ms', 'mvee_ms', 'refinement_ms', 'tracking_ms',
                            'total_ms', 'n_points_in', 'n_dropped_nonfinite', 'n_dropped_cap',
                            'n_clusters', 'n_ellipses'}
    assert as_dict['total_ms'] >= as_dict['mvee_ms'] >= 0.0 and stats['n_points_in'] == 30
    core.reset()
    assert (clusterer.resets, tracker.resets) == (1, 1)


def test_failing_clusterer_degrades_to_one_cluster():
    class Broken:

        def fit_predict(self, points):
            raise RuntimeError('boom')

        def reset(self):
            pass

    core = EllipsoidPerception(clusterer=Broken(), tracker=RecordingTracker())
    cloud = np.random.default_rng(8).normal(size=(40, 2))
    ellipses = core.ellipses_only(cloud)
    assert len(ellipses) == 1
    assert_covers(ellipses, cloud)
